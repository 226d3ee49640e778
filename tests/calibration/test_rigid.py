"""The closed-form fits and the moments identity, on random rigid transforms."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.calibration.rigid import (
    Moments,
    apply,
    euler_xyz,
    fit_affine,
    fit_rigid,
    fit_yaw,
    rotation_y,
    to_matrix,
    transform_error,
)


def random_rigid(rng: np.random.Generator) -> np.ndarray:
    angles = rng.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi])
    return to_matrix(euler_xyz(angles[None])[0], rng.uniform(-4, 4, 3))


seeds = st.integers(0, 2**32 - 1)


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_kabsch_recovers_any_rigid_transform(seed: int) -> None:
    rng = np.random.default_rng(seed)
    truth = random_rigid(rng)
    p = rng.normal(0, 1, (40, 3))
    m = fit_rigid(p, apply(truth, p), rng.uniform(0.2, 1.0, 40))
    rot_err, t_err = transform_error(m, truth)
    assert rot_err < 1e-5 and t_err < 1e-8
    assert np.isclose(np.linalg.det(m[:3, :3]), 1.0)


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_reflection_guard_never_returns_a_mirror(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 1, (30, 3))
    mirrored = p * np.array([1.0, -1.0, 1.0])  # the best orthogonal map would be a reflection
    m = fit_rigid(p, mirrored)
    assert np.isclose(np.linalg.det(m[:3, :3]), 1.0)
    assert np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(seeds, st.floats(0.5, 2.0))
def test_umeyama_recovers_scale(seed: int, scale: float) -> None:
    rng = np.random.default_rng(seed)
    truth = random_rigid(rng)
    truth[:3, :3] *= scale
    p = rng.normal(0, 1, (30, 3))
    m = fit_rigid(p, apply(truth, p), scale=True)
    assert np.allclose(m, truth, atol=1e-8)


@settings(max_examples=30, deadline=None)
@given(seeds, st.floats(-3.1, 3.1))
def test_yaw_fit_recovers_level_transforms(seed: int, phi: float) -> None:
    rng = np.random.default_rng(seed)
    truth = to_matrix(rotation_y(phi), rng.uniform(-3, 3, 3))
    p = rng.normal(0, 1, (30, 3))
    assert np.allclose(fit_yaw(p, apply(truth, p)), truth, atol=1e-9)


def test_affine_is_exact_for_affine_data_and_constrained_when_asked(rng: np.random.Generator) -> None:
    truth = random_rigid(rng)
    truth[:3, :3] = truth[:3, :3] @ np.diag([1.2, 0.9, 1.0])
    p = rng.normal(0, 1, (50, 3))
    q = apply(truth, p)
    assert np.allclose(fit_affine(p, q), truth, atol=1e-9)
    clipped = fit_affine(p, q, max_strain=0.05)
    s = np.linalg.svd(clipped[:3, :3], compute_uv=False)
    assert s.max() <= 1.05 + 1e-9 and s.min() >= 0.95 - 1e-9


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_moments_give_the_same_error_as_transforming_every_point(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 2, (500, 3))
    q = rng.normal(0, 2, (500, 3))
    w = rng.uniform(0, 1, 500)
    mom = Moments.of(p, q, w)
    mats = [random_rigid(rng) for _ in range(8)]
    r = np.stack([m[:3, :3] for m in mats])
    t = np.stack([m[:3, 3] for m in mats])
    naive = np.array([w @ ((apply(m, p) - q) ** 2).sum(axis=1) for m in mats])
    assert np.allclose(mom.sse(r, t), naive, rtol=1e-10)
