"""The paper's GA: the fast fitness equals the naive one, and the search finds the transform."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from kuatro.calibration.ga import GAParams, Genome, fast_score, naive_score, run_ga
from kuatro.calibration.rigid import Moments, apply, rotation_y, to_matrix, transform_error


def test_fast_fitness_equals_naive_fitness(rng: np.random.Generator) -> None:
    p = rng.normal(0, 1.5, (3000, 3))
    q = p + rng.normal(0, 0.02, p.shape)
    w = rng.uniform(0.25, 1.0, len(p))
    moments = Moments.of(p, q, w)
    genome = Genome("3d", moments, bound_m=5.0)
    genes = genome.random(50, rng)
    r, t = genome.decode(genes)
    assert np.allclose(fast_score(moments)(r, t), naive_score(p, q, w)(r, t), rtol=1e-12, atol=1e-14)


def test_ga_3d_finds_a_rigid_transform(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray], make_rigid: Callable[..., np.ndarray]
) -> None:
    truth = make_rigid(rng)
    p = make_dancer(rng, 60).reshape(-1, 3)
    q = apply(truth, p) + rng.normal(0, 0.015, p.shape)
    out = run_ga(p, q, np.ones(len(p)), GAParams(), seed=3)
    rot, trans = transform_error(out.matrix, truth, at=p.mean(axis=0))
    assert rot < 0.5 and trans < 0.01
    assert np.all(np.diff(out.history) >= -1e-12)  # elitism: the best never gets worse
    assert len(out.history) == 250


def test_ga_2d_is_the_papers_yaw_and_floor_translation(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray]
) -> None:
    truth = to_matrix(rotation_y(np.radians(130)), np.array([2.0, 0.3, -1.0]))
    p = make_dancer(rng, 60).reshape(-1, 3)
    q = apply(truth, p) + rng.normal(0, 0.015, p.shape)
    out = run_ga(p, q, np.ones(len(p)), GAParams(mode="2d"), seed=1)
    rot, trans = transform_error(out.matrix, truth, at=p.mean(axis=0))
    assert rot < 0.5 and trans < 0.01
    assert np.allclose(out.matrix[:3, :3][1], [0, 1, 0])  # a yaw only


def test_ga_is_seedable(rng: np.random.Generator, make_dancer: Callable[..., np.ndarray]) -> None:
    p = make_dancer(rng, 20).reshape(-1, 3)
    q = p + [1.0, 0.0, 0.5]
    params = GAParams(epochs=30)
    a = run_ga(p, q, np.ones(len(p)), params, seed=7)
    b = run_ga(p, q, np.ones(len(p)), params, seed=7)
    c = run_ga(p, q, np.ones(len(p)), params, seed=8)
    assert np.array_equal(a.history, b.history) and np.array_equal(a.matrix, b.matrix)
    assert not np.array_equal(a.history, c.history)
