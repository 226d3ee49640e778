"""BlazePose landmarks → Kuatro skeletons in the camera's space (SPEC.md §10), in numpy alone.

MediaPipe Pose gives 33 landmarks per person: *image* landmarks (x, y normalised to the image's
width and height, y down) with a *visibility*, and *world* landmarks, metres around the middle
of the hips, in axes that follow the image (x right, y down, z away from the camera). Nothing
here imports MediaPipe or OpenCV, so the geometry is tested against the simulator's truth
(``kuatro.sim.pinhole`` renders the same landmark set) on any machine.

``place_landmarks`` puts the world landmarks where the image says they are: a rigid fit of
rotation, translation and (when the floor is known) scale that projects them through the
camera's intrinsics onto the image landmarks, weighted by visibility — the least-squares
problem that ``cv2.solvePnP`` solves, here with a prior that keeps the rotation near the
camera-aligned orientation MediaPipe predicts (a person 3 m away is almost flat in depth, and
an unregularised PnP flips). The metric size comes from MediaPipe's world landmarks, from
``person_height_m`` when given, or from the floor (``camera_height_m`` and ``tilt_deg``: the feet
stand on it). ``landmarks_to_joints`` then maps the 33 landmarks to the 25 joints of SPEC §1.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kuatro.errors import ConfigError
from kuatro.skeleton import JOINT_INDEX, N_JOINTS

LANDMARKS: tuple[str, ...] = (
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_foot_index",
    "right_foot_index",
)
N_LANDMARKS = len(LANDMARKS)
LM: dict[str, int] = {name: i for i, name in enumerate(LANDMARKS)}

# Where the spine joints sit between their neighbours, from the simulator's Kinect-like body
# (kuatro/sim/body.py): SpineMid 0.160 / (0.160 + 0.120) of the way from the hips to the
# shoulders, Neck 0.040 / (0.040 + 0.085) of the way from the shoulders to the head.
SPINE_MID_FROM_HIPS = 0.160 / 0.280
NECK_FROM_SHOULDERS = 0.040 / 0.125

# SPEC.md §10: each joint as a weighted mean of landmarks (MediaPipe's left is the person's
# left, as the Kinect's is). The weights of a joint add up to 1.
_MID_HIP = {"left_hip": 0.5, "right_hip": 0.5}
_MID_SHOULDER = {"left_shoulder": 0.5, "right_shoulder": 0.5}
_MID_EAR = {"left_ear": 0.5, "right_ear": 0.5}


def _blend(a: dict[str, float], b: dict[str, float], f: float) -> dict[str, float]:
    out = {k: (1 - f) * v for k, v in a.items()}
    for k, v in b.items():
        out[k] = out.get(k, 0.0) + f * v
    return out


JOINT_LANDMARKS: dict[str, dict[str, float]] = {
    "SpineBase": _MID_HIP,
    "SpineMid": _blend(_MID_HIP, _MID_SHOULDER, SPINE_MID_FROM_HIPS),
    "Neck": _blend(_MID_SHOULDER, _MID_EAR, NECK_FROM_SHOULDERS),
    "Head": _MID_EAR,
    "SpineShoulder": _MID_SHOULDER,
}
for _side, _s in (("Left", "left"), ("Right", "right")):
    JOINT_LANDMARKS.update(
        {
            f"Shoulder{_side}": {f"{_s}_shoulder": 1.0},
            f"Elbow{_side}": {f"{_s}_elbow": 1.0},
            f"Wrist{_side}": {f"{_s}_wrist": 1.0},
            f"Hand{_side}": {f"{_s}_wrist": 1 / 3, f"{_s}_index": 1 / 3, f"{_s}_pinky": 1 / 3},
            f"HandTip{_side}": {f"{_s}_index": 1.0},
            f"Thumb{_side}": {f"{_s}_thumb": 1.0},
            f"Hip{_side}": {f"{_s}_hip": 1.0},
            f"Knee{_side}": {f"{_s}_knee": 1.0},
            f"Ankle{_side}": {f"{_s}_ankle": 1.0},
            f"Foot{_side}": {f"{_s}_foot_index": 1.0},
        }
    )

# (25, 33): joints = MAP @ landmarks. USED (25, 33): the landmarks each joint depends on; a
# joint's confidence is the least visibility among them.
MAP = np.zeros((N_JOINTS, N_LANDMARKS))
for _joint, _weights in JOINT_LANDMARKS.items():
    for _lm, _w in _weights.items():
        MAP[JOINT_INDEX[_joint], LM[_lm]] = _w
USED = MAP > 0
assert np.allclose(MAP.sum(axis=1), 1.0)

FEET = np.array([LM[n] for n in ("left_heel", "right_heel", "left_foot_index", "right_foot_index")])
# Height of the heel and toe landmarks above the floor on a standing adult (the landmark sits
# on the skin over the bone, not on the sole).
FEET_CLEARANCE_M = np.array([0.04, 0.04, 0.03, 0.03])


def landmarks_to_joints(points: np.ndarray, visibility: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Landmarks ``(..., 33, 3)`` and visibility ``(..., 33)`` → joints ``(..., 25, 3)`` and
    confidence ``(..., 25)`` (the least visibility of the landmarks a joint is made of,
    clipped to [0, 1]; a NaN visibility counts as 0)."""
    points = np.asarray(points, dtype=float)
    vis = np.clip(np.nan_to_num(np.asarray(visibility, dtype=float), nan=0.0), 0.0, 1.0)
    joints = np.einsum("jl,...lc->...jc", MAP, points)
    conf = np.where(USED, vis[..., None, :], np.inf).min(axis=-1)
    return joints, conf


