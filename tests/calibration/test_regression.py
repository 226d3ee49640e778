"""The paper's per-skeleton regression (§3.2)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from kuatro.calibration.base import PointPairs
from kuatro.calibration.regression import fit_regression
from kuatro.calibration.rigid import apply, transform_error


def skeleton_pairs(source: np.ndarray, target: np.ndarray) -> PointPairs:
    frames = len(source)
    body, joint = np.divmod(np.arange(frames * 25), 25)
    return PointPairs(
        source=source.reshape(-1, 3),
        target=target.reshape(-1, 3),
        weight=np.ones(frames * 25),
        t=body / 30.0,
        joint=joint,
        body=body,
    )


def test_exact_for_noise_free_rigid_data(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray], make_rigid: Callable[..., np.ndarray]
) -> None:
    truth = make_rigid(rng)
    bodies = make_dancer(rng, 40)
    fit = fit_regression(skeleton_pairs(bodies, apply(truth, bodies) + rng.normal(0, 1e-6, bodies.shape)))
    rot, trans = transform_error(fit.matrix, truth, at=bodies.reshape(-1, 3).mean(axis=0))
    assert rot < 1e-3 and trans < 1e-4
    assert np.isclose(np.linalg.det(fit.matrix[:3, :3]), 1.0)
    assert fit.skeletons == 40


def test_outlier_rule_drops_joints_whose_distances_disagree(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray], make_rigid: Callable[..., np.ndarray]
) -> None:
    truth = make_rigid(rng)
    bodies = make_dancer(rng, 40)
    target = apply(truth, bodies) + rng.normal(0, 0.01, bodies.shape)
    out = target[:, 7] - target.mean(axis=1)
    target[:, 7] += 0.4 * out / np.linalg.norm(out, axis=1, keepdims=True)  # one hand 40 cm off, always
    fit = fit_regression(skeleton_pairs(bodies, target))
    assert fit.joints_used <= 40 * 24
    rot, trans = transform_error(fit.matrix, truth, at=bodies.reshape(-1, 3).mean(axis=0))
    assert rot < 1.0 and trans < 0.02
