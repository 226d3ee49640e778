"""The intake's two kernel doors (``StepKernel.decode_joints`` and ``write_frames``): the compiled
kernel gives exactly what the numpy reference gives, on joint blocks with every kind of bad number
and on writes with late frames, gathers and a row's hand twice."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.fusion import compiled as fusion_kernel
from kuatro.fusion.kernel import FrameWrites, NumpyKernel
from kuatro.fusion.tracks import TrackTable
from kuatro.wire.protocol import BLOCK_WORDS, JOINT_BLOCK, NUMBER_WORDS

pytestmark = pytest.mark.skipif(not fusion_kernel.AVAILABLE, reason="Numba is not installed (pip install kuatro[fast])")

NUMPY = NumpyKernel()
COMPILED = fusion_kernel.CompiledKernel() if fusion_kernel.AVAILABLE else None

SPECIAL = [math.nan, math.inf, -math.inf, -0.0, 0.0, 1.0, 1.0000001, -1e-30, 3.4e38, 1e-45]


def blocks(numbers: np.ndarray) -> bytes:
    """``(n, 100)`` numbers as ``n`` joint blocks, big-endian float32 at their words."""
    n = len(numbers)
    words = np.tile(np.frombuffer(JOINT_BLOCK, dtype=np.uint32), n).reshape(n, BLOCK_WORDS)
    words[:, NUMBER_WORDS] = numbers.astype(">f4").view(np.uint32)
    return words.tobytes()


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 12),
    st.integers(0, 2**32 - 1),
    st.lists(st.tuples(st.integers(0, 11 * 100 - 1), st.sampled_from(SPECIAL)), max_size=4),
)
def test_the_compiled_decode_is_the_numpy_decode(n, seed, specials):
    rng = np.random.default_rng(seed)
    numbers = rng.uniform(-5, 5, (n, 100))
    numbers[:, 3::4] = rng.uniform(0, 1, (n, 25))
    for at, value in specials:
        numbers.flat[at % numbers.size] = value
    raw = blocks(numbers)
    want, good = NUMPY.decode_joints(raw, n)
    got, compiled_good = COMPILED.decode_joints(raw, n)
    assert got.shape == want.shape == (n, 25, 4)
    np.testing.assert_array_equal(got, want)  # (NaN where NaN)
    assert compiled_good is good
    finite = np.isfinite(numbers.astype(np.float32).astype(np.float64)).all()
    conf = numbers[:, 3::4].astype(np.float32)
    assert good is bool(finite and (conf >= 0).all() and (conf <= 1).all())


def tables(seed: int) -> tuple[TrackTable, TrackTable]:
    rng = np.random.default_rng(seed)
    pair = []
    for _ in range(2):
        table = TrackTable(16)
        for k in range(10):
            table.add(("c", k), np.eye(4))
        pair.append(table)
    stamps = rng.uniform(0, 10, 16)
    stamps[rng.random(16) < 0.2] = np.nan
    for table in pair:
        table.stamp[:] = stamps
        table.hands[:] = rng.integers(0, 5, (16, 2)) if table is pair[0] else pair[0].hands
    return pair[0], pair[1]


@pytest.mark.parametrize("seed", range(40))
def test_the_compiled_writes_are_the_numpy_writes(seed):
    rng = np.random.default_rng(seed)
    want_table, got_table = tables(seed)
    n_batch = 12
    positions = rng.normal(size=(n_batch, 25, 4))[:, :, :3]  # (a view, as the server's batch is)
    confidence = rng.uniform(0, 1, (n_batch, 25))
    n = int(rng.integers(0, 8))
    rows = rng.permutation(10)[:n].astype(np.intp)
    gather = rng.random() < 0.5
    index = rng.permutation(n_batch)[:n].astype(np.intp) if gather else np.zeros(0, dtype=np.intp)
    first = 0 if gather else int(rng.integers(0, n_batch - n + 1))
    times = np.array((rng.uniform(0, 10, n), want_table.stamp[rows] + rng.uniform(-0.5, 2, n)))
    times[1, rng.random(n) < 0.1] = np.nan
    h = int(rng.integers(0, 6))
    hands = np.array((rng.integers(0, 3, h), rng.integers(0, 2, h), rng.integers(0, 5, h)), dtype=np.intp)
    jump = float(rng.choice([60.0, 1.0, math.inf]))
    writes = FrameWrites(rows, index, first, positions, confidence, times, hands)
    want = NUMPY.write_frames(want_table, writes, jump)
    got = COMPILED.write_frames(got_table, writes, jump)
    assert got is want
    for name in ("positions", "confidence", "t", "stamp", "hands"):
        np.testing.assert_array_equal(getattr(got_table, name), getattr(want_table, name), err_msg=name)
    if want and n:
        at = index if gather else np.arange(first, first + n)
        np.testing.assert_array_equal(want_table.positions[rows], positions[at])
        np.testing.assert_array_equal(want_table.t[rows], times[0])
    elif n:  # a frame not within the jump: none written
        assert not np.isfinite(want_table.t[rows]).any()
    for r, hand in set(zip(hands[0].tolist(), hands[1].tolist())):  # the last state of each hand stays
        last = np.flatnonzero((hands[0] == r) & (hands[1] == hand))[-1]
        assert want_table.hands[r, hand] == hands[2, last]
