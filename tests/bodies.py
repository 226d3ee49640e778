"""Hand-built bodies for core tests that need no simulator: a standing skeleton placed anywhere."""

from __future__ import annotations

from pathlib import Path

import numpy as np

# STANDING is re-exported: tests import it from here.
from kuatro.testing.frames import STANDING, standing_at  # noqa: F401
from kuatro.wire.protocol import client_joint_message
from kuatro.wire.take import TakeWriter

body_at = standing_at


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


def small_take(path: Path) -> Path:
    """A take at ``path``: client k1 registers, one person walks 5 cm in six frames (0.1 s
    apart) and leaves at 0.5 s."""
    with TakeWriter(path) as writer:
        writer.write(0.0, "/registerDevice", ("k1", "kinect2"))
        writer.write(0.0, "/newUser", ("k1", 0, 0.0, 1.3, 2.0))
        for k in range(6):
            writer.write(k * 0.1, *client_joint_message("k1", 0, body_at(0.01 * k, 2.0), np.ones(25)))
        writer.write(0.5, "/lostUser", ("k1", 0))
    return path
