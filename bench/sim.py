"""How fast the simulator runs: frames per second of ground truth and of one sensor's captures.

    python bench/sim.py [--seconds 60] [--dancers 2] [--sensors 3]

Figures are printed with a baseline measured in the same run (a plain numpy operation of the
same size, `(n, 25, 3)` add), so they compare across machines: a performance of 3 sensors × 2
dancers × 30 fps for minutes needs each sensor frame to take well under 1 ms.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from kuatro.clock import VirtualClock
from kuatro.sim import SimScene, SimulatedSensor, scene_sensors


def _rate(fn, n: int) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        fn(i)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="scene seconds to simulate")
    ap.add_argument("--dancers", type=int, default=2)
    ap.add_argument("--sensors", type=int, default=3)
    args = ap.parse_args()
    frames = int(args.seconds * 30)
    scene = SimScene.around(args.sensors, dancers=args.dancers, seed=1)
    a = np.ones((args.dancers, 25, 3))
    baseline = _rate(lambda i: a + a, 20000)
    truth = _rate(lambda i: scene.truth(i / 30), frames)
    block = 15
    many = _rate(lambda i: scene.truth_many(np.arange(i * block, (i + 1) * block) / 30), frames // block) * block
    captures = SimulatedSensor.from_scene(scene, "sim0").captures(VirtualClock(0.0))
    sensor = _rate(lambda i: next(captures), frames)
    every = [s.captures(VirtualClock(0.0)) for s in scene_sensors(scene)]
    t0 = time.perf_counter()
    for _ in range(frames):
        for c in every:
            next(c)
    all_s = time.perf_counter() - t0
    print(f"scene: {args.sensors} sensors, {args.dancers} dancers, {args.seconds:g} s at 30 fps")
    print(f"baseline numpy add         {baseline:12.0f} /s")
    print(
        f"truth(t)                   {truth:12.0f} frames/s  {1e6 / truth:7.0f} us/frame  ({baseline / truth:.0f}x "
        "baseline)"
    )
    print(
        f"truth_many, {block} at once    {many:12.0f} frames/s  {1e6 / many:7.0f} us/frame  ({baseline / many:.0f}x "
        "baseline)"
    )
    print(
        f"one sensor's captures      {sensor:12.0f} frames/s  {1e6 / sensor:7.0f} us/frame  ({baseline / sensor:.0f}x "
        "baseline)"
    )
    print(
        f"all sensors, real time x   {args.seconds / all_s:12.1f}  ({all_s:.2f} s for {args.seconds:g} s of "
        "performance)"
    )


if __name__ == "__main__":
    main()
