"""Fixtures for the calibration tests: moving bodies with known transforms (no simulator
needed for the maths; the scene tests use ``kuatro.sim``)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from kuatro.calibration.rigid import euler_xyz, to_matrix


def random_rigid(rng: np.random.Generator, *, max_t_m: float = 4.0) -> np.ndarray:
    """A random proper rotation (uniform-ish Euler angles) and translation."""
    angles = rng.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi])
    return to_matrix(euler_xyz(angles[None])[0], rng.uniform(-max_t_m, max_t_m, 3))


def dancer(
    rng: np.random.Generator,
    frames: int | np.ndarray,
    *,
    start: tuple[float, float] = (0.0, 2.5),
    walk_m: float = 1.5,
    period_s: float | None = None,
) -> np.ndarray:
    """``(frames, 25, 3)``: a body of 25 fixed offsets that walks a loop and swings its limbs.
    ``frames`` is a count (one loop over them) or capture times (one loop per ``period_s``)."""
    base = np.array(
        [
            [0, 1.0, 0],
            [0, 1.25, 0],
            [0, 1.55, 0],
            [0, 1.7, 0],
            [-0.18, 1.45, 0],
            [-0.2, 1.18, 0],
            [-0.22, 0.93, 0],
            [-0.22, 0.86, 0],
            [0.18, 1.45, 0],
            [0.2, 1.18, 0],
            [0.22, 0.93, 0],
            [0.22, 0.86, 0],
            [-0.09, 0.95, 0],
            [-0.1, 0.5, 0],
            [-0.1, 0.08, 0],
            [-0.1, 0.02, 0.1],
            [0.09, 0.95, 0],
            [0.1, 0.5, 0],
            [0.1, 0.08, 0],
            [0.1, 0.02, 0.1],
            [0, 1.47, 0],
            [-0.22, 0.78, 0],
            [-0.2, 0.85, 0.03],
            [0.22, 0.78, 0],
            [0.2, 0.85, 0.03],
        ]
    )
    if isinstance(frames, np.ndarray):
        s = 2 * np.pi * frames / (period_s or 10.0)
        frames = len(s)
    else:
        s = np.linspace(0, 2 * np.pi, frames)
    phase = rng.uniform(0, 2 * np.pi)
    centre = np.stack(
        [start[0] + walk_m * np.sin(s + phase), np.zeros(frames), start[1] + walk_m * 0.5 * np.cos(s + phase)], axis=1
    )
    heading = s + phase
    c, sn = np.cos(heading), np.sin(heading)
    rot = np.zeros((frames, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, sn, 1, -sn, c
    body = np.einsum("fij,kj->fki", rot, base) + centre[:, None]
    # Arms swing up and down (so the joints are not one rigid body over time).
    arms = np.array([5, 6, 7, 9, 10, 11, 21, 22, 23, 24])
    body[:, arms, 1] += 0.3 * np.sin(3 * s + rng.uniform(0, 6))[:, None]
    return body


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture
def make_rigid() -> Callable[..., np.ndarray]:
    return random_rigid


@pytest.fixture
def make_dancer() -> Callable[..., np.ndarray]:
    return dancer
