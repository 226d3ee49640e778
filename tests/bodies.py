"""Hand-built bodies for core tests that need no simulator: a standing skeleton placed anywhere."""

from __future__ import annotations

import numpy as np

from kuatro.protocol import client_joint_message
from kuatro.skeleton import JOINT_INDEX

# A standing adult, metres, feet at y=0, facing +z.
_STANDING = {
    "SpineBase": (0, 1.0, 0), "SpineMid": (0, 1.25, 0), "Neck": (0, 1.55, 0), "Head": (0, 1.7, 0),
    "ShoulderLeft": (-0.18, 1.45, 0), "ElbowLeft": (-0.2, 1.18, 0), "WristLeft": (-0.22, 0.93, 0),
    "HandLeft": (-0.22, 0.86, 0), "ShoulderRight": (0.18, 1.45, 0), "ElbowRight": (0.2, 1.18, 0),
    "WristRight": (0.22, 0.93, 0), "HandRight": (0.22, 0.86, 0), "HipLeft": (-0.09, 0.95, 0),
    "KneeLeft": (-0.1, 0.5, 0), "AnkleLeft": (-0.1, 0.08, 0), "FootLeft": (-0.1, 0.02, 0.1),
    "HipRight": (0.09, 0.95, 0), "KneeRight": (0.1, 0.5, 0), "AnkleRight": (0.1, 0.08, 0),
    "FootRight": (0.1, 0.02, 0.1), "SpineShoulder": (0, 1.47, 0), "HandTipLeft": (-0.22, 0.78, 0),
    "ThumbLeft": (-0.2, 0.85, 0.03), "HandTipRight": (0.22, 0.78, 0), "ThumbRight": (0.2, 0.85, 0.03),
}  # fmt: skip
STANDING = np.zeros((25, 3))
for _name, _p in _STANDING.items():
    STANDING[JOINT_INDEX[_name]] = _p


def body_at(x: float, z: float) -> np.ndarray:
    return STANDING + np.array([x, 0.0, z])


def transform(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def yaw_matrix(deg: float, t: tuple[float, float, float]) -> np.ndarray:
    a = np.radians(deg)
    m = np.eye(4)
    m[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    m[:3, 3] = t
    return m


def joints(client: str, user: int, positions: np.ndarray, confidence: float = 1.0) -> tuple[str, tuple]:
    return client_joint_message(client, user, positions, np.full(25, confidence))
