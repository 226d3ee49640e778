"""Robust kabsch: outlier joints and a swapped body do not pull the fit."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from kuatro.calibration.rigid import apply, fit_rigid, transform_error
from kuatro.calibration.robust import robust_fit


def test_trimmed_refits_ignore_outliers_that_pull_plain_least_squares(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray], make_rigid: Callable[..., np.ndarray]
) -> None:
    truth = make_rigid(rng)
    bodies = make_dancer(rng, 100)
    target = apply(truth, bodies) + rng.normal(0, 0.015, bodies.shape)
    bad = rng.random(bodies.shape[:2]) < 0.05  # 5 % of joints thrown 20–60 cm off
    target[bad] += rng.normal(0, 1, (bad.sum(), 3)) * rng.uniform(0.2, 0.6, (bad.sum(), 1))
    # The left/right swap of a sensor seeing someone's back, in 10 frames.
    target[:10, [4, 5, 6, 7, 8, 9, 10, 11]] = target[:10, [8, 9, 10, 11, 4, 5, 6, 7]]
    p, q = bodies.reshape(-1, 3), target.reshape(-1, 3)
    body = np.repeat(np.arange(100), 25)
    at = p.mean(axis=0)
    plain = transform_error(fit_rigid(p, q), truth, at=at)
    fit = robust_fit(p, q, np.ones(len(p)), body=body)
    robust = transform_error(fit.matrix, truth, at=at)
    assert robust[0] < 0.3 and robust[1] < 0.005
    assert robust[1] < plain[1]
    assert fit.inliers[bad.ravel()].mean() < 0.1
