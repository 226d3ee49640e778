"""The compiled step kernel gives what the numpy one gives (``kuatro.fusion.kernel``), on the
simulator's views and on random ones with mirrors, outliers, gaps and padding: every part of the
``StepKernel`` seam — the fusion of a track table's rows, the arrivals noted, the centres, the
identity's steady-state tests — and the core built on either."""

from __future__ import annotations

import numpy as np
import pytest

from kuatro.fusion import compiled as fusion_kernel
from kuatro.fusion.fuse import (
    LEFT,
    RIGHT,
    fuse_many,
    mirror_flips,
    swap_hands,
    swap_sides,
    unswap_many,
    vote_hands_many,
)
from kuatro.fusion.kernel import FRESH, NumpyKernel, People, SteadyLayout, StepInput
from kuatro.fusion.tracks import TrackTable
from kuatro.skeleton import body_centres

pytestmark = pytest.mark.skipif(not fusion_kernel.AVAILABLE, reason="Numba is not installed (pip install kuatro[fast])")

from bodies import STANDING  # noqa: E402
from conftest import step_side_by_side  # noqa: E402

NUMPY = NumpyKernel()
COMPILED = fusion_kernel.CompiledKernel() if fusion_kernel.AVAILABLE else None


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
                view[np.r_[LEFT, RIGHT]] = view[np.r_[RIGHT, LEFT]]
            bad = rng.random(25) < 0.05
            view[bad] += rng.normal(0, 0.3, (bad.sum(), 3))  # gross outliers
            gone = rng.random(25) < 0.1
            view[gone] = np.nan
            pos[p, v] = view
            conf[p, v] = np.where(gone, 0.0, rng.choice([1.0, 0.5, 0.0], 25, p=[0.8, 0.15, 0.05]))
    weight = np.where(rng.random((people, slots)) < 0.1, 0.05, 1.0)
    return pos, conf, weight, views, previous


def as_table(pos, conf, hands=None, matrix=None) -> tuple[TrackTable, np.ndarray]:
    """``(rows, 25, 3)`` views as the rows of a track table (identity matrices by default), and
    the rows in the order given."""
    table = TrackTable(max(len(pos), 1))
    rows = np.array(
        [table.add(("k", i), np.eye(4) if matrix is None else matrix[i]) for i in range(len(pos))], dtype=np.intp
    )
    table.positions[rows], table.confidence[rows] = pos, conf
    if hands is not None:
        table.hands[rows] = hands
    return table, rows


def fuse_both(pos, conf, weight, views, previous, hands=None, matrix=None):
    """The kernels' fusion of people's views kept as rows of a track table (person ``p``'s view
    ``v`` is fresh row ``p * slots + v``)."""
    people, slots = conf.shape[:2]
    table, fresh = as_table(pos.reshape(-1, 25, 3), conf.reshape(-1, 25), hands, matrix)
    gather = np.arange(people * slots, dtype=np.intp).reshape(people, slots)
    group = People(np.append(weight.ravel(), 1.0), gather, np.asarray(views, dtype=np.intp), previous)
    return NUMPY.fuse(table, fresh, group, None), COMPILED.fuse(table, fresh, group, None)


