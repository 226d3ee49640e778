"""How long the fusion core's step takes, and how close its output is to the simulator's truth.

    python bench/fusion.py [--sensors 8] [--dancers 6] [--seconds 6] [--seed 1] [--rounds 5]
    python bench/fusion.py --against CHECKOUT [--turns 4] [--rounds 3] [...]

A simulated performance of ``sensors`` × ``dancers`` is played to three cores, the same messages
to each: ``FusionCore`` (compiled when Numba is installed), ``FusionCore(compiled=False)`` (the
numpy kernel), the compiled one with re-entry on (``reenter_s``, as the commands run it), the
compiled one with the views fused as they are (``instant=None``: not brought to the step's
instant, the step before issue 19; ``bench/instant.py`` compares the estimators) and the
per-person step it replaced (``bench/_fusion_reference.py``).
Each step (transform, identity, mirror check, fusion, hand votes, the scene frame) is timed with
its input already received. The cores take turns playing the whole performance, ``rounds``
times each, so that they share the machine's load; beside them, as a floor, a numpy
confidence-weighted mean of the same ``(people, views, 25, 3)`` views.
"CPU µs": the median over the steps of each step's least thread CPU time over the rounds
(``time.thread_time_ns``: the time other processes took the core left out), the figure to
compare on a shared machine. The fused error (median and p90, cm, tracked joints, each user
against the nearest dancer) of both cores over the same steps shows that the faster step did
not get worse.

``--against CHECKOUT`` compares the step with another checkout's instead (``git worktree add
/tmp/base COMMIT``): the same recorded messages played through each side's ``FusionCore`` in a
process of its own (``bench/_play_steps.py``), this checkout with one instant on and off, the
sides taking turns.
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from _fusion_reference import ReferenceCore  # noqa: E402

from kuatro.clock import VirtualClock  # noqa: E402
from kuatro.fusion.core import FusionCore  # noqa: E402
from kuatro.fusion.identity import REENTER_S  # noqa: E402
from kuatro.scene import SceneFrame  # noqa: E402
from kuatro.server.pipeline import TimeMerger  # noqa: E402
from kuatro.sim import (
    Choreography,  # noqa: E402
    SensorFaults,  # noqa: E402
    SimScene,  # type: ignore[attr-defined]  # noqa: E402
    scene_sensors,  # noqa: E402
)
from kuatro.skeleton import N_JOINTS  # noqa: E402


def fused_errors(frame: SceneFrame, truth: np.ndarray) -> np.ndarray:
    """Distances (m) of each user's tracked joints to the nearest dancer's."""
    out = []
    for pos, conf in zip(frame.positions, frame.confidence):
        ok = conf == 1.0
        if not ok.any():
            continue
        d = np.linalg.norm(pos[None, ok] - truth[:, ok], axis=2)  # (dancers, joints)
        out.append(d[np.argmin(d.mean(axis=1))])
    return np.concatenate(out) if out else np.zeros(0)


def timed(fn, *args):  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def cpu_timed(fn, *args):  # type: ignore[no-untyped-def]
    """``(result, wall seconds, this thread's CPU seconds)``: the CPU time leaves out the time
    other processes took the core (the machine is shared), though not their effect on the caches."""
    c0, t0 = time.thread_time_ns(), time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0, (time.thread_time_ns() - c0) * 1e-9


def simulate(
    sensors: int,
    dancers: int | list[Choreography],
    seconds: float,
    seed: int,
    faults: SensorFaults | None = None,
) -> tuple[SimScene, list[tuple[float, list, np.ndarray]]]:
    """The performance as the cores will get it: for each step, its time, the messages that
    came since the step before, and the dancers' true joints. ``dancers``: how many dance
    freely, or their choreographies; ``faults``: the sensors' (default: the usual ones)."""
    scene = SimScene.around(sensors, 3.0, dancers, seed, faults=faults)
    clock = VirtualClock(0.0)
    merger = TimeMerger([s.captures(clock) for s in scene_sensors(scene)])
    steps = []
    for k in range(1, int(seconds * 30)):
        t = k / 30
        clock.sleep_until(t)
        messages = [(address, args, c.timetag, c.t) for c in merger.pop_due(t) for address, args in c.messages]
        steps.append((t, messages, scene.truth(t)))
    return scene, steps


def play(  # type: ignore[no-untyped-def]
    core, steps: list[tuple[float, list, np.ndarray]], *, errors: bool
) -> tuple[list[float], list[np.ndarray], list[float]]:
    """Feed ``core`` the whole performance; each step is timed with its input already received
    (wall and thread CPU time)."""
    times, errs, cpu = [], [], []
    # The core's message door (``receive_message`` before it was ``receive``: this script also
    # times the core of an older checkout, PYTHONPATH=that checkout, beside the current one).
    receive = getattr(core, "receive", None) or core.receive_message
    for t, messages, truth in steps:
        for address, args, timetag, arrival in messages:
            receive(address, args, timetag=timetag, arrival_t=arrival)
        frame, dt, dc = cpu_timed(core.step, t)
        if t > 1.0:  # once every dancer is in
            times.append(dt)
            cpu.append(dc)
            if errors:
                errs.append(fused_errors(frame, truth))
    return times, errs, cpu


def run(
    sensors: int, dancers: int, seconds: float, seed: int, rounds: int = 5, *, reference: bool = True
) -> dict[str, dict[str, np.ndarray]]:
    """Each core plays the whole performance ``rounds`` times, a fresh core each time, the
    cores taking turns (and the floor between them), so that all share the machine's load
    while each step runs as it does in a server: after the previous step of the same core,
    not after another core's (which would leave the caches full of the other's data)."""
    scene, steps = simulate(sensors, dancers, seconds, seed)
    makers = {
        "vectorised": FusionCore,
        # the views fused as they are, not brought to the step's instant (issue 19)
        "instant off": lambda calibration: FusionCore(calibration, instant=None),
        # as the commands run it: re-entry on, the signatures sampled (issue 19)
        "re-entry on": lambda calibration: FusionCore(calibration, reenter_s=REENTER_S),
        "numpy": lambda calibration: FusionCore(calibration, compiled=False),
        **({"per person": ReferenceCore} if reference else {}),
    }
    figures: dict[str, dict[str, list]] = {
        name: {"time": [], "error": [], "cpu": []} for name in [*makers, "numpy mean"]
    }
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(dancers, sensors, N_JOINTS, 3))
    w = rng.random((dancers, sensors, N_JOINTS))
    n_timed = sum(1 for t, _, _ in steps if t > 1.0)
    for r in range(rounds):
        for name in makers if r % 2 == 0 else reversed(list(makers)):
            times, errs, cpu = play(makers[name](scene.true_calibration("sim0")), steps, errors=r < 2)
            figures[name]["time"] += times
            figures[name]["cpu"].append(cpu)
            if r < 2:  # the same every round: two show that it is
                figures[name]["error"] += errs
        cpu = []
        for _ in range(n_timed):
            _, dt, dc = cpu_timed(lambda: np.einsum("pvj,pvjd->pjd", w, pos) / w.sum(axis=1)[..., None])
            figures["numpy mean"]["time"].append(dt)
            cpu.append(dc)
        figures["numpy mean"]["cpu"].append(cpu)
    return {
        name: {
            "time": np.array(f["time"]),
            "error": np.concatenate(f["error"]) if f["error"] else np.zeros(0),
            # each step's least CPU time over the rounds: what the step costs, the load taken out
            "cpu": np.array(f["cpu"]).min(axis=0),
        }
        for name, f in figures.items()
    }


