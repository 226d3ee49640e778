"""One instant (issue 19): how the estimators that bring each view to the step's time compare,
on the simulator's truth, against the step that fuses the newest frames as they are.

    python bench/instant.py [--sensors 4] [--dancers 3] [--seconds 8] [--seeds 1 2] [--rounds 3]

For each estimator, the same simulated performance (``SimScene.around``, dancers wandering) is
played to a ``FusionCore`` with the true matrices, once noise-free (``SensorFaults.perfect``:
no noise, outliers, swaps or clock errors; occlusion and tracking delays stay) and once with
the usual faults (1 cm noise, 2 % outliers, swaps, clock offsets and drift), and its output is
compared with the dancers' true joints at each step's time (tracked joints, each user against
the nearest dancer):

- ``noise-free p95`` and ``median`` (mm): the lag and the views' disagreement alone;
- ``noisy median`` (mm): must not grow over "off" (the naive estimator's trouble);
- ``lag`` (ms): the time shift τ that best aligns the output with the truth (the least mean
  squared error against ``truth(t − τ)``, τ in 1 ms steps), on the noise-free run;
- ``step`` (µs): the median time of ``FusionCore.step`` (compiled kernel when Numba is
  installed) on the noisy run, the estimators taking turns ``rounds`` times, and its ratio to
  "off" measured in the same run.

Estimators: ``off`` (the step before issue 19), ``naive`` (the velocity of the last two frames,
what the old comment in ``FusionCore.step`` referred to), the constant-velocity Kalman filter of
``kuatro.fusion.instant`` as first tried (a fixed noise, tracked joints only, the frame carried
by the filter's velocity), with each joint's noise estimated from its innovations ("adaptive"),
fusing the filter's positions ("filtered": the first round merged), then what was added to it,
one after the other, each row with the ones above: the views' joints weighed by the inverse of
their predicted variance at the step; the noise estimate's settling over the first frames and
its rise clipped (4× per frame); the process noise per joint group; clean joints carried by their
acceleration too; the outlier gate widened from 12 to 20 cm. The last is ``InstantSettings()``,
the default. Figures (``--seeds 1 2 3 4 --dance "in place" --rounds 1``; then ``--seeds 1 2 3
--rounds 1``, dancers walking the area; walking measured since the simulator's bodies move
continuously, see ``tests/sim/test_sim_body.py``):

| estimator                                   | noise-free p95 mm | noisy median mm | lag ms  | noisy lag ms |
|---------------------------------------------|-------------------|-----------------|---------|--------------|
| off                                         | 16.71 / 27.14     | 16.21 / 17.62   | 20 / 20 | 20 / 20      |
| naive                                       |  2.56 /  4.94     | 27.00 / 26.81   |  1 / 1  |  1 / 1       |
| kalman 10, fixed, tracked                   |  7.14 / 13.56     | 18.12 / 18.69   |  6 / 7  |  4 / 7       |
| kalman 10, adaptive, frame                  |  2.14 /  4.96     | 19.13 / 19.57   |  0 / 1  |  3 / 6       |
| kalman 10, adaptive, filtered (first)       |  2.29 /  6.32     | 16.06 / 16.68   |  0 / 1  |  7 / 13      |
| + weighed by predicted variance             |  1.64 /  4.35     | 14.90 / 15.52   |  0 / 1  |  5 / 10      |
| + noise settling, rise clipped              |  1.44 /  3.10     | 15.12 / 15.72   |  0 / 0  |  4 / 10      |
| + process noise per joint group             |  1.42 /  2.69     | 14.77 / 15.29   |  0 / 0  |  3 / 8       |
| + clean joints' acceleration                |  0.78 /  1.70     | 14.81 / 15.33   |  0 / 0  |  3 / 8       |
| + outlier gate 20 cm, not 12 (the default)  |  0.78 /  1.71     | 14.73 / 15.24   |  0 / 0  |  2 / 4       |

The weights do most for the noisy median (each view counted by what it is worth at the step,
rather than equally) and the acceleration most for the noise-free p95 (the views are 20–55 ms
old: a constant velocity misses ½ · acc · a² of a hand), and the wider gate most for the lag with
noise walking (a quick noisy hand was often taken for an outlier, then started over at rest).
Walking, seed 3 (hands and kicks at 2–4 m/s) alone is 3.7 mm; seeds 1, 2, 4 and 5 are 0.4–1.0 mm.
Before the first round, process noises 5 and 20
were tried (first round's table): 5 smoothed the lag back in, 20 grew the noisy median; the
per-group scale keeps 10 for elbows and knees. The step times of this script are noisy (a few
hundred steps of 4 × 3); ``bench/fusion.py`` times the step at 8 × 6 with and without
(``instant off``), in thread CPU time as well.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

import fusion as fusion_bench  # noqa: E402
from kuatro.fusion.core import FusionCore  # noqa: E402
from kuatro.fusion.instant import InstantSettings  # noqa: E402
from kuatro.fusion.kernel import StepInput, StepStart  # noqa: E402
from kuatro.fusion.tracks import TrackTable  # noqa: E402
from kuatro.sim import Choreography, SensorFaults, SimScene  # noqa: E402
from kuatro.sim.choreography import free_dance  # noqa: E402

SHIFTS_MS = np.arange(-10, 41)  # the lags tried


def simulate(
    sensors: int, dancers: int, seconds: float, seed: int, faults: SensorFaults, dance: str = "wander"
) -> tuple[SimScene, list]:
    """``bench/fusion.py``'s performance for each step (its time, the messages that came since
    the step before, the truth). ``dance``: "wander" (the simulator's free dance, walking the
    area) or "in place"."""
    who: int | list[Choreography] = dancers
    if dance == "in place":
        who = [Choreography([free_dance(0.0, 3600.0)]) for _ in range(dancers)]
    return fusion_bench.simulate(sensors, who, seconds, seed, faults)


class Naive:
    """The naive estimator, for comparison: each view carried forward by the difference of its
    track's last two frames over their interval (clamped as the filter's is)."""

    def __init__(self, ahead_periods: float = 1.5) -> None:
        self.ahead_periods = ahead_periods

    def __call__(self, table: TrackTable, rows: np.ndarray, now: float, numbers: tuple[float, ...]) -> None:
        t = table.t[rows]
        changed = rows[~(t == table.est_t[rows])]
        if len(changed):
            dt = table.t[changed] - table.est_t[changed]
            ok = (dt > 0) & (dt < 0.2)
            v = (table.positions[changed] - table.est_x[changed]) / np.where(ok, dt, 1.0)[:, None, None]
            table.est_v[changed] = np.where(ok[:, None, None] & np.isfinite(v), v, 0.0)
            table.est_dt[changed] = np.where(ok, dt, 0.0)
            table.est_x[changed] = table.positions[changed]
            table.est_t[changed] = table.t[changed]
        ahead = np.minimum(np.maximum(now - t, 0.0), self.ahead_periods * table.est_dt[rows])
        table.instant[rows] = table.positions[rows] + table.est_v[rows] * ahead[:, None, None]


def estimators() -> dict[str, tuple[InstantSettings | None, object]]:
    """The estimators compared, in the order they were tried; the last is ``InstantSettings()``."""
    base = InstantSettings()
    out: dict[str, tuple[InstantSettings | None, object]] = {"off": (None, None), "naive": (base, Naive())}
    # the filter as first merged: each view as it is brought forward, fused with the others as before
    first = dataclasses.replace(
        base,
        settle=math.inf,
        r_clip=math.inf,
        weighted=False,
        q_scale=(1.0, 1.0, 1.0, 1.0),
        accel_noise_m=0.0,
        gate_m=0.12,
    )
    out["kalman 10, fixed noise, tracked joints only, frame + v·dt"] = (
        dataclasses.replace(first, adapt=0.0, min_confidence=1.0, filtered=False),
        None,
    )
    out["kalman 10, adaptive, frame + v·dt"] = (dataclasses.replace(first, filtered=False), None)
    out["kalman 10, adaptive, filtered + v·dt (first merged)"] = (first, None)
    weighted = dataclasses.replace(first, weighted=True)
    out["+ views weighed by their predicted variance"] = (weighted, None)
    settled = dataclasses.replace(weighted, settle=base.settle, r_clip=base.r_clip)
    out["+ noise estimate settling, a frame's rise clipped at 4×"] = (settled, None)
    grouped = dataclasses.replace(settled, q_scale=base.q_scale)
    out["+ process noise per joint group"] = (grouped, None)
    accelerated = dataclasses.replace(grouped, accel_noise_m=base.accel_noise_m)
    out["+ clean joints carried by their acceleration"] = (accelerated, None)
    out["+ outlier gate at 20 cm, not 12 (default)"] = (dataclasses.replace(accelerated, gate_m=base.gate_m), None)
    return out


def make_core(scene: SimScene, settings: InstantSettings | None, replace: object) -> FusionCore:
    core = FusionCore(scene.true_calibration("sim0"), instant=settings)
    if replace is not None:  # the step's estimator replaced: ``replace`` brings the rows forward instead
        begin = core.kernel.begin

        def replaced(table: TrackTable, rows: np.ndarray, step: StepInput) -> StepStart:
            replace(table, rows, step.now, ())  # type: ignore[operator]
            step.instant = None
            return begin(table, rows, step)

        core.kernel.begin = replaced  # type: ignore[method-assign]
    return core


def play(core: FusionCore, steps: list, truth: np.ndarray | None) -> tuple[list[float], list]:
    """Feed ``core`` the performance; each step timed with its input already received. With
    ``truth`` (the dancers' joints at each step's time and shifted by each of ``SHIFTS_MS``,
    ``(steps, shifts, dancers, 25, 3)``): each step's tracked fused joints, matched to the
    nearest dancer, as ``(errors at τ = 0, squared errors per shift)``."""
    times, errs = [], []
    zero = int(np.flatnonzero(SHIFTS_MS == 0)[0])
    for i, (t, messages, _) in enumerate(steps):
        for address, args, timetag, arrival in messages:
            core.receive(address, args, timetag=timetag, arrival_t=arrival)
        t0 = time.perf_counter()
        frame = core.step(t)
        dt = time.perf_counter() - t0
        if t <= 1.0:  # once every dancer is in
            continue
        times.append(dt)
        if truth is None:
            continue
        for pos, conf in zip(frame.positions, frame.confidence):
            ok = conf == 1.0
            if not ok.any():
                continue
            d = np.linalg.norm(pos[None, None, ok] - truth[i][:, :, ok], axis=3)  # (shifts, dancers, joints)
            who = int(np.argmin(d[zero].mean(axis=1)))
            errs.append((d[zero, who], (d[:, who] ** 2).mean(axis=1)))
    return times, errs


def shifted_truth(scene: SimScene, steps: list) -> np.ndarray:
    ts = np.array([t for t, *_ in steps])
    many = ts[:, None] - SHIFTS_MS[None, :] * 1e-3
    return scene.truth_many(many.reshape(-1)).reshape(len(ts), len(SHIFTS_MS), scene.n_dancers, 25, 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sensors", type=int, default=4)
    ap.add_argument("--dancers", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=3, help="timed plays of each estimator (noisy run)")
    ap.add_argument("--dance", choices=("wander", "in place"), default="wander")
    args = ap.parse_args()
    table = estimators()
    results: dict[str, dict[str, list]] = {
        name: {"clean": [], "lag": [], "noisy": [], "noisy lag": [], "time": []} for name in table
    }
    for seed in args.seeds:
        for faults, kind in ((SensorFaults.perfect(), "clean"), (SensorFaults(), "noisy")):
            scene, steps = simulate(args.sensors, args.dancers, args.seconds, seed, faults, args.dance)
            truth = shifted_truth(scene, steps)
            for name, (settings, replace) in table.items():
                _, errs = play(make_core(scene, settings, replace), steps, truth)
                results[name][kind] += [e for e, _ in errs]
                results[name]["lag" if kind == "clean" else "noisy lag"] += [s for _, s in errs]
            if kind == "noisy":
                for r in range(args.rounds):
                    for name in table if r % 2 == 0 else reversed(list(table)):
                        times, _ = play(make_core(scene, *table[name]), steps, None)
                        results[name]["time"] += times
    off_time = float(np.median(results["off"]["time"]))
    print(
        f"{args.sensors} sensors × {args.dancers} dancers, {args.seconds:g} s, seeds {args.seeds}, "
        f"{args.rounds} timed rounds"
    )
    head = (
        "estimator",
        "noise-free p95 mm",
        "noise-free median mm",
        "noisy median mm",
        "lag ms",
        "noisy lag ms",
        "step µs",
        "÷ off",
    )
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("-" * (len(h) + 2) for h in head) + "|")
    for name, f in results.items():
        clean, noisy = np.concatenate(f["clean"]), np.concatenate(f["noisy"])
        lag, noisy_lag = (float(SHIFTS_MS[np.argmin(np.mean(f[k], axis=0))]) for k in ("lag", "noisy lag"))
        step = float(np.median(f["time"]))
        print(
            f"| {name} | {np.percentile(clean, 95) * 1e3:.2f} | {np.median(clean) * 1e3:.2f} | "
            f"{np.median(noisy) * 1e3:.2f} | {lag:.0f} | {noisy_lag:.0f} | {step * 1e6:.0f} | {step / off_time:.2f} |"
        )


if __name__ == "__main__":
    main()
