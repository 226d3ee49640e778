"""The compiled fusion gives what the numpy reference gives (``kuatro.fusion.fuse``), on the
simulator's views and on random ones with mirrors, outliers, gaps and padding."""

from __future__ import annotations

import numpy as np
import pytest

from kuatro.fusion import compiled as fusion_kernel
from kuatro.fusion.fuse import _LEFT, _RIGHT, fuse_many, unswap_many

pytestmark = pytest.mark.skipif(not fusion_kernel.AVAILABLE, reason="Numba is not installed (pip install kuatro[fast])")

from bodies import STANDING  # noqa: E402
from conftest import step_side_by_side  # noqa: E402


def reference(pos, conf, weight, views, previous):
    return fuse_many(unswap_many(pos, views, previous), conf, weight, previous=previous)


def random_people(rng: np.random.Generator, people: int, slots: int):
    views = rng.integers(1, slots + 1, people)
    pos = np.full((people, slots, 25, 3), np.nan)
    conf = np.zeros((people, slots, 25))
    previous = np.full((people, 25, 3), np.nan)
    for p in range(people):
        body = STANDING + rng.normal(0, 0.3, 3) * [1, 0, 1]
        if rng.random() < 0.7:
            previous[p] = body + rng.normal(0, 0.01, body.shape)
        for v in range(views[p]):
            view = body + rng.normal(0, 0.01, body.shape)
            if rng.random() < 0.3:  # mirrored arms and/or legs
                view[np.r_[_LEFT, _RIGHT]] = view[np.r_[_RIGHT, _LEFT]]
            bad = rng.random(25) < 0.05
            view[bad] += rng.normal(0, 0.3, (bad.sum(), 3))  # gross outliers
            gone = rng.random(25) < 0.1
            view[gone] = np.nan
            pos[p, v] = view
            conf[p, v] = np.where(gone, 0.0, rng.choice([1.0, 0.5, 0.0], 25, p=[0.8, 0.15, 0.05]))
    weight = np.where(rng.random((people, slots)) < 0.1, 0.05, 1.0)
    return pos, conf, weight, views, previous


@pytest.mark.parametrize("seed", range(40))
def test_the_compiled_fusion_is_the_numpy_fusion(seed):
    rng = np.random.default_rng(seed)
    args = random_people(rng, int(rng.integers(1, 7)), int(rng.integers(1, 9)))
    expected = reference(*args)
    got = fusion_kernel.fuse_people(*args)
    for e, g in zip(expected, got):
        np.testing.assert_allclose(g, e, rtol=1e-12, atol=1e-12)


def test_no_people_and_lone_views():
    empty = (np.zeros((0, 1, 25, 3)), np.zeros((0, 1, 25)), np.zeros((0, 1)), np.zeros(0, int), np.zeros((0, 25, 3)))
    pos, conf = fusion_kernel.fuse_people(*empty)
    assert pos.shape == (0, 25, 3) and conf.shape == (0, 25)
    lone = STANDING[None, None].copy()
    pos, conf = fusion_kernel.fuse_people(lone, np.ones((1, 1, 25)), np.ones((1, 1)), np.array([1]), np.full((1, 25, 3), np.nan))
    np.testing.assert_array_equal(pos[0], STANDING)


@pytest.mark.parametrize("seed", range(10))
def test_the_compiled_centres_and_hand_votes_are_the_numpy_ones(seed):
    from kuatro.fusion.fuse import vote_hands_many
    from kuatro.skeleton import body_centres

    rng = np.random.default_rng(seed)
    pos, conf, _, _, _ = random_people(rng, 6, 4)
    flat_pos, flat_conf = pos.reshape(-1, 25, 3), conf.reshape(-1, 25)
    flat_conf[::5, :4] = 0.0  # some bodies without a trunk
    flat_conf[::7] = 0.0  # and some with nothing at all
    np.testing.assert_allclose(fusion_kernel.body_centres(flat_pos, flat_conf), body_centres(flat_pos, flat_conf),
                               rtol=1e-12, atol=1e-12)  # fmt: skip
    states = rng.integers(0, 4, (6, 4, 2)).astype(np.int8)
    present = rng.random((6, 4)) < 0.8
    np.testing.assert_array_equal(fusion_kernel.vote_hands(states, present), vote_hands_many(states, present))