def against(checkout: Path, sensors: int, dancers: int, seconds: float, seed: int, cycles: int, rounds: int) -> None:
    """This checkout's step (one instant on and off) beside another checkout's (``checkout``,
    e.g. a ``git worktree`` of an older commit), each in a process of its own
    (``bench/_play_steps.py``: two versions of Kuatro cannot share one), taking turns
    ``cycles`` times, ``rounds`` fresh cores each: each step's least thread CPU time over all
    its rounds, the median and p10 of those, and the ratios to the other checkout's."""
    scene, steps = simulate(sensors, dancers, seconds, seed)
    here = Path(__file__).resolve().parent.parent
    sides = {
        f"{checkout.name}": (checkout, []),
        "this, instant on": (here, []),
        "this, instant off": (here, ["--instant-off"]),
    }
    got: dict[str, list[np.ndarray]] = {name: [] for name in sides}
    with tempfile.TemporaryDirectory() as tmp:
        steps_file = Path(tmp) / "steps.pkl"
        with open(steps_file, "wb") as f:
            pickle.dump((steps, scene.true_calibration("sim0")), f)
        for cycle in range(cycles):
            for name in sides if cycle % 2 == 0 else reversed(list(sides)):
                tree, extra = sides[name]
                out = Path(tmp) / "out.npy"
                env = {**os.environ, "PYTHONPATH": str(tree)}
                cmd = [sys.executable, str(Path(__file__).with_name("_play_steps.py")), str(steps_file), str(out)]
                done = subprocess.run(
                    [*cmd, str(rounds), *extra], env=env, check=True, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
                )
                imported = done.stdout.decode().strip()
                if not Path(imported).resolve().is_relative_to(tree):
                    raise SystemExit(f"{name}: imported {imported}, not {tree}'s kuatro")
                got[name].append(np.load(out))
    least = {name: np.concatenate(runs).min(axis=0) / 1e3 for name, runs in got.items()}
    print(
        f"{sensors} sensors × {dancers} dancers, seed {seed}: {cycles} turns × {rounds} rounds each, "
        "each step's least thread CPU time over its rounds"
    )
    turns_head = "each turn's median µs"
    print(f"| {'step':<18} | {'median µs':>9} | {'p10 µs':>7} | {turns_head:<24} |")
    print(f"|{'-' * 20}|{'-' * 11}|{'-' * 9}|{'-' * 26}|")
    for name, runs in got.items():
        turns = " ".join(f"{np.median(r.min(axis=0)) / 1e3:.0f}" for r in runs)
        print(f"| {name:<18} | {np.median(least[name]):>9.1f} | {np.percentile(least[name], 10):>7.1f} | {turns:<24} |")
    base = least[checkout.name]
    for name in list(sides)[1:]:
        print(
            f"{name} / {checkout.name} = {np.median(least[name]) / np.median(base):.3f} median, "
            f"{np.percentile(least[name], 10) / np.percentile(base, 10):.3f} p10"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sensors", type=int, default=8)
    ap.add_argument("--dancers", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=5, help="times each core plays the performance")
    ap.add_argument("--no-reference", action="store_true", help="leave out the per-person core (the slowest)")
    ap.add_argument(
        "--against",
        type=Path,
        metavar="CHECKOUT",
        help="instead: this checkout's step beside CHECKOUT's (a git worktree of another commit), taking turns",
    )
    ap.add_argument("--turns", type=int, default=4, help="with --against: turns each side takes")
    args = ap.parse_args()
    if args.against is not None:
        against(args.against.resolve(), args.sensors, args.dancers, args.seconds, args.seed, args.turns, args.rounds)
        return
    figures = run(args.sensors, args.dancers, args.seconds, args.seed, args.rounds, reference=not args.no_reference)
    new, floor = (float(np.median(figures[n]["time"])) for n in ("vectorised", "numpy mean"))
    print(
        f"{args.sensors} sensors × {args.dancers} dancers, {len(figures['vectorised']['time'])} steps "
        f"({args.rounds} rounds), seed {args.seed}"
    )
    print(
        f"| {'step':<12} | {'median µs':>9} | {'p90 µs':>8} | {'CPU µs':>6} | {'÷ numpy mean':>12} "
        f"| {'error median cm':>15} | {'p90 cm':>6} |"
    )
    print(f"|{'-' * 14}|{'-' * 11}|{'-' * 10}|{'-' * 8}|{'-' * 14}|{'-' * 17}|{'-' * 8}|")
    for name, f in figures.items():
        err = f["error"]
        e50, e90 = (f"{np.percentile(err, q) * 100:.2f}" if len(err) else "-" for q in (50, 90))
        print(
            f"| {name:<12} | {np.median(f['time']) * 1e6:>9.0f} | {np.percentile(f['time'], 90) * 1e6:>8.0f} | "
            f"{np.median(f['cpu']) * 1e6:>6.0f} | "
            f"{np.median(f['time']) / floor:>12.1f} | {e50:>15} | {e90:>6} |"
        )
    off = float(np.median(figures["instant off"]["time"]))
    cpu_on, cpu_off = (float(np.median(figures[n]["cpu"])) for n in ("vectorised", "instant off"))
    print(
        f"vectorised / instant off = {new / off:.2f} wall, {cpu_on / cpu_off:.2f} CPU (each step's least thread "
        "CPU time over the rounds; the cost of bringing the views to one instant, issue 19)"
    )
    if "per person" in figures:
        old = float(np.median(figures["per person"]["time"]))
        print(f"per person / vectorised = {old / new:.1f}× (the issue's target, 2.9 ms → 100 µs, is 29×)")


if __name__ == "__main__":
    main()