# ------------------------------------------------------------------------------- intrinsics


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera: focal lengths and principal point in pixels, for images of
    ``width`` × ``height``."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(value) or (name in ("fx", "fy") and value <= 0):
                raise ConfigError(
                    f"camera intrinsics: {name} must be a finite number{' > 0' if name in ('fx', 'fy') else ''}, got "
                    f"{value}"
                )
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"camera intrinsics: image size must be positive, got {self.width}x{self.height}")

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float = 60.0) -> Intrinsics:
        """Square pixels, the principal point at the image's centre."""
        if not 1.0 <= hfov_deg <= 179.0:
            raise ConfigError(f"hfov_deg must be within 1..179, got {hfov_deg}")
        f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
        return cls(f, f, width / 2, height / 2, int(width), int(height))

    @classmethod
    def read(cls, path: str | Path) -> Intrinsics:
        """An intrinsics file, YAML or JSON: ``camera_matrix: [[fx, 0, cx], [0, fy, cy], [0, 0,
        1]]`` (as OpenCV's calibration writes it) or ``fx, fy, cx, cy``, with ``width`` and
        ``height`` (the image size they were measured at). Raises ``ConfigError``."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(f"{path}: cannot read the camera intrinsics: {e}") from e
        try:
            if path.suffix.lower() == ".json":
                data: Any = json.loads(text)
            else:
                import yaml

                data = yaml.safe_load(text)
        except Exception as e:
            raise ConfigError(f"{path}: not a valid intrinsics file: {e}") from e
        if not isinstance(data, dict):
            raise ConfigError(
                f"{path}: an intrinsics file is a mapping with camera_matrix (or fx, fy, cx, cy), width and height"
            )
        try:
            if "camera_matrix" in data:
                k = np.asarray(data["camera_matrix"], dtype=float).reshape(3, 3)
                fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
            else:
                fx, fy, cx, cy = (float(data[key]) for key in ("fx", "fy", "cx", "cy"))
            width, height = int(data["width"]), int(data["height"])
        except KeyError as e:
            raise ConfigError(f"{path}: the intrinsics lack {e.args[0]!r}") from None
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{path}: bad intrinsics: {e}") from None
        return cls(float(fx), float(fy), float(cx), float(cy), width, height)

    def scaled_to(self, width: int, height: int) -> Intrinsics:
        """The same camera for frames of another size (a camera that delivers a smaller mode)."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, int(width), int(height))


# -------------------------------------------------------------------------------- placement


@dataclass(frozen=True)
class Placement:
    """What is known of the scene beyond the image. ``person_height_m``: the person's stature;
    ``camera_height_m`` and ``tilt_deg`` (positive: the camera looks down): the floor, on which
    the feet stand. With neither, MediaPipe's own metric estimate sets the size."""

    person_height_m: float | None = None
    camera_height_m: float | None = None
    tilt_deg: float = 0.0
    rotation_prior: float = 0.05  # weight of the pull towards MediaPipe's orientation
    iterations: int = 6

    def __post_init__(self) -> None:
        if self.person_height_m is not None and not 0.5 <= self.person_height_m <= 2.5:
            raise ConfigError(f"person_height_m must be within 0.5..2.5, got {self.person_height_m}")
        if self.camera_height_m is not None and not 0.05 <= self.camera_height_m <= 20:
            raise ConfigError(f"camera_height_m must be within 0.05..20, got {self.camera_height_m}")
        if not -89 <= self.tilt_deg <= 89:
            raise ConfigError(f"tilt_deg must be within -89..89, got {self.tilt_deg}")

    def up_cv(self) -> np.ndarray:
        """The world's up direction in OpenCV camera axes (x right, y down, z forward)."""
        tilt = math.radians(self.tilt_deg)
        return np.array([0.0, -math.cos(tilt), -math.sin(tilt)])


