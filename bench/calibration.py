"""Benchmark of the calibration methods on one scene with known ground truth.

For each method: calibration time, rotation error (°), translation error (cm, of the matrix,
i.e. at the sensor's own origin), RMS residual (cm), and the time as a ratio to the naive GA
(the paper's GA with every point transformed for every evaluation) measured in the same run.

    python bench/calibration.py [--scene sim|synthetic] [--seconds 20] [--seed 0] [--skip-slow]

``--skip-slow`` leaves out the naive GA row (most of the bench's two minutes); the ratio column
then has no baseline and shows "—".

Then the figure of issue 10: ``kabsch`` (auto) on 30 s of *two* simulated sensors with the
pairing included (what ``kuatro calibrate`` does for a pair), in CPU time (``process_time``,
so that other load on the machine counts less), against a plain weighted Kabsch (one SVD over
the same joint pairs) measured in the same run.

BLAS gets one thread, as under the ``kuatro`` command (``kuatro/cli.py``): its threads spin
and their CPU counts in ``process_time`` without making matrices of this size any faster.

The scene: three sensors around the space (radius 3 m), two dancers, 1.5 cm joint noise and a
few per cent outlier joints. With ``--scene sim`` (the default when ``kuatro.sim`` has scenes)
it is the simulator's; ``synthetic`` is a self-contained stand-in.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # as kuatro/cli.py, before numpy
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from kuatro.calibration.base import PointPairs  # noqa: E402
from kuatro.calibration.ga import GAParams, naive_score, run_ga  # noqa: E402
from kuatro.calibration.metrics import make_result  # noqa: E402
from kuatro.calibration.pairing import Observations, observations_from_records, pair_sensors  # noqa: E402
from kuatro.calibration.rigid import apply, rotation_y, to_matrix, transform_error  # noqa: E402
from kuatro.plugins.calibrations.ga import GeneticAlgorithm  # noqa: E402
from kuatro.plugins.calibrations.kabsch import Kabsch  # noqa: E402
from kuatro.plugins.calibrations.regression import Regression  # noqa: E402
from kuatro.skeleton import N_JOINTS  # noqa: E402
from kuatro.wire.protocol import client_joint_message  # noqa: E402


def synthetic_scene(seconds: float, seed: int) -> tuple[Observations, dict[str, np.ndarray]]:
    """Three sensors at 3 m around two dancers walking loops; 1.5 cm noise, 3 % outliers."""
    rng = np.random.default_rng(seed)
    times = np.arange(0, seconds, 1 / 30)
    poses = {
        f"k{i + 1}": to_matrix(
            rotation_y(np.radians(180 + 120 * i + rng.uniform(-10, 10))),
            rotation_y(np.radians(120 * i)) @ np.array([0.0, 0.9 + 0.1 * i, 3.0]),
        )
        for i in range(3)
    }
    body = rng.normal(0, 0.25, (N_JOINTS, 3)) + [0, 1.0, 0]
    dancers = []
    for k, (cx, cz) in enumerate([(-0.7, 0.0), (0.8, 0.3)]):
        s = 2 * np.pi * times / (9.0 + 2 * k)
        centre = np.stack([cx + 0.8 * np.sin(s), 0 * s, cz + 0.6 * np.cos(s)], axis=1)
        world = body[None] + centre[:, None]
        world[:, [5, 6, 7, 9, 10, 11], 1] += 0.3 * np.sin(3 * s + k)[:, None]
        dancers.append(world)
    records = []
    for cid, pose in poses.items():
        inv = np.linalg.inv(pose)
        for uid, world in enumerate(dancers):
            local = apply(inv, world) + rng.normal(0, 0.015, world.shape)
            bad = rng.random(world.shape[:2]) < 0.03
            local[bad] += rng.normal(0, 0.25, (bad.sum(), 3))
            for t, pos in zip(times, local):
                records.append((float(t), *client_joint_message(cid, uid, pos, np.ones(N_JOINTS))))
    records.sort(key=lambda r: r[0])
    return observations_from_records(records), poses


def sim_scene(seconds: float, seed: int) -> tuple[Observations, dict[str, np.ndarray]]:
    """The simulator's scene: three sensors around two dancers (needs ``kuatro.sim.SimScene``)."""
    from kuatro.sim import SimScene  # type: ignore[attr-defined]
    from kuatro.sim.records import scene_observations

    scene = SimScene.around(3, 3.0, 2, seed, noise_m=0.015, outlier_rate=0.03)
    obs = scene_observations(scene, seconds)
    cal = scene.true_calibration(scene.poses[0].client_id)
    return obs, {cid: cal.matrix(cid) for cid in obs.sensors}