@pytest.mark.parametrize("seed", range(40))
def test_the_compiled_fusion_is_the_numpy_fusion(seed):
    rng = np.random.default_rng(seed)
    pos, conf, weight, views, previous = random_people(rng, int(rng.integers(1, 7)), int(rng.integers(1, 9)))
    hands = rng.integers(0, 4, (pos.shape[0] * pos.shape[1], 2)).astype(np.int8)
    plain, compiled = fuse_both(pos, conf, weight, views, previous, hands)
    # a mirrored view's confidences and hands' states go back with its positions (``NumpyKernel.fuse``)
    flip = mirror_flips(pos, views, previous)
    seen_conf = conf if flip is None else swap_sides(conf, flip)
    seen_hands = hands.reshape(*pos.shape[:2], 2)
    seen_hands = seen_hands if flip is None else swap_hands(seen_hands, flip)
    expected = fuse_many(unswap_many(pos, views, previous), seen_conf, weight, previous=previous)
    for e, a, b in zip(expected, (plain.positions, plain.confidence), (compiled.positions, compiled.confidence)):
        np.testing.assert_allclose(a, e, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b, e, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(compiled.hands, plain.hands)
    np.testing.assert_array_equal(plain.hands, vote_hands_many(seen_hands))
    np.testing.assert_allclose(compiled.centres, plain.centres, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(plain.centres, body_centres(*expected), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", range(12))
def test_the_compiled_fusion_is_the_numpy_fusion_beyond_eight_views_and_with_joints_partly_missing(seed):
    """The compiled fusion's medians take eight views at once (its sorting network) and rank
    more one by one; a joint with some coordinates NaN is not the views' median's either."""
    rng = np.random.default_rng(100 + seed)
    pos, conf, weight, views, previous = random_people(rng, int(rng.integers(1, 5)), int(rng.integers(6, 13)))
    partly = rng.random(pos.shape) < 0.03
    pos[partly & ~np.isnan(pos).all(axis=-1, keepdims=True)] = np.nan
    plain, compiled = fuse_both(pos, conf, weight, views, previous)
    for a, b in ((plain.positions, compiled.positions), (plain.confidence, compiled.confidence)):
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(compiled.hands, plain.hands)
    np.testing.assert_allclose(compiled.centres, plain.centres, rtol=1e-12, atol=1e-12)


def test_no_people_and_lone_views():
    empty = (np.zeros((0, 1, 25, 3)), np.zeros((0, 1, 25)), np.zeros((0, 1)), np.zeros(0, int), np.zeros((0, 25, 3)))
    for fused in fuse_both(*empty):
        assert (
            fused.positions.shape == (0, 25, 3) and fused.confidence.shape == (0, 25) and fused.centres.shape == (0, 3)
        )
    lone = STANDING[None, None].copy()
    for fused in fuse_both(lone, np.ones((1, 1, 25)), np.ones((1, 1)), np.array([1]), np.full((1, 25, 3), np.nan)):
        np.testing.assert_array_equal(fused.positions[0], STANDING)


def random_table(rng: np.random.Generator, rows: int):
    positions, confidence = rng.normal(size=(rows, 25, 3)), rng.random((rows, 25))
    confidence[confidence < 0.2] = 0.0
    confidence[::4, :4] = 0.0  # some bodies without a trunk
    confidence[::7] = 0.0  # and some with nothing at all
    positions[rng.random((rows, 25)) < 0.05] = np.nan
    matrix = np.tile(np.eye(4), (rows, 1, 1))
    matrix[:, :3, :3] = np.linalg.qr(rng.normal(size=(rows, 3, 3)))[0]
    matrix[:, :3, 3] = rng.normal(size=(rows, 3))
    hands = rng.integers(0, 4, (rows, 2)).astype(np.int8)
    return as_table(positions, confidence, hands, matrix)


@pytest.mark.parametrize("seed", range(10))
def test_a_step_starts_the_same_in_both_kernels(seed):
    """``begin``: the arrivals noted, the fresh rows, their centres (taken into the output frame)
    and the steady-state test, and a steady step's fusion in the same pass."""
    tables = [random_table(np.random.default_rng(seed), 10) for _ in range(2)]
    for table, rows in tables:  # frames captured at some times; rows 0, 3, 6, 9 seen by the last step
        table.t[rows] = np.arange(10) * 0.1
        seen = rows[::3]
        table.seen_t[seen] = table.t[seen]
        table.arrived[seen] = [-6.0, 0.5, 0.9, -6.0]  # expired, stale, fresh, expired
    rows = tables[0][1]
    starts = [
        kernel.begin(table, rows, StepInput(1.0, 0.25, 5.0, 0.3, 0.6))
        for kernel, (table, _) in zip((NUMPY, COMPILED), tables)
    ]
    np.testing.assert_array_equal(starts[0].state, starts[1].state)
    assert set(starts[0].state.tolist()) == {0, 1, 2}  # stale, fresh and expired rows
    for name in ("seen_t", "arrived"):
        np.testing.assert_array_equal(getattr(tables[0][0], name), getattr(tables[1][0], name))
    np.testing.assert_allclose(starts[1].centres, starts[0].centres, rtol=1e-12, atol=1e-12)
    assert starts[0].steady == starts[1].steady == -1  # no layout: not tested
    # the same fresh rows again, with the layout of an assignment that holds: tested, and fused
    state = starts[0].state
    fresh = rows[state == FRESH]
    n = len(fresh)
    centres = starts[0].centres
    layout = SteadyLayout(
        centres + 0.01, np.full((2, n), -1, dtype=np.intp), np.zeros(n, dtype=np.intp), np.arange(n, dtype=np.intp)
    )
    people = People(
        np.ones(n + 1), np.arange(n, dtype=np.intp)[:, None], np.ones(n, dtype=np.intp), np.full((n, 25, 3), np.nan)
    )
    again = [
        kernel.begin(table, rows, StepInput(1.0, 0.25, 5.0, 0.3, 0.6, state, layout, people))
        for kernel, (table, _) in zip((NUMPY, COMPILED), tables)
    ]
    assert again[0].steady == again[1].steady == 1
    assert again[0].fused is not None and again[1].fused is not None
    for a, b in zip(
        (again[0].fused.positions, again[0].fused.confidence, again[0].fused.centres),
        (again[1].fused.positions, again[1].fused.confidence, again[1].fused.centres),
    ):
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(again[0].fused.hands, again[1].fused.hands)


@pytest.mark.parametrize("seed", range(5))
def test_the_compiled_kernel_reads_the_table_as_it_would_gather_it(seed):
    """The compiled step reads its views from the track table as they are, and gathers them
    only for the drift monitor: the same bits either way (a monitored step's centres are the
    gathered rows', an unmonitored one's the table's)."""
    rng = np.random.default_rng(seed)
    table, rows = random_table(rng, 10)
    table.t[rows] = table.seen_t[rows] = 0.0
    table.arrived[rows] = 0.0
    read = COMPILED.begin(table, rows, StepInput(0.1, 0.25, 5.0, 0.3, 0.6))
    gathered = COMPILED.begin(table, rows, StepInput(0.1, 0.25, 5.0, 0.3, 0.6, gather_views=True))
    np.testing.assert_array_equal(read.centres, gathered.centres)
    assert read.views is None and gathered.views is not None
    plain_views, _ = NUMPY.gather(table, rows[gathered.state == FRESH])
    np.testing.assert_allclose(gathered.views.positions, plain_views.positions, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(gathered.views.confidence, plain_views.confidence)
    np.testing.assert_array_equal(gathered.views.hands, plain_views.hands)
    fresh = rows[read.state == FRESH]
    n = len(fresh)
    gather = np.full((3, 3), n, dtype=np.intp)
    gather[0, :3], gather[1, :2], gather[2, :1] = [0, 1, 2], [3, 4], [5]
    people = People(rng.random(n + 1), gather, np.array([3, 2, 1], dtype=np.intp), rng.normal(size=(3, 25, 3)))
    a, b = COMPILED.fuse(table, fresh, people, None), COMPILED.fuse(table, fresh, people, gathered.views)
    for x, y in zip((a.positions, a.confidence, a.hands, a.centres), (b.positions, b.confidence, b.hands, b.centres)):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("seed", range(20))
def test_the_compiled_identity_tests_are_the_numpy_ones(seed):
    rng = np.random.default_rng(seed)
    n_sensors, n_persons, n = int(rng.integers(1, 5)), int(rng.integers(1, 5)), int(rng.integers(1, 9))
    sens, cols = rng.integers(0, n_sensors, n).astype(np.intp), rng.integers(0, n_persons, n).astype(np.intp)
    a, b = (
        NUMPY.layout_source(sens, cols, n_sensors, n_persons),
        COMPILED.layout_source(sens, cols, n_sensors, n_persons),
    )
    assert (a is None) == (b is None)
    centres, pc = rng.normal(scale=0.4, size=(n, 3)), rng.normal(scale=0.4, size=(n_persons, 3))
    if a is not None:
        np.testing.assert_array_equal(a, b)
        layout = SteadyLayout(pc, a, sens, cols)
        for sticky_m in (0.3, 1.0):
            assert NUMPY.steady(centres, layout, sticky_m, 0.6) == COMPILED.steady(centres, layout, sticky_m, 0.6)
    # the sensors whose assignment holds as it is, sensor by sensor
    order = np.argsort(sens, kind="stable").astype(np.intp)
    starts = np.searchsorted(sens[order], np.arange(n_sensors + 1)).astype(np.intp)
    own = np.where(rng.random(n) < 0.9, cols, -1)[order].astype(np.intp)
    pa, pb, fa, fb = pc.copy(), pc.copy(), np.full(n_persons, -1, dtype=np.intp), np.full(n_persons, -1, dtype=np.intp)
    s_plain = NUMPY.sensors_steady(centres, order, starts, 0, own, pa, fa, 0.3, 0.6)
    assert s_plain == COMPILED.sensors_steady(centres, order, starts, 0, own, pb, fb, 0.3, 0.6)
    np.testing.assert_array_equal(pa, pb)
    np.testing.assert_array_equal(fa, fb)


def test_the_core_gives_the_same_scene_with_and_without_numba():
    from kuatro.fusion.core import FusionCore
    from kuatro.sim import SimScene

    scene = SimScene.around(4, 3.0, 3, seed=5)
    compiled, plain = (
        FusionCore(scene.true_calibration("sim0")),
        FusionCore(scene.true_calibration("sim0"), compiled=False),
    )
    assert compiled.compiled and not plain.compiled and not plain.identity.kernel.compiled  # the fallback
    fused: dict[FusionCore, list[bool]] = {compiled: [], plain: []}
    for core in fused:

        def begin(table, rows, step, core=core, original=core.kernel.begin):  # the steady steps' one pass, counted
            start = original(table, rows, step)
            fused[core].append(start.fused is not None)
            return start

        core.kernel = type(core.kernel)()
        core.kernel.begin = begin
    for a, b in step_side_by_side(scene, (compiled, plain), 120):
        np.testing.assert_array_equal(a.user_ids, b.user_ids)
        np.testing.assert_allclose(a.positions, b.positions, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(a.confidence, b.confidence)
        np.testing.assert_array_equal(a.hands, b.hands)
    assert len(a) == 3
    assert sum(fused[compiled]) > 60  # most steps were steady, fused in the same pass as their input
    assert fused[compiled] == fused[plain]  # by both kernels at the same steps
