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

from kuatro.skeleton import BONES, JOINT_INDEX, N_JOINTS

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
# Index into pose_joints' segment stack [spine1, spine2, neck, head, pelvis, upper arm L/R,
# forearm L/R, hand L/R, fingertips L/R] for each bone (legs: solved by IK, index unused).
_SEGMENT_OF_BONE = np.zeros(N_BONES, dtype=int)
for _seg, _bones in enumerate([_SPINE1, _SPINE2, _NECK, _HEAD, _PELVIS]):
    _SEGMENT_OF_BONE[_bones] = _seg
for _seg, _bones in ((5, _UPPER_ARM), (7, _FOREARM), (9, _HAND), (9, _THUMB), (11, _TIP)):
    _SEGMENT_OF_BONE[_bones] = [_seg, _seg + 1]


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
    return euler_zxy(np.stack(np.broadcast_arrays(z, x, y), axis=-1))


def euler_zxy(angles: np.ndarray) -> np.ndarray:
    """``Rz(a[..., 0]) · Rx(a[..., 1]) · Ry(a[..., 2])`` for angles ``(..., 3)`` in closed form
    (one sine and cosine call for a whole batch) → ``(..., 3, 3)``."""
    s = np.sin(angles)
    c = np.cos(angles)
    sz, sx, sy = s[..., 0], s[..., 1], s[..., 2]
    cz, cx, cy = c[..., 0], c[..., 1], c[..., 2]
    sxsy, sxcy = sx * sy, sx * cy
    entries = (
        cz * cy - sz * sxsy,
        -sz * cx,
        cz * sy + sz * sxcy,
        sz * cy + cz * sxsy,
        cz * cx,
        sz * sy - cz * sxcy,
        -cx * sy,
        sx,
        cx * cy,
    )
    return np.stack(entries, axis=-1).reshape(angles.shape[:-1] + (3, 3))


