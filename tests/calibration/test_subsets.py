"""The batched fits (issue 10's speed) are the one-at-a-time fits: every held-out fold at once,
RANSAC's hypotheses at once, every identity proposal judged at once, each target track read
once. Each is held to the plain form it replaced."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.calibration.base import PointPairs
from kuatro.calibration.metrics import subset
from kuatro.calibration.pairing import N_JOINTS, Track, _assign_many, _candidates, _Rows
from kuatro.calibration.regression import fit_regression
from kuatro.calibration.rigid import apply, fit_rigid, residuals
from kuatro.calibration.robust import robust_fit
from kuatro.calibration.selection import evaluate
from kuatro.calibration.subsets import fit_rigid_groups, robust_fit_rows
from kuatro.plugins.calibrations.kabsch import AUTO_CANDIDATES, Kabsch, _RegressionRows


def _noisy_pairs(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray], truth: np.ndarray, frames: int = 120
) -> PointPairs:
    bodies = make_dancer(rng, frames, walk_m=2.0)
    target = apply(truth, bodies) + rng.normal(0, 0.015, bodies.shape)
    bad = rng.random(bodies.shape[:2]) < 0.05
    target[bad] += rng.normal(0, 0.4, (bad.sum(), 3))
    body, joint = np.divmod(np.arange(frames * 25), 25)
    weight = np.where(rng.random(frames * 25) < 0.1, 0.5, 1.0)
    weight[rng.random(frames * 25) < 0.03] = 0.0
    return PointPairs(bodies.reshape(-1, 3), target.reshape(-1, 3), weight, body / 30.0, joint, body)


@pytest.mark.parametrize("model", ["rigid", "similarity", "affine"])
def test_every_row_is_the_robust_fit_of_its_subset(
    model: str, rng: np.random.Generator, make_dancer: Callable[..., np.ndarray], make_rigid: Callable[..., np.ndarray]
) -> None:
    pairs = _noisy_pairs(rng, make_dancer, make_rigid(rng))
    rows = np.stack(
        [np.ones(len(pairs), bool)]
        + [(pairs.body * 7 // 120) % 5 != f for f in range(5)]
        + [rng.random(len(pairs)) < 0.6]
    )
    got = robust_fit_rows(pairs.source, pairs.target, pairs.weight, rows, model=model)
    for row, matrix in zip(rows, got):
        expect = robust_fit(pairs.source[row], pairs.target[row], pairs.weight[row], model=model, ransac=0).matrix
        np.testing.assert_allclose(matrix, expect, atol=1e-9)


def test_the_regression_of_whole_skeletons_is_the_average_of_theirs(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray], make_rigid: Callable[..., np.ndarray]
) -> None:
    pairs = _noisy_pairs(rng, make_dancer, make_rigid(rng))
    rows = np.stack([np.ones(len(pairs), bool), pairs.body < 80, pairs.body % 3 != 0])
    got = _RegressionRows().fit_rows(pairs, rows)
    for row, matrix in zip(rows, got):
        np.testing.assert_allclose(matrix, fit_regression(subset(pairs, row)).matrix, atol=1e-12)


def test_model_selection_scores_are_those_of_the_fits_one_by_one(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray], make_rigid: Callable[..., np.ndarray]
) -> None:
    pairs = _noisy_pairs(rng, make_dancer, make_rigid(rng), frames=200)
    kabsch = Kabsch()
    inliers = robust_fit(pairs.source, pairs.target, pairs.weight, body=pairs.body).inliers
    one_by_one: dict[str, Callable[[PointPairs], np.ndarray]] = {
        m: kabsch._fitter(m, ransac=0) for m in AUTO_CANDIDATES
    }
    one_by_one["regression"] = lambda p: fit_regression(p).matrix
    batched = {m: kabsch._rows_fitter(m) for m in AUTO_CANDIDATES} | {"regression": _RegressionRows()}
    slow, fast = evaluate(pairs, one_by_one, inliers), evaluate(pairs, batched, inliers)
    for name in slow:
        for key, value in slow[name].as_dict().items():
            assert fast[name].as_dict()[key] == pytest.approx(value, abs=1e-9), (name, key)


def test_ransac_hypotheses_in_one_batch_are_the_rigid_fits_of_each_skeleton(
    rng: np.random.Generator, make_rigid: Callable[..., np.ndarray]
) -> None:
    lengths = rng.integers(6, 26, 12)
    p = rng.normal(0, 0.5, (lengths.sum(), 3))
    q = apply(make_rigid(rng), p) + rng.normal(0, 0.02, p.shape)
    w = rng.uniform(0.1, 1.0, len(p))
    got = fit_rigid_groups(p, q, w, lengths)
    starts = np.concatenate([[0], np.cumsum(lengths)])
    for g, (lo, hi) in enumerate(zip(starts[:-1], starts[1:])):
        np.testing.assert_allclose(got[g], fit_rigid(p[lo:hi], q[lo:hi], w[lo:hi]), atol=1e-9)


# ------------------------------------------------------------------ pairing


def _track_at_reference(track: Track, times: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Track.at written one time at a time, as its docstring says."""
    pos = np.full((len(times), N_JOINTS, 3), np.nan)
    conf = np.zeros((len(times), N_JOINTS))
    for k, t in enumerate(times):
        exact = np.flatnonzero(np.abs(track.t - t) <= 1e-3)
        j = int(np.searchsorted(track.t, t))
        lo, hi = max(j - 1, 0), min(j, len(track.t) - 1)
        t0, t1 = track.t[lo], track.t[hi]
        if t0 <= t <= t1 and t1 - t0 <= max_gap_s:
            a = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
            if a == 0.0:
                p, c = track.positions[lo], track.confidence[lo]
            elif a == 1.0:
                p, c = track.positions[hi], track.confidence[hi]
            else:
                p = track.positions[lo] + a * (track.positions[hi] - track.positions[lo])
                c = np.minimum(track.confidence[lo], track.confidence[hi])
        elif len(exact) and (abs(t - t0) <= 1e-3 or abs(t - t1) <= 1e-3):
            i = lo if abs(t - t0) <= 1e-3 else hi
            p, c = track.positions[i], track.confidence[i]
        else:
            continue
        pos[k], conf[k] = p, np.where(np.isfinite(p).all(axis=1), c, 0.0)
    return pos, conf


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 25), gap=st.sampled_from([0.05, 0.1]))
def test_track_interpolation_is_the_one_time_at_a_time_form(seed: int, n: int, gap: float) -> None:
    rng = np.random.default_rng(seed)
    t = np.unique(np.sort(rng.choice(np.arange(0, 2, 1 / 30), n, replace=False)) + rng.normal(0, 2e-4, n))
    pos = rng.normal(size=(len(t), N_JOINTS, 3))
    pos[rng.random((len(t), N_JOINTS)) < 0.2] = np.nan
    track = Track("a", 0, t, pos, rng.uniform(0.1, 1.0, (len(t), N_JOINTS)))
    times = np.concatenate([rng.uniform(-0.1, 2.1, 15), t, t + rng.choice([-1e-3, 5e-4, 2e-3, 0.02], len(t))])
    got, expect = track.at(times, gap), _track_at_reference(track, times, gap)
    np.testing.assert_allclose(got[0], expect[0], atol=1e-12)
    np.testing.assert_array_equal(got[1], expect[1])


