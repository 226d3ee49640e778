"""Fusing several views of one body."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from kuatro.fusion.fuse import fuse, vote_hands
from kuatro.fusion.kernel import all_finite
from kuatro.skeleton import HandState


def _views(seed: int, k: int, noise: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    truth = rng.normal(size=(25, 3))
    return truth, truth + rng.normal(scale=noise, size=(k, 25, 3))


@given(st.integers(0, 10_000), st.integers(1, 6))
def test_agreeing_views_average_to_the_truth(seed, k):
    truth, views = _views(seed, k)
    fused, conf = fuse(views, np.ones((k, 25)))
    assert np.abs(fused - truth).max() < 0.05
    assert (conf == 1.0).all()


@given(st.integers(0, 10_000), st.integers(3, 6), st.integers(0, 24))
def test_a_gross_outlier_is_left_out(seed, k, joint):
    truth, views = _views(seed, k, noise=0.005)
    views[0, joint] += 0.5
    fused, _ = fuse(views, np.ones((k, 25)))
    assert np.linalg.norm(fused[joint] - truth[joint]) < 0.03


def test_two_views_that_disagree_keep_the_more_confident():
    truth, views = _views(0, 2, noise=0.0)
    views[1, 5] += 0.6
    conf = np.ones((2, 25))
    conf[1, 5] = 0.5
    fused, c = fuse(views, conf)
    np.testing.assert_allclose(fused[5], truth[5])
    assert c[5] == 1.0


def test_every_joint_one_sensor_reports_goes_out():
    truth, views = _views(1, 2, noise=0.0)
    views[0, :10] = np.nan
    conf = np.ones((2, 25))
    conf[0, :10] = 0
    views[1, 20:] = np.nan
    conf[1, 20:] = 0
    fused, c = fuse(views, conf)
    assert np.isfinite(fused).all() and (c > 0).all()
    np.testing.assert_allclose(fused, truth)


def test_weights_follow_confidence_and_sensor_weight():
    truth, views = _views(2, 2, noise=0.0)
    views[1] += 0.05  # within the outlier gate: both kept, weighted
    fused, _ = fuse(views, np.array([np.ones(25), np.full(25, 0.5)]))
    np.testing.assert_allclose(fused, truth + 0.05 / 3)
    fused, _ = fuse(views, np.ones((2, 25)), np.array([1.0, 0.0]))
    np.testing.assert_allclose(fused, truth)


def test_hand_state_majority_with_ties_to_the_higher_state():
    # initials, as in a truth table
    O, C, L, U = HandState.OPEN, HandState.CLOSED, HandState.LASSO, HandState.UNKNOWN  # noqa: E741
    assert list(vote_hands(np.array([[O, C], [O, L], [C, U]]))) == [O, L]
    assert list(vote_hands(np.array([[U, U]]))) == [U, U]
    assert list(vote_hands(np.array([[O, U], [U, U], [U, U]]))) == [O, U]


def test_a_mirrored_view_is_swapped_back():
    from bodies import STANDING
    from kuatro.fusion.fuse import unswap
    from kuatro.skeleton import JOINT_INDEX

    previous = STANDING.copy()
    previous[JOINT_INDEX["WristLeft"]] += [0, 0.9, 0]  # left arm raised
    previous[JOINT_INDEX["HandLeft"]] += [0, 0.9, 0]
    mirrored = previous.copy()
    for j in ("Shoulder", "Elbow", "Wrist", "Hand", "HandTip", "Thumb"):
        mirrored[JOINT_INDEX[j + "Left"]], mirrored[JOINT_INDEX[j + "Right"]] = (
            previous[JOINT_INDEX[j + "Right"]],
            previous[JOINT_INDEX[j + "Left"]],
        )
    views = np.stack([previous, mirrored])
    fixed = unswap(views, previous)
    np.testing.assert_allclose(fixed[1], previous)
    np.testing.assert_allclose(fixed[0], previous)
    # among three views the other two outvote a mirrored one, with no past needed
    fixed = unswap(np.stack([previous, mirrored, previous + 0.01]), None)
    np.testing.assert_allclose(fixed[1], previous)
    # a lone view is never judged against the fused past (that would lock a mistake in)
    assert unswap(mirrored[None], previous) is not None
    np.testing.assert_allclose(unswap(mirrored[None], previous)[0], mirrored)


def test_a_growing_disagreement_moves_the_fused_joint_smoothly():
    """No jump when two views drift apart past the outlier gate."""
    truth, views = _views(3, 2, noise=0.0)
    conf = np.ones((2, 25))
    conf[1] = 0.9
    path = []
    for d in np.linspace(0.0, 0.6, 121):
        v = views.copy()
        v[1, 0] = truth[0] + [d, 0, 0]
        path.append(fuse(v, conf)[0][0, 0])
    steps = np.abs(np.diff(path))
    assert steps.max() < 0.01
    assert path[-1] == truth[0, 0]  # far apart: the more confident view alone


@given(
    hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=1, max_dims=3, max_side=8),
        elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
    )
)
def test_all_finite_is_numpys_every_value_finite_up_to_overflow(values):
    """``all_finite`` (the step's one test of all the centres) says what ``np.isfinite(...).all()``
    says, except that a sum over the largest float says False (the caller then tests each)."""
    got = all_finite(values)
    if not np.isfinite(values).all():
        assert got is False
    elif np.abs(values).max(initial=0.0) < 1e150:
        assert got is True
