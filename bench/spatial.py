"""What the spatial view costs per frame, against the fusion step it follows.

    python bench/spatial.py [--frames 300] [--people 6] [--speakers 16] [--sensors 8]

Simulated sensors watch simulated dancers; their captures are fed to a ``FusionCore`` and each
``step`` (8 sensors × 6 users by default) is timed: that is the baseline, measured in the same
run. The frames it makes then go through the ``spatial`` view — every output and both laws —
over a ring of 16 speakers, sending to a loopback socket, and each ``update`` + ``tick`` is
timed. Target (issue 8): under 0.2 ms per frame for 6 people and 16 speakers.
"""

from __future__ import annotations

import argparse
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.plugins.views.spatial import SpatialView
from kuatro.sim import SimScene, scene_sensors
from kuatro.spatial import ring
from kuatro.viewhost import ViewHost


def fused_frames(sensors: int, people: int, frames: int) -> tuple[list, np.ndarray]:
    """The core's frames for ``frames`` steps at 30 fps, and the time of each step (s)."""
    scene = SimScene.around(sensors, radius_m=3.5, dancers=people, seed=1)
    core = FusionCore(scene.true_calibration())
    sensors_ = scene_sensors(scene)
    for sensor in sensors_:
        address, register = sensor.register_message()
        core.receive(address, tuple(register), timetag=None, arrival_t=0.0)
    streams = [s.captures(VirtualClock(0.0)) for s in sensors_]
    out, spent = [], []
    for i in range(frames):
        t = (i + 1) / 30
        for stream in streams:
            capture = next(stream)
            for address, args in capture.messages:
                core.receive(address, tuple(args), timetag=capture.t, arrival_t=capture.t)
        t0 = time.perf_counter()
        frame = core.step(t)
        spent.append(time.perf_counter() - t0)
        out.append(frame)
    return out, np.array(spent)


def time_view(argument: str, frames: list) -> np.ndarray:
    view = SpatialView(argument=argument)
    spent = []
    with ViewHost([view], strict=True) as host:
        for frame in frames:
            t0 = time.perf_counter()
            host.update(frame)
            host.tick(frame.t)
            spent.append(time.perf_counter() - t0)
    return np.array(spent)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--people", type=int, default=6)
    ap.add_argument("--speakers", type=int, default=16)
    ap.add_argument("--sensors", type=int, default=8)
    args = ap.parse_args()
    frames, fusion = fused_frames(args.sensors, args.people, args.frames)
    frames = frames[30:]  # the people are all found after the first second
    fusion = fusion[30:]
    seen = np.mean([len(f) for f in frames])
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # bound, never read: the kernel drops
    sink.bind(("127.0.0.1", 0))
    target = f"127.0.0.1:{sink.getsockname()[1]}"
    with tempfile.TemporaryDirectory() as tmp:
        speakers = Path(tmp) / "ring.yaml"
        speakers.write_text(yaml.safe_dump(ring(args.speakers, 4.0).to_dict()))
        f50 = np.median(fusion) * 1e3
        print(
            f"fusion step ({args.sensors} sensors × {args.people} users, {seen:.1f} people per frame): median "
            f"{f50:.3f} ms per frame"
        )
        for law in ("dbap", "vbap"):
            for output in ("gains", "adm-osc", "iem"):
                spent = time_view(f"speakers={speakers},law={law},output={output},target={target}", frames)
                s50, s99 = np.median(spent) * 1e3, np.percentile(spent, 99) * 1e3
                verdict = "ok" if s50 < 0.2 else "OVER the 0.2 ms target"
                print(
                    f"spatial {law:4s} {output:7s} {args.speakers} speakers: median {s50:.3f} ms, p99 {s99:.3f} ms "
                    "per frame"
                    f" = {s50 / f50:.2f}× the fusion step ({verdict})"
                )
    sink.close()


if __name__ == "__main__":
    main()
