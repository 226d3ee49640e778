"""A simulated webcam: a pinhole camera that sees the simulator's dancers as MediaPipe Pose
would report them — 33 BlazePose landmarks, as image landmarks (normalised to the image, y
down) with a visibility, and as metric world landmarks around the middle of the hips (x right,
y down, z away from the camera, the axes MediaPipe uses).

The landmarks are built from the ground-truth joints of ``kuatro.sim.body`` so that the mapping
of SPEC.md §10 gives those joints back where it can (Hand = mean of wrist, index and pinky is
exact by construction; the head's landmarks sit around the Head joint, which is mid-ear); what
it cannot give back exactly (SpineMid, Neck: interpolated) is part of the error the tests
measure. Faults: pixel noise on the image landmarks, noise and a size error on the world
landmarks (MediaPipe does not know how tall someone is), lower visibility and larger errors for
landmarks hidden behind the torso or outside the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kuatro.sim.camera import SensorPose, occluded
from kuatro.skeleton import JOINT_INDEX

_J = JOINT_INDEX
N_LANDMARKS = 33

# For each landmark, the joint whose occlusion it shares.
_NEAREST = np.array(
    [
        _J[n]
        for n in (
            "Head",
            "Head",
            "Head",
            "Head",
            "Head",
            "Head",
            "Head",
            "Head",
            "Head",
            "Head",
            "Head",
            "ShoulderLeft",
            "ShoulderRight",
            "ElbowLeft",
            "ElbowRight",
            "WristLeft",
            "WristRight",
            "HandTipLeft",
            "HandTipRight",
            "HandTipLeft",
            "HandTipRight",
            "ThumbLeft",
            "ThumbRight",
            "HipLeft",
            "HipRight",
            "KneeLeft",
            "KneeRight",
            "AnkleLeft",
            "AnkleRight",
            "AnkleLeft",
            "AnkleRight",
            "FootLeft",
            "FootRight",
        )
    ]
)

# Face landmarks around the Head joint, (left, up, forward) metres in the head's frame; the
# ears (7, 8) are symmetric about it, so mid-ear is the Head joint.
_FACE = np.array(
    [
        (0.0, -0.01, 0.10),  # nose
        (0.015, 0.03, 0.085),
        (0.032, 0.03, 0.083),
        (0.047, 0.03, 0.078),  # left eye inner, eye, outer
        (-0.015, 0.03, 0.085),
        (-0.032, 0.03, 0.083),
        (-0.047, 0.03, 0.078),  # right eye
        (0.075, 0.0, 0.0),
        (-0.075, 0.0, 0.0),  # left ear, right ear
        (0.025, -0.05, 0.085),
        (-0.025, -0.05, 0.085),  # mouth left, right
    ]
)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.sqrt((v * v).sum(-1, keepdims=True)), 1e-9)


def landmarks_from_joints(joints: np.ndarray) -> np.ndarray:
    """World joints ``(n, 25, 3)`` (SPEC §1 names, any right-handed frame with +y up) → the 33
    BlazePose landmarks ``(n, 33, 3)`` in the same frame."""
    j = np.asarray(joints, dtype=float)
    left = _unit(j[:, _J["ShoulderLeft"]] - j[:, _J["ShoulderRight"]])
    up = _unit(j[:, _J["Head"]] - j[:, _J["Neck"]])
    up = _unit(up - (up * left).sum(-1, keepdims=True) * left)
    forward = np.cross(left, up)  # body frame: x left, y up, z = x × y forward
    basis = np.stack([left, up, forward], axis=1)  # (n, 3, 3): rows are the axes
    out = np.empty((j.shape[0], N_LANDMARKS, 3))
    out[:, :11] = j[:, None, _J["Head"]] + _FACE @ basis
    for k, side in enumerate(("Left", "Right")):
        out[:, 11 + k] = j[:, _J["Shoulder" + side]]
        out[:, 13 + k] = j[:, _J["Elbow" + side]]
        out[:, 15 + k] = j[:, _J["Wrist" + side]]
        wrist, tip, hand = j[:, _J["Wrist" + side]], j[:, _J["HandTip" + side]], j[:, _J["Hand" + side]]
        out[:, 17 + k] = 3 * hand - wrist - tip  # pinky: so that mean(wrist, index, pinky) is the Hand joint
        out[:, 19 + k] = tip  # index
        out[:, 21 + k] = j[:, _J["Thumb" + side]]
        out[:, 23 + k] = j[:, _J["Hip" + side]]
        out[:, 25 + k] = j[:, _J["Knee" + side]]
        ankle, foot = j[:, _J["Ankle" + side]], j[:, _J["Foot" + side]]
        out[:, 27 + k] = ankle
        out[:, 29 + k] = ankle + 0.45 * (ankle - foot) - np.array([0.0, 0.055, 0.0])  # heel: behind and below
        out[:, 31 + k] = foot
    return out


@dataclass(frozen=True)
class PoseLandmarks:
    """What MediaPipe reports of one person in one image. ``image`` ``(33, 3)``: x, y normalised
    to the image (0..1, y down) and MediaPipe's relative depth; ``world`` ``(33, 3)`` metres
    around the middle of the hips (x right, y down, z away); ``visibility`` ``(33,)``."""

    image: np.ndarray
    world: np.ndarray
    visibility: np.ndarray


@dataclass(frozen=True)
class PinholeCamera:
    """A webcam at ``pose`` (SPEC §1 axes), ``width`` × ``height`` pixels, horizontal field of
    view ``hfov_deg``, with MediaPipe-like errors."""

    pose: SensorPose
    width: int = 640
    height: int = 480
    hfov_deg: float = 60.0
    pixel_noise: float = 1.5  # standard deviation of an image landmark, pixels
    world_noise_m: float = 0.015  # of a world landmark, metres
    hidden_noise_m: float = 0.05  # of a hidden (guessed) world landmark
    size_error: float = 0.0  # MediaPipe's world landmarks are (1 + size_error) times too large
    nominal_height_m: float | None = None  # or: MediaPipe scales everyone to this stature

    @property
    def focal_px(self) -> float:
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    def project(self, cam: np.ndarray) -> np.ndarray:
        """Camera-space points ``(..., 3)`` (SPEC §1 axes) → pixels ``(..., 2)`` (u right, v down)."""
        f = self.focal_px
        z = np.maximum(cam[..., 2], 1e-6)
        return np.stack([self.width / 2 - f * cam[..., 0] / z, self.height / 2 - f * cam[..., 1] / z], -1)

    def render(
        self, joints_world: np.ndarray, rng: np.random.Generator, heights_m: np.ndarray | None = None
    ) -> list[PoseLandmarks | None]:
        """MediaPipe's report for each dancer ``(n, 25, 3)`` world joints: None for one it would
        not find (hips or shoulders off the image, or behind the camera)."""
        joints_world = np.asarray(joints_world, dtype=float)
        n = joints_world.shape[0]
        if n == 0:
            return []
        cam_joints = self.pose.to_camera(joints_world)
        self_hidden, other_hidden = occluded(cam_joints)
        hidden = (self_hidden | other_hidden)[:, _NEAREST]
        cam = self.pose.to_camera(landmarks_from_joints(joints_world))  # (n, 33, 3)
        px = self.project(cam)
        inside = (
            (cam[..., 2] > 0.2)
            & (px[..., 0] >= 0)
            & (px[..., 0] < self.width)
            & (px[..., 1] >= 0)
            & (px[..., 1] < self.height)
        )
        out: list[PoseLandmarks | None] = []
        for i in range(n):
            if not inside[i, [11, 12, 23, 24]].all():
                out.append(None)
                continue
            vis = np.where(inside[i], np.where(hidden[i], 0.35, 0.97), 0.05)
            vis = np.clip(vis + rng.normal(0, 0.02, N_LANDMARKS), 0, 1)
            image_px = (
                px[i] + rng.normal(0, self.pixel_noise, (N_LANDMARKS, 2)) * np.where(hidden[i], 3.0, 1.0)[:, None]
            )
            cv = cam[i] * np.array([-1.0, -1.0, 1.0])  # SPEC §1 → MediaPipe's (x right, y down, z away)
            world = cv - (cv[23] + cv[24]) / 2
            scale = 1.0 + self.size_error
            if self.nominal_height_m is not None and heights_m is not None:
                scale *= self.nominal_height_m / float(heights_m[i])
            sigma = np.where(hidden[i] | ~inside[i], self.hidden_noise_m, self.world_noise_m)
            world = scale * world + rng.normal(0, 1, (N_LANDMARKS, 3)) * sigma[:, None]
            z_rel = (
                (world[:, 2] - world[:, 2].mean()) / max(self.width, 1) * self.focal_px / max(cv[23:25, 2].mean(), 0.2)
            )
            image = np.column_stack([image_px[:, 0] / self.width, image_px[:, 1] / self.height, z_rel])
            out.append(PoseLandmarks(image, world, vis))
        return out


__all__ = ["N_LANDMARKS", "PinholeCamera", "PoseLandmarks", "landmarks_from_joints"]
