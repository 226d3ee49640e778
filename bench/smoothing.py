"""The One Euro filter on the fused output against the raw fusion: jitter and lag on the
simulator, both cores fed the same messages in the same run.

    python bench/smoothing.py [--seconds 20] [--seed 3] [--min-cutoff 1.0] [--beta 1.5] [--d-cutoff 1.0]

* jitter: the RMS frame-to-frame change of the error against the ground truth (mm), i.e. the
  noise that the truth's own motion does not explain;
* lag: the delay (ms) at which the ground truth best matches the output, over the joints
  moving faster than 0.5 m/s (fast gestures, where lag is felt);
* error: median and p90 distance to the truth at the same instant (cm).
"""

from __future__ import annotations

import argparse

import numpy as np

from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.fusion.smoothing import SmoothingSettings
from kuatro.server.pipeline import TimeMerger
from kuatro.sim import (
    SimScene,  # type: ignore[attr-defined]
    scene_sensors,
)

LAGS_MS = np.arange(0, 151, 5)


def run(args: argparse.Namespace) -> dict[str, dict[str, float]]:
    scene = SimScene.around(3, 3.0, 1, args.seed)
    settings = SmoothingSettings(args.min_cutoff, args.beta, args.d_cutoff)
    cores = {
        "raw": FusionCore(scene.true_calibration("sim0")),
        "one euro": FusionCore(scene.true_calibration("sim0"), smoothing=settings),
    }
    clock = VirtualClock(0.0)
    merger = TimeMerger([s.captures(clock) for s in scene_sensors(scene)])
    times, out = [], {name: [] for name in cores}
    for k in range(1, int(args.seconds * 30)):
        t = k / 30
        clock.sleep_until(t)
        for capture in merger.pop_due(t):
            for address, args_ in capture.messages:
                for core in cores.values():
                    core.receive(address, args_, timetag=capture.timetag, arrival_t=capture.t)
        frames = {name: core.step(t) for name, core in cores.items()}
        if t > 1.0 and all(len(f) == 1 for f in frames.values()):
            times.append(t)
            for name, f in frames.items():
                out[name].append(np.where(f.confidence[0][:, None] == 1.0, f.positions[0], np.nan))
    ts = np.array(times)
    truth_at = {lag: scene.truth_many(ts - lag / 1000)[:, 0] for lag in LAGS_MS}  # (frames, 25, 3)
    speed = np.linalg.norm(np.gradient(truth_at[0], ts, axis=0), axis=2)  # (frames, 25)
    fast = speed > 0.5
    figures = {}
    for name, seq in out.items():
        x = np.stack(seq)
        err = x - truth_at[0]
        dist = np.linalg.norm(err, axis=2)
        step = np.diff(err, axis=0)
        jitter = np.sqrt(np.nanmean(np.sum(step**2, axis=2)))
        by_lag = [np.nanmean(np.linalg.norm(x - truth_at[lag], axis=2)[fast]) for lag in LAGS_MS]
        figures[name] = {
            "jitter_mm": jitter * 1000,
            "lag_ms": float(LAGS_MS[int(np.nanargmin(by_lag))]),
            "median_cm": np.nanmedian(dist) * 100,
            "p90_cm": np.nanpercentile(dist, 90) * 100,
        }
    return figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=3)
    defaults = SmoothingSettings()
    ap.add_argument("--min-cutoff", type=float, default=defaults.min_cutoff)
    ap.add_argument("--beta", type=float, default=defaults.beta)
    ap.add_argument("--d-cutoff", type=float, default=defaults.d_cutoff)
    args = ap.parse_args()
    figures = run(args)
    print(
        f"3 sensors, 1 dancer, {args.seconds:.0f} s, seed {args.seed}; min_cutoff {args.min_cutoff}, "
        f"beta {args.beta}, d_cutoff {args.d_cutoff}"
    )
    print(
        f"| {'output':<8} | {'jitter mm':>9} | {'lag ms (fast joints)':>20} | {'error median cm':>15} | {'p90 cm':>6} |"
    )
    print(f"|{'-' * 10}|{'-' * 11}|{'-' * 22}|{'-' * 17}|{'-' * 8}|")
    for name, f in figures.items():
        print(
            f"| {name:<8} | {f['jitter_mm']:>9.2f} | {f['lag_ms']:>20.0f} | {f['median_cm']:>15.2f} | "
            f"{f['p90_cm']:>6.2f} |"
        )
    raw, smooth = figures["raw"], figures["one euro"]
    print(
        f"jitter one euro / raw = {smooth['jitter_mm'] / raw['jitter_mm']:.2f}; "
        f"lag one euro − raw = {smooth['lag_ms'] - raw['lag_ms']:.0f} ms"
    )


if __name__ == "__main__":
    main()
