"""Record the fusion core's scene frames of a few simulated performances, or compare them with a
recording: a regression check for changes that must not change what the core outputs.

    python bench/scenes.py record DIR     # every run, compiled and numpy cores, into DIR
    python bench/scenes.py compare DIR    # the same runs now against DIR's: ids, new/lost users
                                          # equal, positions bit-equal (numpy within 1e-15 of compiled)

The runs: 8 sensors × 6 dancers (seeds 1, 2, 3), 2 × 2, 6 × 5 with sensors dropping out (one
silent for a second, one for a second and a half, one for good, long enough to expire), and
8 × 6 with live re-calibration (the drift monitor watching; the step that gathers its views).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.scene import SceneFrame
from kuatro.server.pipeline import TimeMerger
from kuatro.sim import SimScene, scene_sensors

# name → (sensors, dancers, seed, seconds, silences {client id: (from, to)}, drift monitor)
RUNS: dict[str, tuple[int, int, int, float, dict[str, tuple[float, float]], bool]] = {
    "8x6-seed1": (8, 6, 1, 6.0, {}, False),
    "8x6-seed2": (8, 6, 2, 6.0, {}, False),
    "8x6-seed3": (8, 6, 3, 6.0, {}, False),
    "2x2": (2, 2, 1, 6.0, {}, False),
    "6x5-dropouts": (6, 5, 4, 9.0, {"sim1": (2.0, 3.0), "sim3": (3.0, 4.5), "sim4": (2.5, 1e9)}, False),
    "8x6-monitor": (8, 6, 1, 4.0, {}, True),
}


def feed(core: FusionCore) -> Callable[[str, tuple[Any, ...], float | None, float], None]:
    """The core's door for a Client→Server message (``receive``; ``receive_message`` before it)."""
    door = getattr(core, "receive", None) or core.receive_message  # type: ignore[attr-defined]
    return lambda address, args, timetag, arrival: door(address, args, timetag=timetag, arrival_t=arrival)


def play(name: str, compiled: bool) -> Iterator[SceneFrame]:
    """The scene frames of run ``name`` from a fresh core."""
    sensors, dancers, seed, seconds, silences, monitored = RUNS[name]
    scene = SimScene.around(sensors, 3.0, dancers, seed)
    calibration = scene.true_calibration("sim0")
    monitor = None
    if monitored:
        from kuatro.calibration.live import DriftMonitor

        monitor = DriftMonitor(calibration)
    core = FusionCore(calibration, compiled=compiled, monitor=monitor)
    receive = feed(core)
    clock = VirtualClock(0.0)
    merger = TimeMerger([s.captures(clock) for s in scene_sensors(scene)])
    for k in range(1, int(seconds * 30)):
        t = k / 30
        clock.sleep_until(t)
        for capture in merger.pop_due(t):
            client = capture.messages[0][1][0] if capture.messages else ""
            silent = silences.get(client)
            if silent is not None and silent[0] <= capture.t < silent[1]:
                continue
            for address, args in capture.messages:
                receive(address, args, capture.timetag, capture.t)
        yield core.step(t)


def record(name: str, compiled: bool) -> dict[str, np.ndarray]:
    """One run as arrays: the frames' ids, positions, confidences and hands stacked (padded with
    -1 / NaN to the most people of a frame), and the new and lost users of each step."""
    frames = list(play(name, compiled))
    width = max(len(f.user_ids) for f in frames)
    n = len(frames)
    ids = np.full((n, width), -1, dtype=np.int64)
    pos = np.full((n, width, 25, 3), np.nan)
    conf = np.full((n, width, 25), np.nan)
    hands = np.full((n, width, 2), -1, dtype=np.int64)
    centres = np.full((n, width, 3), np.nan)
    events: list[str] = []
    for i, f in enumerate(frames):
        m = len(f.user_ids)
        ids[i, :m], pos[i, :m], conf[i, :m], hands[i, :m] = f.user_ids, f.positions, f.confidence, f.hands
        centres[i, : len(f.new_users)] = np.reshape(f.new_user_centres, (-1, 3))
        events.append(f"{f.new_users}|{f.lost_users}")
    return {
        "ids": ids,
        "positions": pos,
        "confidence": conf,
        "hands": hands,
        "events": np.array(events),
        "centres": centres,
    }


def compare(a: dict[str, np.ndarray], b: dict[str, np.ndarray], exact: bool) -> str | None:
    """What differs between two recordings (None: nothing)."""
    for key in ("ids", "hands", "events"):
        if not np.array_equal(a[key], b[key]):
            return f"{key} differ"
    for key in ("positions", "confidence", "centres"):
        if exact:
            if not np.array_equal(a[key], b[key], equal_nan=True):
                return f"{key} not bit-equal (max diff {np.nanmax(np.abs(a[key] - b[key])):.3g})"
        elif not np.allclose(a[key], b[key], rtol=0, atol=1e-15, equal_nan=True):
            return f"{key} differ by {np.nanmax(np.abs(a[key] - b[key])):.3g}"
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=("record", "compare"))
    ap.add_argument("directory", type=Path)
    args = ap.parse_args()
    args.directory.mkdir(parents=True, exist_ok=True)
    failed = 0
    for name in RUNS:
        for compiled in (True, False):
            path = args.directory / f"{name}-{'compiled' if compiled else 'numpy'}.npz"
            now = record(name, compiled)
            if args.action == "record":
                np.savez(path, **now)
                print(f"{path}: {len(now['ids'])} frames")
                continue
            before = dict(np.load(path))
            problem = compare(before, now, exact=True)
            if not compiled:  # the numpy path against the compiled one, as before
                with np.load(args.directory / f"{name}-compiled.npz") as c:
                    problem = problem or compare(dict(c), now, exact=False)
            print(f"{path.name}: {problem or 'the same'}")
            failed += problem is not None
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
