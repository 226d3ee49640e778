"""The kinematic body: adult proportions, rotations and forward kinematics over ``BONES``.

Frames: the world has the floor at y = 0, +y up, metres, right-handed. A dancer's own frame
("body frame") has +x to the dancer's left, +y up and +z forward (x = y × z, right-handed), so a
dancer with heading ``h`` faces world ``(sin h, 0, cos h)``.

``pose_joints`` turns a batch of pose parameters (all dancers at one instant) into joints
``(n, 25, 3)``: segment rotations are composed down the tree (spine → head, spine → arms), each
bone's world direction is its segment rotation times its rest direction, the legs are solved
with two-bone IK towards the ankle targets, and joint positions are one matrix product of the
bone vectors with the tree's ancestor matrix. Bone lengths are therefore exact at every instant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..skeleton import BONES, JOINT_INDEX, JOINTS, N_JOINTS

N_BONES = len(BONES)
_J = JOINT_INDEX


def _bone(parent: str, child: str) -> int:
    return BONES.index((_J[parent], _J[child]))


# Bone lengths as fractions of body height. Anthropometric segment ratios (Drillis & Contini;
# Winter, "Biomechanics and Motor Control of Human Movement", fig. 4.1) adjusted to where the
# Kinect v2 puts its joints (the median bone lengths of the ExerciseCheck recordings in
# shared/data/kinect2-json for a ~1.75 m adult: spine 0.28 + 0.21, neck 0.07, head 0.15,
# clavicle 0.17, hip 0.077, foot 0.11).
_RATIOS: dict[tuple[str, str], float] = {
    ("SpineBase", "SpineMid"): 0.160,
    ("SpineMid", "SpineShoulder"): 0.120,
    ("SpineShoulder", "Neck"): 0.040,
    ("Neck", "Head"): 0.085,
    ("SpineShoulder", "ShoulderLeft"): 0.097,
    ("ShoulderLeft", "ElbowLeft"): 0.165,
    ("ElbowLeft", "WristLeft"): 0.146,
    ("WristLeft", "HandLeft"): 0.043,
    ("HandLeft", "HandTipLeft"): 0.050,
    ("WristLeft", "ThumbLeft"): 0.034,
    ("SpineBase", "HipLeft"): 0.044,
    ("HipLeft", "KneeLeft"): 0.235,
    ("KneeLeft", "AnkleLeft"): 0.235,
    ("AnkleLeft", "FootLeft"): 0.063,
}
BONE_RATIOS = np.empty(N_BONES)
for (_a, _b), _r in _RATIOS.items():
    BONE_RATIOS[_bone(_a, _b)] = _r
    if _a.endswith("Left") or _b.endswith("Left"):
        BONE_RATIOS[_bone(_a.replace("Left", "Right"), _b.replace("Left", "Right"))] = _r

ANKLE_HEIGHT_RATIO = 0.045  # ankle joint above the floor when standing
FOOT_PITCH0 = 0.36  # rad: the Foot joint (forefoot) sits below and in front of the ankle
FOOT_CLEARANCE_M = 0.035  # height of a planted Foot joint
FOOT_LATERAL_RATIO = 0.052  # half the distance between the ankles when standing
KNEE_SOFTNESS_M = 0.012  # standing knees are not locked straight

_UP = np.array([0.0, 1.0, 0.0])
_DOWN = -_UP


def _unit(v: tuple[float, float, float]) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


# Rest direction of every bone in its segment's frame (see pose_joints for the segments).
REST_DIRECTIONS = np.zeros((N_BONES, 3))
for _side, _s in (("Left", 1.0), ("Right", -1.0)):
    REST_DIRECTIONS[_bone("SpineShoulder", "Shoulder" + _side)] = _unit((_s, -0.18, -0.05))
    for _a, _b in (("Shoulder", "Elbow"), ("Elbow", "Wrist"), ("Wrist", "Hand"), ("Hand", "HandTip")):
        REST_DIRECTIONS[_bone(_a + _side, _b + _side)] = _DOWN
    REST_DIRECTIONS[_bone("Wrist" + _side, "Thumb" + _side)] = _unit((-0.25 * _s, -0.55, 0.8))
    REST_DIRECTIONS[_bone("SpineBase", "Hip" + _side)] = _unit((_s, -0.42, 0.0))
REST_DIRECTIONS[_bone("SpineBase", "SpineMid")] = _UP
REST_DIRECTIONS[_bone("SpineMid", "SpineShoulder")] = _UP
REST_DIRECTIONS[_bone("SpineShoulder", "Neck")] = _UP
# The Kinect Head joint is the centre of the head, slightly in front of the neck's axis.
REST_DIRECTIONS[_bone("Neck", "Head")] = _unit((0.0, 1.0, 0.17))

# ancestors[j, b] = 1 when bone b lies on the path from SpineBase to joint j.
ANCESTORS = np.zeros((N_JOINTS, N_BONES))
_parent_bone = {child: b for b, (_, child) in enumerate(BONES)}
for _j in range(N_JOINTS):
    _k = _j
    while _k in _parent_bone:
        ANCESTORS[_j, _parent_bone[_k]] = 1.0
        _k = BONES[_parent_bone[_k]][0]

# Bones by the segment whose rotation orients them.
_B = _bone
_SPINE1 = [_B("SpineBase", "SpineMid")]
_SPINE2 = [_B("SpineMid", "SpineShoulder"), _B("SpineShoulder", "ShoulderLeft"), _B("SpineShoulder", "ShoulderRight")]
_NECK = [_B("SpineShoulder", "Neck")]
_HEAD = [_B("Neck", "Head")]
_PELVIS = [_B("SpineBase", "HipLeft"), _B("SpineBase", "HipRight")]
_UPPER_ARM = [_B("ShoulderLeft", "ElbowLeft"), _B("ShoulderRight", "ElbowRight")]
_FOREARM = [_B("ElbowLeft", "WristLeft"), _B("ElbowRight", "WristRight")]
_HAND = [_B("WristLeft", "HandLeft"), _B("WristRight", "HandRight")]
_THUMB = [_B("WristLeft", "ThumbLeft"), _B("WristRight", "ThumbRight")]
_TIP = [_B("HandLeft", "HandTipLeft"), _B("HandRight", "HandTipRight")]
_THIGH = [_B("HipLeft", "KneeLeft"), _B("HipRight", "KneeRight")]
_SHANK = [_B("KneeLeft", "AnkleLeft"), _B("KneeRight", "AnkleRight")]
_FOOT = [_B("AnkleLeft", "FootLeft"), _B("AnkleRight", "FootRight")]
_SIDE = np.array([1.0, -1.0])  # left, right: the sign that mirrors body-frame x


@dataclass(frozen=True)
class Body:
    """One adult's proportions. ``lengths[b]`` is the length of ``BONES[b]`` in metres."""

    height_m: float = 1.75

    def __post_init__(self) -> None:
        if not 1.0 <= self.height_m <= 2.3:
            raise ValueError(f"dancer height {self.height_m} m is not an adult's (1.0–2.3 m)")

    @property
    def lengths(self) -> np.ndarray:
        return BONE_RATIOS * self.height_m

    @property
    def ankle_height_m(self) -> float:
        return ANKLE_HEIGHT_RATIO * self.height_m

    @property
    def leg_m(self) -> float:
        """Hip joint to ankle, straight."""
        return float(self.lengths[_THIGH[0]] + self.lengths[_SHANK[0]])

    @property
    def pelvis_height_m(self) -> float:
        """SpineBase above the floor when standing at rest."""
        hip_drop = -REST_DIRECTIONS[_PELVIS[0], 1] * self.lengths[_PELVIS[0]]
        return self.ankle_height_m + self.leg_m - KNEE_SOFTNESS_M + hip_drop

    @property
    def foot_lateral_m(self) -> float:
        return FOOT_LATERAL_RATIO * self.height_m

    @property
    def step_m(self) -> float:
        """Walking step length (one foot to the other)."""
        return 0.28 * self.height_m