def test_the_core_gives_the_same_scene_with_and_without_numba():
    from kuatro.fusion.core import FusionCore
    from kuatro.sim import SimScene

    scene = SimScene.around(4, 3.0, 3, seed=5)
    compiled, plain = FusionCore(scene.true_calibration("sim0")), FusionCore(scene.true_calibration("sim0"), compiled=False)
    assert compiled.compiled and not plain.compiled and plain.identity._steady is None  # the fallback
    fused = []

    def step_fused(*args, **kwargs):  # the steady steps' one call, counted
        out = fusion_kernel.step_fused(*args, **kwargs)
        fused.append(out[-1] is not None)
        return out

    compiled._kernel = type("Kernel", (), {name: staticmethod(getattr(fusion_kernel, name)) for name in fusion_kernel.__all__})
    compiled._kernel.step_fused = staticmethod(step_fused)
    for a, b in step_side_by_side(scene, (compiled, plain), 120):
        np.testing.assert_array_equal(a.user_ids, b.user_ids)
        np.testing.assert_allclose(a.positions, b.positions, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(a.confidence, b.confidence)
        np.testing.assert_array_equal(a.hands, b.hands)
    assert len(a) == 3
    assert sum(fused) > 60  # most steps were steady, fused in the same call as their input


@pytest.mark.parametrize("seed", range(20))
def test_the_compiled_identity_tables_are_the_numpy_ones(seed):
    from kuatro.fusion.identity import IdentityTracker

    rng = np.random.default_rng(seed)
    plain, compiled = IdentityTracker(compiled=False), IdentityTracker()
    n_sensors, n_persons, n = int(rng.integers(1, 5)), int(rng.integers(1, 5)), int(rng.integers(1, 9))
    sens, cols = rng.integers(0, n_sensors, n).astype(np.intp), rng.integers(0, n_persons, n).astype(np.intp)
    a, b = plain._source(sens, cols, n_sensors, n_persons), compiled._source(sens, cols, n_sensors, n_persons)
    assert (a is None) == (b is None)
    if a is not None:
        np.testing.assert_array_equal(a, b)
    # the sensors whose assignment holds as it is, sensor by sensor
    centres, pc = rng.normal(scale=0.4, size=(n, 3)), rng.normal(scale=0.4, size=(n_persons, 3))
    order = np.argsort(sens, kind="stable").astype(np.intp)
    starts = np.searchsorted(sens[order], np.arange(n_sensors + 1)).astype(np.intp)
    own = np.where(rng.random(n) < 0.9, cols, -1)[order].astype(np.intp)
    pa, pb, fa, fb = pc.copy(), pc.copy(), np.full(n_persons, -1, dtype=np.intp), np.full(n_persons, -1, dtype=np.intp)
    assert plain._sensors_steady(centres, order, starts, 0, own, pa, fa) == compiled._sensors_steady(centres, order, starts, 0, own, pb, fb)
    np.testing.assert_array_equal(pa, pb)
    np.testing.assert_array_equal(fa, fb)


@pytest.mark.parametrize("seed", range(5))
def test_fusing_from_the_table_is_fusing_the_gathered_rows(seed):
    """A steady step reads its views from the track table as they are: the same bits as
    gathering them into the output frame first."""
    from kuatro.fusion.fuse import OUTLIER_M, SWAP_GAIN_M

    rng = np.random.default_rng(seed)
    rows = 10
    positions, confidence = rng.normal(size=(rows, 25, 3)), rng.random((rows, 25))
    confidence[confidence < 0.2] = 0.0
    positions[rng.random((rows, 25)) < 0.05] = np.nan
    matrix = np.tile(np.eye(4), (rows, 1, 1))
    matrix[:, :3, :3] = np.linalg.qr(rng.normal(size=(rows, 3, 3)))[0]
    matrix[:, :3, 3] = rng.normal(size=(rows, 3))
    hands = rng.integers(0, 4, (rows, 2)).astype(np.int8)
    fresh = np.sort(rng.choice(rows, 6, replace=False)).astype(np.intp)
    k = fusion_kernel
    pos, conf, seen_hands, centres = k._gather_tracks(positions, confidence, matrix, hands, fresh, k._TRUNK64)
    np.testing.assert_array_equal(k._table_centres(positions, confidence, matrix, fresh, k._TRUNK64), centres)
    gather, views = np.array([[0, 1, 2], [3, 4, 6], [5, 6, 6]], dtype=np.intp), np.array([3, 2, 1], dtype=np.intp)
    weight, previous = rng.random(7), rng.normal(size=(3, 25, 3))
    constants = (OUTLIER_M, SWAP_GAIN_M, k._LEFT64, k._RIGHT64, k._GROUP, k._TRUNK64, 4)
    gathered = k._fuse_gathered(pos, conf, weight, seen_hands, gather, views, previous, *constants)
    direct = k._fuse_table(positions, confidence, matrix, hands, fresh, weight, gather, views, previous, *constants)
    for a, b in zip(gathered, direct):
        np.testing.assert_array_equal(a, b)