def _swing(elev: np.ndarray, az: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Rotation taking a hanging limb (−y) to elevation ``elev`` (0 down, π up) in the plane at
    azimuth ``az`` (0 forward, π/2 out to the side ``side``): Rodrigues about a horizontal axis,
    well defined even straight up."""
    kx, kz = -np.cos(az), side * np.sin(az)  # the axis (kx, 0, kz)
    c, s = np.cos(elev), np.sin(elev)
    v = 1.0 - c
    vxz = v * kx * kz
    entries = (c + v * kx * kx, -s * kz, vxz, s * kz, c, -s * kx, vxz, s * kx, c + v * kz * kz)
    return np.stack(entries, axis=-1).reshape(np.shape(elev) + (3, 3))


# -------------------------------------------------------------------------- kinematics


ANGLES: tuple[str, ...] = (
    "heading",
    "tilt_fwd",
    "tilt_side",
    "bend",
    "side",
    "twist",
    "head_yaw",
    "head_pitch",
    "head_roll",
    *(f"{s}_{k}" for s in "lr" for k in ("swing", "elev", "az", "twist", "elbow", "wrist", "curl")),
)
"""The pose angles of ``PoseBatch.angles``, radians. ``heading``: world facing (0 faces +z);
``tilt_*``: pelvis; ``bend``/``side``/``twist``: the spine in total; ``head_yaw`` (+ looks left),
``head_pitch`` (+ down), ``head_roll`` (+ tilts right); per arm: ``swing`` forward, ``elev``
(0 hanging, π straight up) in the plane at azimuth ``az`` (0 forward, π/2 out to the side),
``twist`` of the upper arm, ``elbow`` and ``wrist`` flexion, finger ``curl``."""
_A = {name: i for i, name in enumerate(ANGLES)}

# Every local rotation of the tree is Rz·Rx·Ry with Euler angles linear in ANGLES: e = angles @ M.
# Rows of e: 0 heading, 1 pelvis tilt, 2 each spine segment (half the spine), 3 neck (a third of
# the head's motion) and 4 head (the rest; side tilt outermost, so a roll moves the Head joint
# sideways in the body frame whatever the yaw), 5/6 arm swing, 7/8 upper-arm twist, 9/10 elbows,
# 11/12 wrists, 13/14 fingertips.
_EULER_MAP = np.zeros((len(ANGLES), 15, 3))
_EULER_MAP[_A["heading"], 0, 2] = 1.0
_EULER_MAP[_A["tilt_side"], 1, 0] = 1.0
_EULER_MAP[_A["tilt_fwd"], 1, 1] = 1.0
_EULER_MAP[_A["side"], 2, 0] = _EULER_MAP[_A["bend"], 2, 1] = _EULER_MAP[_A["twist"], 2, 2] = 0.5
for _row, _share in ((3, 1 / 3), (4, 2 / 3)):
    _EULER_MAP[_A["head_roll"], _row, 0] = _share
    _EULER_MAP[_A["head_pitch"], _row, 1] = _share
    _EULER_MAP[_A["head_yaw"], _row, 2] = _share
for _k, (_s, _sign) in enumerate((("l", 1.0), ("r", -1.0))):
    _EULER_MAP[_A[f"{_s}_swing"], 5 + _k, 1] = -1.0
    _EULER_MAP[_A[f"{_s}_twist"], 7 + _k, 2] = _sign
    _EULER_MAP[_A[f"{_s}_elbow"], 9 + _k, 1] = -1.0
    _EULER_MAP[_A[f"{_s}_wrist"], 11 + _k, 1] = -1.0
    _EULER_MAP[_A[f"{_s}_curl"], 13 + _k, 0] = -_sign  # fingers curl towards the palm
_EULER_MAP = _EULER_MAP.reshape(len(ANGLES), 45)
_ELEV = [_A["l_elev"], _A["r_elev"]]
_AZ = [_A["l_az"], _A["r_az"]]
_POLE = np.array([[0.12, 0.0, 1.0], [-0.12, 0.0, 1.0]])  # knees point forward, a little out


@dataclass
class PoseBatch:
    """Pose parameters of ``n`` dancers at one instant: ``pelvis`` (n, 3) world SpineBase,
    ``angles`` (n, len(ANGLES)), ``ankles`` (n, 2, 3) world ankle targets (left, right),
    ``foot_pitch`` (n, 2) (rad, + toes down), ``foot_yaw`` (n, 2) world headings of the feet,
    ``planted`` (n, 2) how much each foot stands on the floor (0..1)."""

    pelvis: np.ndarray
    angles: np.ndarray
    ankles: np.ndarray
    foot_pitch: np.ndarray
    foot_yaw: np.ndarray
    planted: np.ndarray


def pose_joints(lengths: np.ndarray, pose: PoseBatch) -> np.ndarray:
    """World joints ``(n, 25, 3)`` for bone ``lengths`` ``(n, 24)`` and a ``PoseBatch``."""
    n = lengths.shape[0]
    a = pose.angles
    r = euler_zxy((a @ _EULER_MAP).reshape(n, 15, 3))
    r_pelvis = r[:, 0] @ r[:, 1]
    r_spine1 = r_pelvis @ r[:, 2]
    r_spine2 = r_spine1 @ r[:, 2]
    r_neck = r_spine2 @ r[:, 3]
    r_head = r_neck @ r[:, 4]
    r_upper = r_spine2[:, None] @ r[:, 5:7] @ _swing(a[:, _ELEV], a[:, _AZ], _SIDE) @ r[:, 7:9]
    r_fore = r_upper @ r[:, 9:11]
    r_hand = r_fore @ r[:, 11:13]
    r_tip = r_hand @ r[:, 13:15]
    segments = np.concatenate(
        [
            r_spine1[:, None],
            r_spine2[:, None],
            r_neck[:, None],
            r_head[:, None],
            r_pelvis[:, None],
            r_upper,
            r_fore,
            r_hand,
            r_tip,
        ],
        axis=1,
    )
    direction = np.einsum("nbij,bj->nbi", segments[:, _SEGMENT_OF_BONE], REST_DIRECTIONS)

    # Legs: two-bone IK from each hip to its ankle target, knee towards the pelvis' front.
    hips = pose.pelvis[:, None] + lengths[:, _PELVIS, None] * direction[:, _PELVIS]
    thigh = lengths[:, _THIGH, None]
    shank = lengths[:, _SHANK, None]
    reach = pose.ankles - hips
    dist = np.sqrt((reach * reach).sum(-1, keepdims=True))
    u = reach / np.maximum(dist, 1e-9)
    # Towards full extension the reach is softened (C1, approaching the leg's length within
    # KNEE_SOFTNESS_M): a hard limit would move the knee infinitely fast as the leg unlocks.
    full = thigh + shank
    over = dist - (full - KNEE_SOFTNESS_M)
    with np.errstate(over="ignore"):  # (a bent leg's exponential is not used)
        d = np.where(over > 0, full - KNEE_SOFTNESS_M * np.exp(-over / KNEE_SOFTNESS_M), dist)
    d = np.clip(d, np.abs(thigh - shank) + 1e-6, full * (1 - 1e-6))
    along = (thigh * thigh - shank * shank + d * d) / (2 * d)
    across = np.sqrt(np.maximum(thigh * thigh - along * along, 0.0))
    pole = _POLE @ r_pelvis.transpose(0, 2, 1)
    pole = pole - (pole * u).sum(-1, keepdims=True) * u
    pole_norm = np.sqrt((pole * pole).sum(-1, keepdims=True))
    if (pole_norm < 1e-6).any():  # a leg pointing straight along the pole: knee up
        up = _UP - u[..., 1:2] * u
        pole = np.where(pole_norm < 1e-6, up, pole)
        pole_norm = np.sqrt((pole * pole).sum(-1, keepdims=True))
    knee = along * u + across * (pole / np.maximum(pole_norm, 1e-12))
    direction[:, _THIGH] = knee / thigh
    direction[:, _SHANK] = (d * u - knee) / shank

    # Feet: pitched down to the forefoot; a planted foot pivots on its toes (heel-off) rather
    # than pushing the Foot joint through the floor.
    ankle_y = hips[..., 1] + d[..., 0] * u[..., 1]
    rise = (ankle_y - FOOT_CLEARANCE_M) / lengths[:, _FOOT]
    # (a foot on its toes tilts at most ~53°, levelling off smoothly: past it the toes leave the
    # floor, rather than the foot swinging through the vertical in an instant)
    rise = rise - _soft_positive(rise - 0.8, 0.1)
    floor_pitch = np.arcsin(np.clip(rise, -1.0, 1.0))
    pitch = pose.foot_pitch + pose.planted * _soft_positive(floor_pitch - pose.foot_pitch, 0.05)
    cp = np.cos(pitch)
    foot = direction[:, _FOOT]
    foot[..., 0] = np.sin(pose.foot_yaw) * cp
    foot[..., 1] = -np.sin(pitch)
    foot[..., 2] = np.cos(pose.foot_yaw) * cp
    direction[:, _FOOT] = foot

    return pose.pelvis[:, None, :] + ANCESTORS @ (lengths[..., None] * direction)


def _soft_positive(x: np.ndarray, width: float) -> np.ndarray:
    """``max(x, 0)`` rounded within ``width`` of 0 (C1: a foot that meets the floor turns
    without a jolt)."""
    inside = (x + width) ** 2 / (4.0 * width)
    return np.where(x >= width, x, np.where(x <= -width, 0.0, inside))


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """Measured bone lengths ``(..., 24)`` of joints ``(..., 25, 3)``."""
    parent = np.array([p for p, _ in BONES])
    child = np.array([c for _, c in BONES])
    return np.linalg.norm(joints[..., child, :] - joints[..., parent, :], axis=-1)


__all__ = [
    "ANCESTORS",
    "ANGLES",
    "BONE_RATIOS",
    "Body",
    "PoseBatch",
    "bone_lengths",
    "euler_zxy",
    "pose_joints",
    "rot_x",
    "rot_y",
    "rot_z",
    "rot_zxy",
]