# ------------------------------------------------------------------------------ rotations


def rot_x(a: np.ndarray) -> np.ndarray:
    """Rotation matrices about +x for angles ``a`` of any shape → ``a.shape + (3, 3)``."""
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(np.shape(a) + (3, 3))
    out[..., 0, 0] = 1.0
    out[..., 1, 1] = c
    out[..., 1, 2] = -s
    out[..., 2, 1] = s
    out[..., 2, 2] = c
    return out


def rot_y(a: np.ndarray) -> np.ndarray:
    """About +y: turns +z towards +x for positive angles."""
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(np.shape(a) + (3, 3))
    out[..., 1, 1] = 1.0
    out[..., 0, 0] = c
    out[..., 0, 2] = s
    out[..., 2, 0] = -s
    out[..., 2, 2] = c
    return out


def rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(np.shape(a) + (3, 3))
    out[..., 2, 2] = 1.0
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    return out


def rot_zxy(z: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``Rz(z) · Rx(x) · Ry(y)``: side tilt outermost, then forward bend, then twist. For a bone
    pointing up, positive ``x`` bends it forward, positive ``z`` tilts it to the right (−x)."""
    return rot_z(z) @ rot_x(x) @ rot_y(y)


def _swing(elev: np.ndarray, az: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Rotation taking a hanging limb (−y) to elevation ``elev`` (0 down, π up) in the plane at
    azimuth ``az`` (0 forward, π/2 out to the side ``side``): Rodrigues about a horizontal axis,
    well defined even straight up."""
    k = np.stack([-np.cos(az), np.zeros_like(az), side * np.sin(az)], axis=-1)
    c, s = np.cos(elev)[..., None, None], np.sin(elev)[..., None, None]
    kx = np.zeros(k.shape + (3,))
    kx[..., 0, 1], kx[..., 0, 2] = -k[..., 2], k[..., 1]
    kx[..., 1, 0], kx[..., 1, 2] = k[..., 2], -k[..., 0]
    kx[..., 2, 0], kx[..., 2, 1] = -k[..., 1], k[..., 0]
    return c * np.eye(3) + s * kx + (1.0 - c) * (k[..., :, None] * k[..., None, :])


# -------------------------------------------------------------------------- kinematics


@dataclass
class PoseBatch:
    """Pose parameters of ``n`` dancers at one instant (angles in radians, body frame).

    ``pelvis`` (n, 3) world SpineBase; ``heading`` (n,); ``pelvis_tilt`` (n, 2) forward, side;
    ``spine`` (n, 3) bend forward, side tilt, twist (total over the two spine segments);
    ``head`` (n, 3) yaw (+ looks left), pitch (+ down), roll (+ tilts to the right);
    ``arms`` (n, 2, 7) per side [swing forward, elevation, azimuth, twist, elbow, wrist, finger
    curl]; ``ankles`` (n, 2, 3) world ankle targets; ``foot_pitch`` (n, 2) (rad, + toes down),
    ``foot_yaw`` (n, 2) world headings of the feet; ``planted`` (n, 2) feet on the floor.
    """

    pelvis: np.ndarray
    heading: np.ndarray
    pelvis_tilt: np.ndarray
    spine: np.ndarray
    head: np.ndarray
    arms: np.ndarray
    ankles: np.ndarray
    foot_pitch: np.ndarray
    foot_yaw: np.ndarray
    planted: np.ndarray


def pose_joints(lengths: np.ndarray, pose: PoseBatch) -> np.ndarray:
    """World joints ``(n, 25, 3)`` for bone ``lengths`` ``(n, 24)`` and a ``PoseBatch``."""
    n = lengths.shape[0]
    r_pelvis = rot_y(pose.heading) @ rot_zxy(pose.pelvis_tilt[:, 1], pose.pelvis_tilt[:, 0], np.zeros(n))
    half = rot_zxy(pose.spine[:, 1] / 2, pose.spine[:, 0] / 2, pose.spine[:, 2] / 2)
    r_spine1 = r_pelvis @ half
    r_spine2 = r_spine1 @ half
    h = pose.head
    # The neck takes a third of the head's motion, the head the rest (side tilt outermost, so a
    # roll moves the Head joint sideways in the body frame whatever the yaw).
    r_neck = r_spine2 @ rot_zxy(h[:, 2] / 3, h[:, 1] / 3, h[:, 0] / 3)
    r_head = r_neck @ rot_zxy(2 * h[:, 2] / 3, 2 * h[:, 1] / 3, 2 * h[:, 0] / 3)
    a = pose.arms
    side = np.broadcast_to(_SIDE, (n, 2))
    r_upper = (
        r_spine2[:, None] @ rot_x(-a[..., 0]) @ _swing(a[..., 1], a[..., 2], side) @ rot_y(side * a[..., 3])
    )
    r_fore = r_upper @ rot_x(-a[..., 4])
    r_hand = r_fore @ rot_x(-a[..., 5])
    r_tip = r_hand @ rot_z(-side * a[..., 6])

    rot = np.empty((n, N_BONES, 3, 3))
    rot[:, _SPINE1] = r_spine1[:, None]
    rot[:, _SPINE2] = r_spine2[:, None]
    rot[:, _NECK] = r_neck[:, None]
    rot[:, _HEAD] = r_head[:, None]
    rot[:, _PELVIS] = r_pelvis[:, None]
    rot[:, _UPPER_ARM] = r_upper
    rot[:, _FOREARM] = r_fore
    rot[:, _HAND] = r_hand
    rot[:, _THUMB] = r_hand
    rot[:, _TIP] = r_tip
    rot[:, _THIGH + _SHANK + _FOOT] = np.eye(3)
    direction = np.einsum("nbij,bj->nbi", rot, REST_DIRECTIONS)

    # Legs: two-bone IK from each hip to its ankle target, knee towards the pelvis' front.
    hips = pose.pelvis[:, None] + lengths[:, _PELVIS, None] * direction[:, _PELVIS]
    thigh = lengths[:, _THIGH, None]
    shank = lengths[:, _SHANK, None]
    reach = pose.ankles - hips
    dist = np.linalg.norm(reach, axis=-1, keepdims=True)
    u = reach / np.maximum(dist, 1e-9)
    d = np.clip(dist, np.abs(thigh - shank) + 1e-6, (thigh + shank) * (1 - 1e-6))
    along = (thigh**2 - shank**2 + d**2) / (2 * d)
    across = np.sqrt(np.maximum(thigh**2 - along**2, 0.0))
    pole = np.einsum("nij,kj->nki", r_pelvis, np.array([[0.12, 0.0, 1.0], [-0.12, 0.0, 1.0]]))
    pole = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    pole_norm = np.linalg.norm(pole, axis=-1, keepdims=True)
    up_fallback = _UP - u[..., 1:2] * u  # a leg pointing straight forward: knee up
    pole = np.where(pole_norm > 1e-6, pole / np.maximum(pole_norm, 1e-12), up_fallback)
    pole /= np.linalg.norm(pole, axis=-1, keepdims=True)
    knee = along * u + across * pole
    direction[:, _THIGH] = knee / thigh
    direction[:, _SHANK] = (d * u - knee) / shank

    # Feet: pitched down to the forefoot; a planted foot pivots on its toes (heel-off) rather
    # than pushing the Foot joint through the floor.
    ankle_y = pose.pelvis[:, None, 1] + (lengths[:, _PELVIS, None] * direction[:, _PELVIS] + d * u)[..., 1]
    foot_len = lengths[:, _FOOT]
    floor_pitch = np.arcsin(np.clip((ankle_y - FOOT_CLEARANCE_M) / foot_len, -1.0, 1.0))
    pitch = np.where(pose.planted, np.maximum(pose.foot_pitch, floor_pitch), pose.foot_pitch)
    cp = np.cos(pitch)
    direction[:, _FOOT] = np.stack(
        [np.sin(pose.foot_yaw) * cp, -np.sin(pitch), np.cos(pose.foot_yaw) * cp], axis=-1
    )

    bones = lengths[..., None] * direction
    return pose.pelvis[:, None, :] + ANCESTORS @ bones


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """Measured bone lengths ``(..., 24)`` of joints ``(..., 25, 3)``."""
    parent = np.array([p for p, _ in BONES])
    child = np.array([c for _, c in BONES])
    return np.linalg.norm(joints[..., child, :] - joints[..., parent, :], axis=-1)


__all__ = [
    "ANCESTORS", "BONE_RATIOS", "Body", "JOINTS", "PoseBatch", "bone_lengths", "pose_joints",
    "rot_x", "rot_y", "rot_z", "rot_zxy",
]  # fmt: skip
