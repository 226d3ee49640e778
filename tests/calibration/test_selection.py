"""Model choice by held-out residual: affine only when it pays off away from the training data."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from kuatro.calibration.base import PointPairs
from kuatro.calibration.rigid import apply, rotation_y, to_matrix
from kuatro.calibration.selection import HeldOut, choose, folds
from kuatro.plugins.calibrations.kabsch import Kabsch


def _pairs(bodies: np.ndarray, matrix: np.ndarray, rng: np.random.Generator, noise_m: float = 0.01) -> PointPairs:
    frames = len(bodies)
    target = apply(matrix, bodies) + rng.normal(0, noise_m, bodies.shape)
    body, joint = np.divmod(np.arange(frames * 25), 25)
    return PointPairs(bodies.reshape(-1, 3), target.reshape(-1, 3), np.ones(frames * 25), body / 30.0, joint, body)


def test_rigid_truth_and_people_crossing_the_floor_choose_a_rigid_model(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray]
) -> None:
    bodies = make_dancer(rng, 300, start=(0.0, 3.0), walk_m=2.0)
    result = Kabsch().fit(_pairs(bodies, to_matrix(rotation_y(0.8), np.array([1.0, 0.0, 2.0])), rng))
    assert result.extra["model"] in ("rigid", "similarity")
    held = result.extra["held_out"]
    assert held["rigid"]["held_out_rms_m"] <= held["affine"]["held_out_rms_m"] * 1.02


def test_a_real_anisotropic_difference_chooses_the_affine_model(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray]
) -> None:
    # The second camera's tracking is 4 % taller and 3 % narrower: an affine truth.
    truth = to_matrix(rotation_y(0.8) @ np.diag([0.97, 1.04, 1.0]), np.array([1.0, 0.0, 2.0]))
    bodies = make_dancer(rng, 300, start=(0.0, 3.0), walk_m=0.5)
    result = Kabsch().fit(_pairs(bodies, truth, rng))
    assert result.extra["model"] == "affine"
    held = result.extra["held_out"]
    assert held["affine"]["held_out_rms_m"] < held["rigid"]["held_out_rms_m"]


def test_folds_keep_skeletons_whole_and_split_time_and_space(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray]
) -> None:
    pairs = _pairs(make_dancer(rng, 100), np.eye(4), rng)
    by_time, by_region = folds(pairs)
    for fold_of in (by_time, by_region):
        per_body = [np.unique(fold_of[pairs.body == b]) for b in range(100)]
        assert all(len(f) == 1 for f in per_body)
    assert sorted(np.unique(by_time)) == [0, 1, 2, 3, 4] and sorted(np.unique(by_region)) == [0, 1, 2]
    t_by_fold = [pairs.t[by_time == f].mean() for f in range(5)]
    assert t_by_fold == sorted(t_by_fold)


def test_choice_prefers_the_simpler_model_within_tolerance_but_never_loses_to_the_bound() -> None:
    def h(name: str, score: float) -> HeldOut:
        return HeldOut(name, score, score, score, score)

    scores = {
        "rigid": h("rigid", 0.0300),
        "similarity": h("similarity", 0.0299),
        "affine": h("affine", 0.0296),
        "regression": h("regression", 0.0310),
    }
    assert choose(scores, ("rigid", "similarity", "affine"), bound="regression") == "rigid"
    scores["regression"] = h("regression", 0.0298)
    assert choose(scores, ("rigid", "similarity", "affine"), bound="regression") == "affine"
