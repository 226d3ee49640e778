"""Simulated webcams end to end: pinhole cameras (``kuatro.sim.pinhole``) watch a scene's
dancers, the webcam sensor's own code turns their landmarks into skeletons, the skeletons are
recorded as takes, calibrated and fused — each step measured against the simulator's truth.
Used by the webcam tests and ``bench/webcam.py``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.calibration.file import CalibrationSet
from kuatro.sim.pinhole import PinholeCamera
from kuatro.sim.scene import SimScene
from kuatro.wire.client import ClientEncoder


@dataclass
class WebcamRun:
    """Per camera: capture times, body frames (camera space) and the truth in camera space."""

    times: np.ndarray
    frames: dict[str, list[BodyFrame]]
    truth_cam: dict[str, np.ndarray]  # (frames, 25, 3) of dancer 0
    truth_world: np.ndarray  # (frames, 25, 3) of dancer 0


def run_webcams(
    scene: SimScene,
    cameras: Sequence[PinholeCamera],
    seconds: float,
    *,
    fps: float = 30.0,
    seed: int = 0,
    person_height_m: float | None = None,
    floor: bool = False,
) -> WebcamRun:
    """Every camera's body frames of ``scene``'s first dancer, through ``webcam.Skeletons``
    (placement, mapping, size settling) exactly as the sensor makes them. ``floor``: each
    camera is told its true height and tilt."""
    from kuatro.plugins.sensors.blazepose import Intrinsics, Placement
    from kuatro.plugins.sensors.webcam import Skeletons

    times = np.arange(0.0, seconds, 1.0 / fps)
    world = scene.truth_many(times)  # (frames, dancers, 25, 3)
    heights = np.array([b.height_m for b in scene.bodies])
    frames: dict[str, list[BodyFrame]] = {}
    truth_cam: dict[str, np.ndarray] = {}
    for k, cam in enumerate(cameras):
        rng = np.random.default_rng([seed, 41, k])
        placement = Placement(
            person_height_m=person_height_m,
            camera_height_m=cam.pose.height_m if floor else None,
            tilt_deg=-cam.pose.pitch_deg if floor else 0.0,
        )
        maker = Skeletons(placement, Intrinsics.from_hfov(cam.width, cam.height, cam.hfov_deg))
        out = []
        for i, t in enumerate(times):
            found = cam.render(world[i, :1], rng, heights[:1])[0]
            out.append(maker.frame(found, float(t), float(t), (cam.width, cam.height)))
        frames[cam.pose.client_id] = out
        truth_cam[cam.pose.client_id] = cam.pose.to_camera(world[:, 0])
    return WebcamRun(times, frames, truth_cam, world[:, 0])


def write_take(run: WebcamRun, path: Path) -> Path:
    """One take of every camera together, as ``kuatro record --sensor webcam:device=0 --sensor
    webcam:device=1 ...`` writes it while someone walks through."""
    from kuatro.wire.take import TakeWriter

    encoders = {cid: ClientEncoder(lambda _cid: "webcam") for cid in run.frames}
    with TakeWriter(path, {"source": "simulated webcams"}) as writer:
        for i, t in enumerate(run.times):
            for cid, frames in run.frames.items():
                for address, args in encoders[cid].messages(frames[i], cid):
                    writer.write(float(t), address, args)
    return Path(path)


def camera_joint_error(run: WebcamRun, client_id: str) -> np.ndarray:
    """Per frame and joint, the distance (m) between the sensor's skeleton and the truth in
    camera space; NaN where nothing was reported."""
    pos = np.stack([f.positions[0] if len(f) else np.full((25, 3), np.nan) for f in run.frames[client_id]])
    return np.linalg.norm(pos - run.truth_cam[client_id], axis=-1)


def fused_joint_error(
    run: WebcamRun, calibration: CalibrationSet, reference: str, client_ids: Sequence[str]
) -> np.ndarray:
    """The fusion core's output from ``client_ids``' frames against the truth, in the reference
    camera's space (the calibration's ``stage`` is dropped): per frame and joint, metres."""
    from kuatro.fusion.core import FusionCore
    from kuatro.server.pipeline import deliver, register

    cal = CalibrationSet(reference=calibration.reference, sensors=calibration.sensors)
    core = FusionCore(cal, compiled=False)
    for cid in client_ids:
        register(core, cid, "webcam")
    errors = []
    for i, t in enumerate(run.times):
        for cid in client_ids:
            deliver(core, cid, run.frames[cid][i])
        out = core.step(float(t))
        if len(out.user_ids) != 1:
            errors.append(np.full(25, np.nan))
            continue
        errors.append(np.linalg.norm(out.positions[0] - run.truth_cam[reference][i], axis=-1))
    return np.array(errors)


def calibration_error(found: CalibrationSet, truth: CalibrationSet, client_id: str) -> tuple[float, float]:
    """Rotation (degrees) and translation (metres) between a found and the true camera →
    reference matrix."""
    a, b = np.asarray(found.matrix(client_id)), np.asarray(truth.matrix(client_id))
    r = a[:3, :3] @ b[:3, :3].T
    angle = float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))))
    return angle, float(np.linalg.norm(a[:3, 3] - b[:3, 3]))


__all__ = ["WebcamRun", "calibration_error", "camera_joint_error", "fused_joint_error", "run_webcams", "write_take"]
