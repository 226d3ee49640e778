"""Synthetic Kinect v2 body frames, shaped as the Node.js ``kinect2`` module (and Kinectron)
emits them, for tests that must run without the real recordings of ../shared/data.

The shape is the one described in ../shared/data/README.md: ``[[frame, ...]]``, frame =
``{"bodies": [6 × body], "floorClipPlane": {x, y, z, w}}``; a tracked body has ``bodyIndex``,
``tracked: true``, ``trackingId`` (a string), Kinect ``HandState`` integers and 25 joints in
JointType order, each with ``cameraX/Y/Z`` (metres), ``depthX/Y``, ``colorX/Y`` (normalised
image coordinates) and an orientation quaternion; an untracked body is only
``{"bodyIndex", "tracked": false}``. No timestamps and no per-joint tracking state.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from bodies import body_at

# Kinect v2 depth camera, normalised image coordinates: x/z·f + ½ (about 70° × 60° field of view).
_FX, _FY = 0.71, 0.87


def squatting_body(count: int, *, z_m: float = 2.0) -> np.ndarray:
    """``(count, 25, 3)``: a person facing the sensor ``z_m`` away (camera space: the sensor
    looks along +z), squatting once every 2 s at 30 fps: everything above the knees sinks."""
    t = np.arange(count) / 30.0
    depth = 0.25 * (0.5 - 0.5 * np.cos(2 * np.pi * t / 2.0))
    frames = np.repeat(body_at(0.05, z_m)[None], count, axis=0)
    above_knees = frames[..., 1] > 0.5
    frames[..., 1] -= np.where(above_knees, depth[:, None], 0.0)
    frames[..., 1] -= 0.9  # the sensor is 0.9 m above the floor
    return frames


def kinect2_frames(count: int, *, tracking_id: str = "72057594037927936") -> list[dict[str, Any]]:
    """``count`` frames of one tracked body in slot 0 (the other five slots empty), its hands
    cycling through the Kinect states 0..4 once a second."""
    positions = squatting_body(count)
    frames = []
    for k, joints in enumerate(positions):
        hand = (k // 30) % 5
        body = {
            "bodyIndex": 0,
            "tracked": True,
            "trackingId": tracking_id,
            "leftHandState": hand,
            "rightHandState": (hand + 2) % 5,
            "joints": [_joint(p) for p in joints],
        }
        others = [{"bodyIndex": i, "tracked": False} for i in range(1, 6)]
        frames.append({"bodies": [body, *others], "floorClipPlane": {"x": 0.0, "y": 1.0, "z": 0.0, "w": 0.9}})
    return frames


def _joint(p: np.ndarray) -> dict[str, float]:
    x, y, z = (float(v) for v in p)
    u, v = 0.5 + _FX * x / z / 2, 0.5 - _FY * y / z / 2
    return {
        "depthX": u,
        "depthY": v,
        "colorX": u,
        "colorY": v,
        "cameraX": x,
        "cameraY": y,
        "cameraZ": z,
        "orientationX": 0.0,
        "orientationY": 1.0,
        "orientationZ": 0.0,
        "orientationW": 0.0,
    }


def write_kinect2_json(path: Path, frames: list[dict[str, Any]]) -> Path:
    """The file as the ``kinect2`` module's recorders write it: one list of frames in a list."""
    path.write_text(json.dumps([frames]))
    return path
