"""Virtual depth sensors: where they stand (``SensorPose``), what goes wrong (``SensorFaults``)
and what they report of the dancers (``VirtualSensor``).

Camera space follows the Kinect v2 (SPEC.md §1): origin at the sensor, +y up, +z out of the lens
towards the scene, +x to the sensor's left; right-handed, so camera → world is a rigid
transform ``p_world = R · p_cam + origin`` with ``R = Ry(yaw) · Rx(−pitch)``.

Faults, all drawn from the sensor's own seeded generator: Gaussian joint noise (larger for hands
and feet), joints hidden behind a torso (the dancer's own or another's) or outside the view
become *inferred* (confidence 0.5, larger errors) or, a limb at a time, *lost* (not reported),
a small fraction of gross outliers, episodes of left/right swaps while a dancer faces away,
bodies that appear after being in view for ``acquire_s`` and disappear after ``lose_s`` out of
view (user ids 0..5, handed out in rotation so a returning body usually gets another id), and
hand states that are sometimes ``unknown``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.skeleton import INFERRED, JOINT_INDEX, JOINTS, N_JOINTS, TRACKED, HandState

MAX_USERS = 6  # Kinect v2 tracks six bodies, ids 0..5


@dataclass(frozen=True)
class SensorPose:
    """A sensor in the world: floor ``position`` (x, z), lens ``height_m`` above the floor,
    ``yaw_deg`` (0 looks along world +z, 90 along +x) and ``pitch_deg`` (negative tilts down)."""

    client_id: str
    position: tuple[float, float] = (0.0, 0.0)
    height_m: float = 1.2
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        if not self.client_id:
            raise ValueError("a sensor pose needs a client_id")
        if not 0.0 < self.height_m < 5.0 or not -60 <= self.pitch_deg <= 60:
            raise ValueError(
                f"sensor {self.client_id}: height_m {self.height_m} or pitch_deg {self.pitch_deg} out of range"
            )

    @classmethod
    def looking_at(
        cls,
        client_id: str,
        position: tuple[float, float],
        target: tuple[float, float] = (0.0, 0.0),
        *,
        height_m: float = 1.2,
        target_height_m: float = 0.9,
    ) -> SensorPose:
        """A sensor at ``position`` aimed at the floor point ``target``, ``target_height_m`` up."""
        dx, dz = target[0] - position[0], target[1] - position[1]
        yaw = math.degrees(math.atan2(dx, dz))
        pitch = math.degrees(math.atan2(target_height_m - height_m, math.hypot(dx, dz)))
        return cls(client_id, (float(position[0]), float(position[1])), float(height_m), yaw, pitch)

    @property
    def origin(self) -> np.ndarray:
        """The lens in world coordinates (x, y, z)."""
        return np.array([self.position[0], self.height_m, self.position[1]], dtype=float)

    @property
    def rotation(self) -> np.ndarray:
        """Camera → world rotation (3, 3)."""
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(-pitch), math.sin(-pitch)
        ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
        return ry @ rx

    def camera_to_world(self) -> np.ndarray:
        """``p_world = M · [p_cam, 1]`` (4, 4)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.origin
        return m

    def world_to_camera(self) -> np.ndarray:
        m = np.eye(4)
        r = self.rotation
        m[:3, :3] = r.T
        m[:3, 3] = -r.T @ self.origin
        return m

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` → camera space."""
        return (np.asarray(points) - self.origin) @ self.rotation

    def to_world(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points) @ self.rotation.T + self.origin


@dataclass(frozen=True)
class SensorFaults:
    """What goes wrong, and the sensor's view. Rates are per reported joint or per second."""

    noise_m: float = 0.01  # per-axis standard deviation of a tracked trunk joint
    inferred_noise_m: float = 0.04
    outlier_rate: float = 0.02  # fraction of reported joints with a gross error
    outlier_m: tuple[float, float] = (0.2, 0.5)
    lost_limb_rate: float = 0.5  # chance that a hidden limb is dropped rather than inferred
    swap_rate_hz: float = 0.15  # left/right swap episodes per second while facing away
    hand_unknown_rate: float = 0.05
    fov_h_deg: float = 70.6
    fov_v_deg: float = 60.0
    min_depth_m: float = 0.5
    max_depth_m: float = 4.5
    acquire_s: float = 0.3
    lose_s: float = 0.1
    clock_offset_s: float = 0.005  # the largest constant clock offset
    clock_drift: float = 3e-5  # the largest clock rate error (30 ppm)
    fps: float = 30.0
    occlusion: bool = True

    def __post_init__(self) -> None:
        for name in ("noise_m", "inferred_noise_m", "swap_rate_hz", "clock_offset_s", "clock_drift"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative, got {getattr(self, name)}")
        for name in ("outlier_rate", "lost_limb_rate", "hand_unknown_rate"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be within 0..1, got {getattr(self, name)}")
        if not 0 < self.min_depth_m < self.max_depth_m or self.fps <= 0:
            raise ValueError("depth range must be 0 < min_depth_m < max_depth_m and fps > 0")

    @classmethod
    def perfect(cls, **changes: Any) -> SensorFaults:
        """No noise, outliers, swaps, dropped limbs, unknown hands or clock errors (the view,
        occlusion and tracking delays stay)."""
        base = cls(
            noise_m=0.0,
            inferred_noise_m=0.0,
            outlier_rate=0.0,
            lost_limb_rate=0.0,
            swap_rate_hz=0.0,
            hand_unknown_rate=0.0,
            clock_offset_s=0.0,
            clock_drift=0.0,
        )
        return replace(base, **changes)


def in_view(pose: SensorPose, faults: SensorFaults, points_world: np.ndarray) -> np.ndarray:
    """Which world points ``(..., 3)`` lie inside the sensor's field of view and depth range."""
    return _in_view_cam(pose.to_camera(points_world), faults)


def _in_view_cam(cam: np.ndarray, faults: SensorFaults) -> np.ndarray:
    x, y, z = cam[..., 0], cam[..., 1], cam[..., 2]
    tan_h = math.tan(math.radians(faults.fov_h_deg / 2))
    tan_v = math.tan(math.radians(faults.fov_v_deg / 2))
    return (z > faults.min_depth_m) & (z < faults.max_depth_m) & (np.abs(x) < z * tan_h) & (np.abs(y) < z * tan_v)


_J = JOINT_INDEX
# Per-joint noise relative to the trunk: hands, feet and their tips jitter most on a Kinect.
JOINT_NOISE_SCALE = np.ones(N_JOINTS)
for _name, _scale in {
    "Elbow": 1.3,
    "Knee": 1.3,
    "Wrist": 1.6,
    "Ankle": 1.6,
    "Hand": 2.0,
    "Foot": 2.0,
    "HandTip": 2.5,
    "Thumb": 2.5,
}.items():
    for _side in ("Left", "Right"):
        JOINT_NOISE_SCALE[_J[_name + _side]] = _scale
# Limbs that are dropped together: 0 trunk and head (never dropped), 1/2 arms, 3/4 legs.
LIMB = np.zeros(N_JOINTS, dtype=int)
for _i, _name in enumerate(JOINTS):
    if any(_name.startswith(p) for p in ("Elbow", "Wrist", "Hand", "Thumb")):
        LIMB[_i] = 1 if _name.endswith("Left") else 2
    elif any(_name.startswith(p) for p in ("Knee", "Ankle", "Foot")):
        LIMB[_i] = 3 if _name.endswith("Left") else 4
# The joint each joint becomes when left and right are swapped.
MIRROR = np.array([_J[n.replace("Left", "\0").replace("Right", "Left").replace("\0", "Right")] for n in JOINTS])
AWAY_FACING = -0.6  # a body turned more than ~127° from the sensor faces away from it
# Seen from behind, a Kinect cannot make out hands and feet: they become inferred or lost.
AWAY_HIDDEN = np.zeros(N_JOINTS, dtype=bool)
for _name in ("Wrist", "Hand", "HandTip", "Thumb", "Foot"):
    AWAY_HIDDEN[[_J[_name + "Left"], _J[_name + "Right"]]] = True
_TRUNK_VIEW = np.array(
    [
        _J[n]
        for n in (
            "SpineBase",
            "SpineMid",
            "SpineShoulder",
            "Neck",
            "Head",
            "ShoulderLeft",
            "ShoulderRight",
            "HipLeft",
            "HipRight",
        )
    ]
)
_SELF_SAFE = np.zeros(N_JOINTS, dtype=bool)  # joints on the torso's axis: never behind it
_SELF_SAFE[[_J[n] for n in ("SpineBase", "SpineMid", "SpineShoulder", "Neck", "Head")]] = True
TORSO_RADIUS_M = 0.15


@functools.lru_cache(maxsize=8)
def _own(n: int) -> np.ndarray:
    return np.eye(n, dtype=bool)[:, None, :]


def occluded(cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joints hidden behind a torso, seen from the camera at the origin: ``(self, others)``,
    both ``(n, 25)``. Each torso is a capsule around SpineBase–SpineShoulder; a joint is hidden
    when its image falls within the capsule's image and it lies behind the capsule's axis."""
    n = cam.shape[0]
    a = cam[:, _J["SpineBase"]]  # (m, 3) capsule ends
    b = cam[:, _J["SpineShoulder"]]
    za = np.maximum(a[:, 2], 1e-3)
    zb = np.maximum(b[:, 2], 1e-3)
    ia = a[:, :2] / za[:, None]
    ib = b[:, :2] / zb[:, None]
    zp = np.maximum(cam[..., 2], 1e-3)
    ip = cam[..., :2] / zp[..., None]  # (n, 25, 2)
    ab = ib - ia  # (m, 2)
    rel = ip[:, :, None, :] - ia[None, None]  # (n, 25, m, 2)
    u = np.clip((rel * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    closest = ia + u[..., None] * ab
    gap = ip[:, :, None, :] - closest
    dist = np.sqrt((gap * gap).sum(-1))
    z_axis = za + u * (zb - za)
    hidden = (dist < TORSO_RADIUS_M / z_axis) & (zp[..., None] > z_axis + 0.06)
    own = _own(n)  # (n, 1, m): capsule m is the joint's own body
    self_hidden = (hidden & own).any(-1) & ~_SELF_SAFE
    other_hidden = (hidden & ~own).any(-1)
    return self_hidden, other_hidden


def facing(cam: np.ndarray) -> np.ndarray:
    """How much each body faces the camera: +1 straight at it, −1 back to it, ``(n,)``."""
    j = cam[:, _FACING_JOINTS]  # ShoulderLeft, ShoulderRight, HipLeft, HipRight, SpineShoulder, SpineBase, SpineMid
    left = j[:, 0] - j[:, 1] + j[:, 2] - j[:, 3]
    up = j[:, 4] - j[:, 5]
    forward = np.stack(
        [
            left[:, 1] * up[:, 2] - left[:, 2] * up[:, 1],
            left[:, 2] * up[:, 0] - left[:, 0] * up[:, 2],
            left[:, 0] * up[:, 1] - left[:, 1] * up[:, 0],
        ],
        axis=-1,
    )
    to_camera = -j[:, 6]
    dot = (forward * to_camera).sum(-1)
    norms = np.sqrt((forward * forward).sum(-1) * (to_camera * to_camera).sum(-1))
    return dot / np.maximum(norms, 1e-12)


_FACING_JOINTS = np.array(
    [_J[n] for n in ("ShoulderLeft", "ShoulderRight", "HipLeft", "HipRight", "SpineShoulder", "SpineBase", "SpineMid")]
)


@dataclass
class Observation:
    """What a sensor reports of ``n`` dancers at one instant (camera space). ``user_id[i]`` is
    −1 for a dancer it does not track; lost joints are NaN with confidence 0."""

    t: float
    user_id: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray
    hands: np.ndarray
    new: list[int]
    lost: list[int]
    swapped: np.ndarray
    facing: np.ndarray


class VirtualSensor:
    """One sensor's view of the dancers, with its faults. Stateful: call ``observe`` with
    increasing times (a fresh instance replays identically)."""

    def __init__(self, pose: SensorPose, faults: SensorFaults, rng: np.random.Generator, n_dancers: int) -> None:
        self.pose = pose
        self.faults = faults
        self.rng = rng
        n = n_dancers
        self._rot = pose.rotation
        self._origin = pose.origin
        self.user_id = np.full(n, -1)
        self._seen = np.zeros(n, dtype=int)
        self._unseen = np.zeros(n, dtype=int)
        self._limb_lost = np.zeros((n, 5), dtype=bool)
        self._limb_redraw = np.zeros((n, 5))
        self._hand_unknown = np.zeros((n, 2), dtype=bool)
        self._hand_redraw = np.zeros((n, 2))
        self._swap_until = np.full(n, -math.inf)
        self._next_id = 0
        self._acquire = max(1, round(faults.acquire_s * faults.fps))
        self._lose = max(1, round(faults.lose_s * faults.fps))
        self._sigma = faults.noise_m * JOINT_NOISE_SCALE

    def observe(self, t: float, world: np.ndarray, hands: np.ndarray) -> Observation:
        """The report at scene time ``t`` of world joints ``(n, 25, 3)`` and true hand states
        ``(n, 2)``."""
        f = self.faults
        rng = self.rng
        n = world.shape[0]
        cam = (world - self._origin) @ self._rot
        view = _in_view_cam(cam, f)
        if f.occlusion and n:
            self_hidden, other_hidden = occluded(cam)
        else:
            self_hidden = other_hidden = np.zeros((n, N_JOINTS), dtype=bool)
        face = facing(cam) if n else np.zeros(0)
        visible = (view[:, _TRUNK_VIEW] & ~other_hidden[:, _TRUNK_VIEW]).sum(-1) >= 5

        # Draw everything every frame, whoever is tracked, so the stream stays in step.
        normal = rng.standard_normal((n, N_JOINTS, 6))
        noise, outlier_dir = normal[..., :3], normal[..., 3:]
        u = rng.random((n, 2 * N_JOINTS + 16))
        outlier_draw = u[:, :N_JOINTS]
        outlier_len = f.outlier_m[0] + (f.outlier_m[1] - f.outlier_m[0]) * u[:, N_JOINTS : 2 * N_JOINTS]
        k = 2 * N_JOINTS
        limb_draw, limb_next = u[:, k : k + 5], 0.5 + u[:, k + 5 : k + 10]
        hand_draw, hand_next = u[:, k + 10 : k + 12], 0.3 + 0.7 * u[:, k + 12 : k + 14]
        swap_draw, swap_len = u[:, k + 14], 0.3 + 1.2 * u[:, k + 15]

        self._seen = np.where(visible, self._seen + 1, 0)
        self._unseen = np.where(visible, 0, self._unseen + 1)
        new: list[int] = []
        lost: list[int] = []
        for i in np.flatnonzero((self.user_id >= 0) & (self._unseen >= self._lose)):
            lost.append(int(self.user_id[i]))
            self.user_id[i] = -1
        for i in np.flatnonzero((self.user_id < 0) & (self._seen >= self._acquire)):
            uid = self._allocate()
            if uid is None:
                break
            self.user_id[i] = uid
            new.append(int(i))

        redraw = t >= self._limb_redraw
        if redraw.any():  # limbs switch between "inferred" and "lost" every second or so
            self._limb_lost[redraw] = limb_draw[redraw] < f.lost_limb_rate
            self._limb_redraw[redraw] = t + limb_next[redraw]
        redraw = t >= self._hand_redraw
        if redraw.any():
            self._hand_unknown[redraw] = hand_draw[redraw] < f.hand_unknown_rate
            self._hand_redraw[redraw] = t + hand_next[redraw]
        away = face < AWAY_FACING
        start_swap = away & (t >= self._swap_until) & (swap_draw < f.swap_rate_hz / f.fps)
        if start_swap.any():
            self._swap_until[start_swap] = t + swap_len[start_swap]
        swapped = (t < self._swap_until) & (self.user_id >= 0)

        hidden = ~view | self_hidden | other_hidden | (away[:, None] & AWAY_HIDDEN)
        dropped = hidden & self._limb_lost[:, LIMB] & (LIMB > 0)
        inferred = hidden & ~dropped
        sigma = np.where(inferred, f.inferred_noise_m, self._sigma) * np.where(away, 1.5, 1.0)[:, None]
        positions = cam + noise * sigma[..., None]
        outlier = (outlier_draw < f.outlier_rate) & ~dropped
        if outlier.any():
            d = outlier_dir[outlier]
            positions[outlier] += d * (outlier_len[outlier] / np.maximum(np.sqrt((d * d).sum(-1)), 1e-9))[:, None]
        confidence = np.where(inferred, INFERRED, TRACKED)
        positions[dropped] = np.nan
        confidence = np.where(dropped, 0.0, confidence)

        hand_joint = np.stack([hidden[:, _J["HandLeft"]], hidden[:, _J["HandRight"]]], axis=-1)
        reported_hands = np.where(hand_joint | self._hand_unknown | away[:, None], int(HandState.UNKNOWN), hands)
        if swapped.any():
            positions[swapped] = positions[swapped][:, MIRROR]
            confidence[swapped] = confidence[swapped][:, MIRROR]
            reported_hands[swapped] = reported_hands[swapped][:, ::-1]
        untracked = self.user_id < 0
        positions[untracked] = np.nan
        confidence[untracked] = 0.0
        return Observation(t, self.user_id.copy(), positions, confidence, reported_hands, new, lost, swapped, face)

    def _allocate(self) -> int | None:
        used = set(self.user_id[self.user_id >= 0].tolist())
        for k in range(MAX_USERS):
            uid = (self._next_id + k) % MAX_USERS
            if uid not in used:
                self._next_id = (uid + 1) % MAX_USERS
                return uid
        return None

    def drop_all(self) -> list[int]:
        """Stop tracking everyone (the sensor shuts down); their user ids."""
        ids = sorted(int(u) for u in self.user_id if u >= 0)
        self.user_id[:] = -1
        self._seen[:] = 0
        return ids


def observation_frame(obs: Observation, t: float, stamp: float) -> BodyFrame:
    """What the sensor reports of one observation: its tracked bodies in user-id order (the
    Client→Server messages of SPEC §2 follow from the frames, ``kuatro.wire.client``), with the
    dancer (the part) each body is."""
    tracked = np.flatnonzero(obs.user_id >= 0)
    rows = tracked[np.argsort(obs.user_id[tracked], kind="stable")]
    reassigned = tuple(sorted(set(obs.lost) & {int(obs.user_id[i]) for i in obs.new}))  # an id lost and given out again
    return BodyFrame(
        t,
        obs.user_id[rows].astype(np.int64),
        obs.positions[rows],
        obs.confidence[rows],
        obs.hands[rows].astype(np.int8),
        stamp,
        reassigned=reassigned,
        parts=rows,
    )


__all__ = [
    "JOINT_NOISE_SCALE",
    "MIRROR",
    "Observation",
    "SensorFaults",
    "SensorPose",
    "VirtualSensor",
    "facing",
    "in_view",
    "observation_frame",
    "occluded",
]
