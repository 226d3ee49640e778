"""Live re-calibration against the first calibration: two simulated sensors, one bumped by 15°
and 36 cm at 10 s; the fused error 8 s later as a ratio to the error before the bump (the same
run is its own baseline), and how far the re-calibrated matrix is from the sensor's new pose.

Then what the monitor costs the server's step (issue 10: a refit inside ``poll`` stalled output
for tens of milliseconds): each configuration runs paced in real time (30 fps, as on stage, so a
worker thread has the time it would have), and every ``FusionCore.step`` is timed, with the part
spent in the monitor's ``observe``/``poll``. The baseline, measured in the same run, is the
blocking refit (the fit inline, its result taken up at once: what the monitor did before).

    python bench/recalibration.py [--seeds 4 5 6] [--dancers 1]
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[1] / "tests"))

from test_live_recalibration import Bumped  # noqa: E402
from test_live_recalibration_accuracy import BUMP_AT, fused_error  # noqa: E402

from bodies import yaw_matrix  # noqa: E402
from kuatro.calibration.live import DriftMonitor, InlineExecutor, worker_thread  # noqa: E402
from kuatro.calibration.rigid import transform_error  # noqa: E402
from kuatro.clock import VirtualClock  # noqa: E402
from kuatro.fusion.core import FusionCore  # noqa: E402
from kuatro.server.pipeline import Pipeline  # noqa: E402
from kuatro.sim.scene import SimScene  # noqa: E402
from kuatro.sim.sensor import SimulatedSensor  # noqa: E402


class PacedClock(VirtualClock):
    """Virtual time that also passes in real time: ``sleep_until(t)`` returns at the real
    instant ``t`` maps to, so the run is repeatable and a worker thread gets stage timing."""

    def __init__(self, start: float = 0.0) -> None:
        super().__init__(start)
        self._origin = time.perf_counter() - start

    def sleep_until(self, t: float) -> None:
        delay = self._origin + t - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        super().sleep_until(t)


def _timed(fn: Callable[..., Any], into: list[float]) -> Callable[..., Any]:
    def call(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            into.append(time.perf_counter() - t0)

    return call


def run(seed: int, mode: str, dancers: int = 1) -> dict[str, float]:
    """One bumped performance; ``mode`` ``blocking`` (the old monitor) or ``worker`` (the
    server's: ``worker_thread()``)."""
    scene = SimScene.around(2, radius_m=3.0, dancers=dancers, seed=seed)
    calibration = scene.true_calibration("sim0")
    if mode == "blocking":
        monitor = DriftMonitor(calibration, executor=InlineExecutor(), publish_after_s=0.0)
    else:
        monitor = DriftMonitor(calibration, executor=worker_thread())
    core = FusionCore(calibration, monitor=monitor)
    bump = yaw_matrix(15.0, (-0.36, 0.0, 0.0))
    sensors = [SimulatedSensor.from_scene(scene, p.client_id) for p in scene.poses]
    sensors[1] = Bumped(sensors[1], bump, BUMP_AT)
    in_monitor: list[float] = []
    monitor.observe = _timed(monitor.observe, in_monitor)  # type: ignore[method-assign]
    monitor.poll = _timed(monitor.poll, in_monitor)  # type: ignore[method-assign]
    steps: list[float] = []
    per_step: list[float] = []
    step = core.step

    def timed_step(now: float) -> Any:
        mark = len(in_monitor)
        t0 = time.perf_counter()
        frame = step(now)
        steps.append(time.perf_counter() - t0)
        per_step.append(sum(in_monitor[mark:]))
        return frame

    core.step = timed_step  # type: ignore[method-assign]
    errors = [
        (f.t, fused_error(f, scene.truth(f.t))) for f in Pipeline(core, sensors, PacedClock(0.0)).frames(BUMP_AT + 9)
    ]
    t, e = np.array(errors).T
    before = float(np.nanmedian(e[(t > BUMP_AT - 6) & (t < BUMP_AT)]))
    after = float(np.nanmedian(e[(t > BUMP_AT + 7.5) & (t < BUMP_AT + 8.5)]))
    rot, trans = transform_error(calibration.matrix("sim1"), scene.true_calibration("sim0").matrix("sim1") @ bump)
    s = np.array(steps) * 1000
    return {
        "before": before,
        "after": after,
        "rot": rot,
        "trans": trans,
        "monitor_max_ms": max(per_step) * 1000,
        "step_p99_ms": float(np.percentile(s, 99)),
        "step_max_ms": float(s.max()),
        "step_p50_ms": float(np.median(s)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[4, 5, 6])
    ap.add_argument("--dancers", type=int, default=1, help="more dancers: longer windows, bigger refits")
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    print(
        f"| {'seed':>4} | {'monitor':>8} | {'before cm':>9} | {'8 s after cm':>12} | {'after / before':>14} | "
        f"{'matrix off °':>12} "
        f"| {'cm':>5} | {'worst monitor ms':>16} | {'step p50 ms':>11} | {'step p99 ms':>11} | {'step max ms':>11} |"
    )
    print("|" + "|".join("-" * width for width in (6, 10, 11, 14, 16, 14, 7, 18, 13, 13, 13)) + "|")
    ratios: dict[str, list[float]] = {"worst": [], "p99": []}
    for seed in args.seeds:
        rows = {mode: run(seed, mode, args.dancers) for mode in ("blocking", "worker")}
        for mode, r in rows.items():
            print(
                f"| {seed:>4} | {mode:>8} | {r['before'] * 100:>9.2f} | {r['after'] * 100:>12.2f} | "
                f"{r['after'] / r['before']:>14.2f} "
                f"| {r['rot']:>12.2f} | {r['trans'] * 100:>5.1f} | {r['monitor_max_ms']:>16.2f} | "
                f"{r['step_p50_ms']:>11.3f} "
                f"| {r['step_p99_ms']:>11.3f} | {r['step_max_ms']:>11.2f} |"
            )
        ratios["worst"].append(rows["worker"]["monitor_max_ms"] / rows["blocking"]["monitor_max_ms"])
        ratios["p99"].append(rows["worker"]["step_p99_ms"] / rows["blocking"]["step_p99_ms"])
    print(
        f"worker / blocking: worst time in the monitor per step {', '.join(f'{r:.2f}' for r in ratios['worst'])}; "
        f"step p99 {', '.join(f'{r:.2f}' for r in ratios['p99'])}"
    )


if __name__ == "__main__":
    main()
