"""The in-process path (``kuatro perform``, the Pipeline): time per skeleton from a sensor's body
frame into the fusion core, with arrays (``kuatro.server.pipeline.deliver``) against the OSC-shaped
round trip it replaced (frame → SPEC §2 messages → ``FusionCore.receive`` parsing them back).

    python bench/inprocess.py [--seconds 20] [--dancers 2] [--sensors 3] [--repeat 5]

The frames are simulated first, so only the hand-over is timed (best of ``--repeat`` runs).
Both paths run in the same process on the same frames: the ratio is the figure that compares
across machines. The fused step is timed too, for scale.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.server.pipeline import deliver, register
from kuatro.sim import SimScene, scene_sensors
from kuatro.wire.client import ClientEncoder


def simulate(scene: SimScene, seconds: float) -> list[tuple[str, BodyFrame]]:
    """Every sensor's frames of ``seconds``, in time order."""
    frames = []
    for sensor in scene_sensors(scene, duration_s=seconds):
        frames += [(sensor.client_id, f) for f in sensor.frames(VirtualClock(0.0))]
    frames.sort(key=lambda cf: cf[1].t)
    return frames


def new_core(scene: SimScene) -> FusionCore:
    core = FusionCore(scene.true_calibration())
    for pose in scene.poses:
        register(core, pose.client_id, "simulated")
    return core


def arrays(scene: SimScene, frames: list[tuple[str, BodyFrame]]) -> float:
    core = new_core(scene)
    t0 = time.perf_counter()
    for client_id, frame in frames:
        deliver(core, client_id, frame)
    return time.perf_counter() - t0


def messages(scene: SimScene, frames: list[tuple[str, BodyFrame]]) -> float:
    """The old path: the sensor built SPEC messages (lists of Python floats), the core parsed
    them back into arrays."""
    core = new_core(scene)
    encoder = ClientEncoder(lambda cid: "simulated")
    t0 = time.perf_counter()
    for client_id, frame in frames:
        for address, args in encoder.messages(frame, client_id):
            core.receive(address, args, timetag=frame.timetag, arrival_t=frame.t)
    return time.perf_counter() - t0


def steps(scene: SimScene, frames: list[tuple[str, BodyFrame]]) -> tuple[float, int]:
    core = new_core(scene)
    spent, n, next_step = 0.0, 0, 1 / 30
    for client_id, frame in frames:
        while frame.t > next_step:
            t0 = time.perf_counter()
            core.step(next_step)
            spent += time.perf_counter() - t0
            n += 1
            next_step += 1 / 30
        deliver(core, client_id, frame)
    return spent, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="seconds of performance to simulate")
    ap.add_argument("--dancers", type=int, default=2)
    ap.add_argument("--sensors", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=5, help="runs of each path; the best counts")
    args = ap.parse_args()
    scene = SimScene.around(args.sensors, dancers=args.dancers, seed=1)
    frames = simulate(scene, args.seconds)
    skeletons = sum(int(np.isfinite(f.positions).all(axis=2).any(axis=1).sum()) for _, f in frames)
    old = min(messages(scene, frames) for _ in range(args.repeat))
    new = min(arrays(scene, frames) for _ in range(args.repeat))
    step_s, n_steps = steps(scene, frames)
    per = 1e6 / skeletons
    print(
        f"{args.sensors} sensors, {args.dancers} dancers, {args.seconds:g} s: {len(frames)} frames, {skeletons} "
        "skeletons"
    )
    print(f"messages (baseline: frame → SPEC §2 messages → receive)  {old * per:8.1f} us/skeleton")
    print(
        f"arrays   (deliver)                                         {new * per:8.1f} us/skeleton  ({old / new:.1f}x "
        "faster)"
    )
    print(
        f"for scale, one fused step (core.step)                            {1e6 * step_s / max(n_steps, 1):8.1f} "
        "us/step"
    )


if __name__ == "__main__":
    main()