def naive_ga(seed: int) -> Callable[[PointPairs], np.ndarray]:
    def fit(p: PointPairs) -> np.ndarray:
        return run_ga(p.source, p.target, p.weight, GAParams(), seed=seed, score=naive_score).matrix

    return fit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", choices=("sim", "synthetic"), default=None)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-slow", action="store_true", help="leave out the naive GA row (about two minutes)")
    args = parser.parse_args(argv)
    scene = args.scene
    if scene is None:
        try:
            from kuatro.sim import SimScene  # type: ignore[attr-defined]  # noqa: F401

            scene = "sim"
        except ImportError:
            scene = "synthetic"
    obs, poses = (sim_scene if scene == "sim" else synthetic_scene)(args.seconds, args.seed)
    sensors = obs.sensors
    source, target = sensors[1], sensors[0]
    pairing = pair_sensors(obs, source, target, seed=args.seed)
    if pairing is None:
        print(f"{source} and {target} never saw the same person", file=sys.stderr)
        return 1
    pairs = pairing.pairs
    truth = np.linalg.inv(poses[target]) @ poses[source]
    methods: list[tuple[str, Callable[[PointPairs], np.ndarray]]] = [
        ("kabsch (auto)", lambda p: Kabsch(seed=args.seed).fit(p).matrix),
        ("kabsch rigid", lambda p: Kabsch({"model": "rigid"}, seed=args.seed).fit(p).matrix),
        ("kabsch yaw (4-DoF)", lambda p: Kabsch({"model": "yaw"}, seed=args.seed).fit(p).matrix),
        ("regression (paper)", lambda p: Regression().fit(p).matrix),
        ("ga 3d (moments)", lambda p: GeneticAlgorithm(seed=args.seed).fit(p).matrix),
        ("ga 2d (moments)", lambda p: GeneticAlgorithm({"mode": "2d"}, seed=args.seed).fit(p).matrix),
    ]
    if not args.skip_slow:
        methods.append(("ga 3d naive", naive_ga(args.seed)))
    rows: list[dict[str, Any]] = []
    for name, fit in methods:
        t0 = time.perf_counter()
        matrix = fit(pairs)
        dt = time.perf_counter() - t0
        rot, trans = transform_error(matrix, truth)
        res = make_result(matrix, name, pairs)
        rows.append(
            {
                "method": name,
                "time_s": dt,
                "rot_deg": rot,
                "trans_cm": trans * 100,
                "rms_cm": res.rms_m * 100,
                "median_cm": res.extra["median_tracked_m"] * 100,
            }
        )
    naive = next((r["time_s"] for r in rows if r["method"] == "ga 3d naive"), None)
    print(
        f"scene: {scene}, {args.seconds:.0f} s, sensors {', '.join(sensors)}; pair {source} → {target}: "
        f"{len(pairs)} joint pairs from {pairing.bodies} skeleton pairs"
    )
    print(
        f"| {'method':<20} | {'time s':>8} | {'rot err °':>9} | {'trans err cm':>12} | {'RMS cm':>7} | "
        f"{'median cm':>9} | {'time / naive GA':>15} |"
    )
    print(f"|{'-' * 22}|{'-' * 10}|{'-' * 11}|{'-' * 14}|{'-' * 9}|{'-' * 11}|{'-' * 17}|")
    for r in rows:
        ratio = "—" if naive is None else f"{r['time_s'] / naive:.4f}"
        print(
            f"| {r['method']:<20} | {r['time_s']:>8.3f} | {r['rot_deg']:>9.3f} | {r['trans_cm']:>12.2f} | "
            f"{r['rms_cm']:>7.2f} | {r['median_cm']:>9.2f} | {ratio:>15} |"
        )
    kabsch = next(r["time_s"] for r in rows if r["method"] == "kabsch (auto)")
    ga = next(r["time_s"] for r in rows if r["method"] == "ga 3d (moments)")
    if naive is not None:
        print(
            f"kabsch / naive GA = {kabsch / naive:.4f};  GA (moments) / naive GA = {ga / naive:.4f} "
            f"({naive / ga:.0f}× faster)"
        )
    if scene == "sim":
        pairing_included(args.seed)
    return 0


def plain_kabsch(source: np.ndarray, target: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The baseline: one weighted Kabsch in plain numpy (kept here, so that it does not move
    when Kuatro's own fits get faster)."""
    cs, ct = w @ source / w.sum(), w @ target / w.sum()
    u, _, vt = np.linalg.svd(((target - ct) * w[:, None]).T @ (source - cs))
    d = np.sign(np.linalg.det(u @ vt))
    r = (u * [1.0, 1.0, d]) @ vt
    return to_matrix(r, ct - r @ cs)


def pairing_included(seed: int, seconds: float = 30.0, repeats: int = 3) -> None:
    """Pairing + kabsch (auto) on ``seconds`` of two simulated sensors, CPU seconds, best of
    ``repeats``; the baseline is one weighted Kabsch over the same joint pairs."""
    from kuatro.sim import SimScene  # type: ignore[attr-defined]
    from kuatro.sim.records import scene_observations

    scene = SimScene.around(2, 3.0, 2, seed, noise_m=0.015, outlier_rate=0.03)
    obs = scene_observations(scene, seconds)
    cal = scene.true_calibration("sim0")
    truth = np.linalg.inv(cal.matrix("sim0")) @ cal.matrix("sim1")
    pair_s, fit_s, base_s = [], [], []
    for _ in range(repeats):
        t0 = time.process_time()
        pairing = pair_sensors(obs, "sim1", "sim0", seed=seed)
        t1 = time.process_time()
        assert pairing is not None
        result = Kabsch(seed=seed).fit(pairing.pairs)
        t2 = time.process_time()
        p = pairing.pairs
        for _ in range(20):
            plain_kabsch(p.source, p.target, p.weight)
        base_s.append((time.process_time() - t2) / 20)
        pair_s.append(t1 - t0)
        fit_s.append(t2 - t1)
    rot, trans = transform_error(result.matrix, truth)
    total = min(a + b for a, b in zip(pair_s, fit_s))
    base = min(base_s)
    print(
        f"\nkabsch (auto) with pairing, {seconds:.0f} s × 2 sensors, {len(pairing.pairs)} joint pairs: "
        f"{total * 1000:.0f} ms CPU (pairing {min(pair_s) * 1000:.0f} ms, fit {min(fit_s) * 1000:.0f} ms); "
        f"error {rot:.3f}°, {trans * 100:.2f} cm; model {result.extra.get('model')}"
    )
    print(
        f"baseline: one weighted Kabsch over the same pairs {base * 1000:.2f} ms; "
        f"kabsch with pairing / baseline = {total / base:.0f}"
    )


if __name__ == "__main__":
    sys.exit(main())