# Stature from the world landmarks: the chain ankle → knee → hip → shoulder → ear is about 0.89
# of a standing adult's height (ankles at ~0.04 H, ears at ~0.93 H: Drillis & Contini's
# proportions, as the simulator's body has them).
CHAIN_RATIO = 0.89


def stature_m(world: np.ndarray) -> float:
    """A person's height estimated from world landmarks ``(33, 3)``, however they stand."""
    w = np.asarray(world, dtype=float)

    def d(a: str, b: str) -> float:
        return float(np.linalg.norm(w[LM[a]] - w[LM[b]]))

    legs = np.mean([d(f"{s}_ankle", f"{s}_knee") + d(f"{s}_knee", f"{s}_hip") for s in ("left", "right")])
    mid_hip = (w[LM["left_hip"]] + w[LM["right_hip"]]) / 2
    mid_sh = (w[LM["left_shoulder"]] + w[LM["right_shoulder"]]) / 2
    mid_ear = (w[LM["left_ear"]] + w[LM["right_ear"]]) / 2
    trunk = np.linalg.norm(mid_sh - mid_hip) + np.linalg.norm(mid_ear - mid_sh)
    return float((legs + trunk) / CHAIN_RATIO)


def _rodrigues(r: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(k, 3, 3)`` of rotation vectors ``(k, 3)``."""
    theta = np.sqrt((r * r).sum(-1))[:, None, None]
    safe = np.where(theta > 1e-12, theta, 1.0)
    k = r[:, :, None] / safe[..., 0, None]
    kx, ky, kz = k[:, 0, 0], k[:, 1, 0], k[:, 2, 0]
    zero = np.zeros_like(kx)
    big_k = np.stack([np.stack([zero, -kz, ky], -1), np.stack([kz, zero, -kx], -1), np.stack([-ky, kx, zero], -1)], -2)
    eye = np.eye(3)[None]
    return eye + np.sin(theta) * big_k + (1 - np.cos(theta)) * (big_k @ big_k)


def place_landmarks(
    image_px: np.ndarray,
    world: np.ndarray,
    visibility: np.ndarray,
    intrinsics: Intrinsics,
    placement: Placement | None = None,
    scale: float | None = None,
) -> tuple[np.ndarray, float]:
    """Landmarks in the camera's space, SPEC §1 axes (+x the camera's left, +y up, +z out of the
    lens, metres): ``(33, 3)``, and the scale applied to MediaPipe's world landmarks.

    A person's size does not change: a caller that tracks someone passes the scale it has
    settled on (``scale``), which then holds instead of ``person_height_m`` or the floor.

    :param image_px: image landmarks ``(33, 2)`` in pixels (u right, v down).
    :param world: MediaPipe's world landmarks ``(33, 3)`` (metres, x right, y down, z away).
    :param visibility: ``(33,)`` in [0, 1]; the fit weighs each landmark by it.
    """
    placement = placement or Placement()
    img = np.asarray(image_px, dtype=float)
    w = np.asarray(world, dtype=float)
    vis = np.clip(np.nan_to_num(np.asarray(visibility, dtype=float), nan=0.0), 0.0, 1.0)
    ok = np.isfinite(img).all(-1) & np.isfinite(w).all(-1)
    weight = np.where(ok, vis, 0.0) + np.where(ok, 1e-3, 0.0)  # every finite landmark counts a little
    img = np.where(ok[:, None], img, 0.0)
    w = np.where(ok[:, None], w, 0.0)
    size = 1.0
    if scale is not None:
        size = float(scale)
    elif placement.person_height_m is not None:
        size = placement.person_height_m / max(stature_m(w), 1e-6)
    w = w * size
    a = (img[:, 0] - intrinsics.cx) / intrinsics.fx  # normalised image coordinates
    b = (img[:, 1] - intrinsics.cy) / intrinsics.fy
    floor = placement.camera_height_m is not None and placement.person_height_m is None and scale is None
    up = placement.up_cv()
    h = placement.camera_height_m or 0.0

    # 1. Linear: R = I; unknowns t (3) and, with a floor, a scale s.
    sw = np.sqrt(weight)
    zero, one = np.zeros(N_LANDMARKS), np.ones(N_LANDMARKS)
    if floor:
        rows_x = np.stack([one, zero, -a, w[:, 0] - a * w[:, 2]], -1)
        rows_y = np.stack([zero, one, -b, w[:, 1] - b * w[:, 2]], -1)
        fw = np.sqrt(4.0 * weight[FEET])  # the floor is known well: weigh the feet firmly
        rows_f = np.concatenate([np.broadcast_to(up, (len(FEET), 3)), (w[FEET] @ up)[:, None]], -1)
        lhs = np.concatenate([rows_x * sw[:, None], rows_y * sw[:, None], rows_f * fw[:, None]])
        rhs = np.concatenate([zero, zero, (-h + FEET_CLEARANCE_M) * fw])
        sol = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        t, s = sol[:3], float(sol[3]) if sol[3] > 0.1 else 1.0
    else:
        lhs = np.concatenate([np.stack([one, zero, -a], -1) * sw[:, None], np.stack([zero, one, -b], -1) * sw[:, None]])
        rhs = np.concatenate([(a * w[:, 2] - w[:, 0]) * sw, (b * w[:, 2] - w[:, 1]) * sw])
        t, s = np.linalg.lstsq(lhs, rhs, rcond=None)[0], 1.0
    if not np.isfinite(t).all() or t[2] <= 0.05:
        t = np.array([0.0, 0.0, 3.0])

    # 2. Gauss-Newton on (rotation, t, log s) with the analytic Jacobian: R ← exp([ω]×) R,
    # so a point q = s R W moves by ω × q; its image (X/Z, Y/Z) by the projection's derivative.
    rot = np.eye(3)
    log_s = math.log(s)
    prior = math.sqrt(placement.rotation_prior)
    fw = np.sqrt(4.0 * weight[FEET]) * 0.3
    n_params = 7 if floor else 6
    for _ in range(placement.iterations):
        q = math.exp(log_s) * (w @ rot.T)
        pts = q + t
        z = np.maximum(pts[:, 2], 1e-3)
        inv = 1.0 / z
        du = np.stack([inv, zero, -pts[:, 0] * inv * inv], -1)
        dv = np.stack([zero, inv, -pts[:, 1] * inv * inv], -1)
        blocks_u = [np.cross(q, du), du]
        blocks_v = [np.cross(q, dv), dv]
        if floor:
            blocks_u.append((du * q).sum(-1, keepdims=True))
            blocks_v.append((dv * q).sum(-1, keepdims=True))
        rows = [np.concatenate(blocks_u, -1) * sw[:, None], np.concatenate(blocks_v, -1) * sw[:, None]]
        res = [(pts[:, 0] * inv - a) * sw, (pts[:, 1] * inv - b) * sw]
        skew = (rot - rot.T) / 2  # the rotation so far, to first order: pulled towards none
        prior_rows = np.zeros((3, n_params))
        prior_rows[:, :3] = prior * np.eye(3)
        rows.append(prior_rows)
        res.append(prior * np.array([skew[2, 1], skew[0, 2], skew[1, 0]]))
        if floor:
            qf = q[FEET]
            rows.append(
                np.concatenate([np.cross(qf, up), np.broadcast_to(up, (len(FEET), 3)), (qf @ up)[:, None]], -1)
                * fw[:, None]
            )
            res.append((pts[FEET] @ up + h - FEET_CLEARANCE_M) * fw)
        step = np.linalg.lstsq(np.concatenate(rows), -np.concatenate(res), rcond=None)[0]
        if not np.isfinite(step).all():
            break
        rot = _rodrigues(step[None, :3])[0] @ rot
        t = t + step[3:6]
        if floor:
            log_s += float(step[6])
        if np.abs(step).max() < 1e-6:
            break
    pts_cv = math.exp(log_s) * (w @ rot.T) + t
    out = pts_cv * np.array([-1.0, -1.0, 1.0])  # OpenCV axes → SPEC §1 (x left, y up, z forward)
    out[~ok] = np.nan
    return out, size * math.exp(log_s)


__all__ = [
    "FEET",
    "Intrinsics",
    "JOINT_LANDMARKS",
    "LANDMARKS",
    "LM",
    "MAP",
    "N_LANDMARKS",
    "Placement",
    "landmarks_to_joints",
    "place_landmarks",
    "stature_m",
]