def _assign_reference(matrix: np.ndarray, rows: _Rows, gate_m: float) -> np.ndarray:
    """The assignment written plainly: per row the median joint distance; a row is kept when
    under the gate and the lowest (the earlier on a tie) of its instant's source track and of
    its instant's target track."""
    cands, keep = rows.cands, []
    t = np.concatenate([c.t for c in cands])
    a = np.concatenate([np.full(len(c.t), c.source_track) for c in cands])
    b = np.concatenate([np.full(len(c.t), c.target_track) for c in cands])
    cost = np.full(len(rows), np.inf)
    for r in range(len(rows)):
        ok = rows.weight[r] > 0
        if ok.any():
            d = np.sort(residuals(matrix, rows.source[r][ok], rows.target[r][ok]))
            cost[r] = d[(len(d) - 1) // 2]
    for r in range(len(rows)):
        same_t = np.abs(t - t[r]) < 5e-5
        ok = cost[r] < gate_m
        for other in (a, b):
            group = np.flatnonzero(same_t & (other == other[r]))
            ok &= group[np.argmin(cost[group])] == r
        keep.append(ok)
    return np.array(keep)


def test_proposals_judged_in_one_batch_keep_the_frames_each_would_alone(
    make_dancer: Callable[..., np.ndarray], make_rigid: Callable[..., np.ndarray], rng: np.random.Generator
) -> None:
    times = np.arange(0, 4, 1 / 30)
    truth = make_rigid(rng)
    dancers = [make_dancer(np.random.default_rng(k), times, start=(0.8 * k, 2.5), period_s=8.0 + k) for k in range(2)]
    src = [Track("s", k, times, d + rng.normal(0, 0.01, d.shape), np.ones(d.shape[:2])) for k, d in enumerate(dancers)]
    dst = [
        Track("d", k, times[5:] + 0.004, apply(truth, d[5:]), np.ones((len(times) - 5, N_JOINTS)))
        for k, d in enumerate(dancers[::-1])
    ]
    rows = _Rows.of(_candidates(src, dst, 0.1))
    matrices = np.stack([truth, make_rigid(rng), truth @ make_rigid(rng, max_t_m=0.05)])
    keep, _ = _assign_many(matrices, rows, 0.12)
    for k, m in enumerate(matrices):
        np.testing.assert_array_equal(keep[k], _assign_reference(m, rows, 0.12))
    # under the truth every shared instant of both dancers pairs (the target's first capture is
    # 4 ms after the source's sixth: that instant has nothing to interpolate from)
    assert keep[0].sum() == 2 * (len(times) - 6)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), shape=st.sampled_from([(1,), (7,), (40, 1), (300, 9), (12, 25)]))
def test_the_sum_over_xyz_is_the_product_with_ones_it_replaced(seed: int, shape: tuple[int, ...]) -> None:
    """sum3 flattens a stack before its matrix-vector product: bit for bit the same sums."""
    from kuatro.calibration.subsets import sum3

    rng = np.random.default_rng(seed)
    a = rng.random(shape + (3,)) * 10.0 ** rng.integers(-6, 4, shape + (3,))
    a[rng.random(shape + (3,)) < 0.05] = np.nan
    np.testing.assert_array_equal(sum3(a), a @ np.ones(3))


@settings(max_examples=80, deadline=None)
@given(values=st.lists(st.integers(-3, 5000), min_size=0, max_size=300))
def test_unique_skeleton_numbers_by_counting_are_np_unique(values: list[int]) -> None:
    """base.unique_ints counts where it can: the same values, order, dtype and inverse."""
    from kuatro.calibration.base import rows_where, unique_ints

    x = np.array(values, dtype=np.intp)
    np.testing.assert_array_equal(unique_ints(x), np.unique(x))
    assert unique_ints(x).dtype == np.unique(x).dtype
    got, inv = unique_ints(x, return_inverse=True)
    want, want_inv = np.unique(x, return_inverse=True)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(inv, want_inv)
    mask = x % 3 == 0
    np.testing.assert_array_equal(rows_where(np.stack([x, -x], axis=1), mask), np.stack([x, -x], axis=1)[mask])
