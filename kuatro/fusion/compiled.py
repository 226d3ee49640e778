"""The fusion step compiled with Numba (``pip install kuatro[fast]``): ``CompiledKernel``, the
``StepKernel`` (``kuatro.fusion.kernel``) a core uses when Numba is installed.

Why compiled: the numpy form (``NumpyKernel``: ``unswap_many`` then ``fuse_many``, and the
gathers around them) is about 150 numpy calls on arrays of a few thousand numbers; at 1–3 µs of
fixed cost per call it cannot come under 100 µs at 8 sensors × 6 users (issue 10), whereas the
arithmetic itself takes a few µs. The numpy form stays the reference: ``tests/fusion/test_compiled.py``
checks that both kernels give the same results, and a core falls back on it without Numba.

Each call into Numba costs several µs once the step's other work has left the caches, so a step
makes as few as it can: ``begin`` is one call (the arrivals noted, the fresh rows' centres, the
identity's steady-state test and, when it holds, the fusion of the last step's people); ``fuse``
another when the people changed. Both read the views from the track table as they are, each
joint taken into the output frame on the way (the same operations as gathering them first, the
same bits).

The intake's two doors are a call each too: ``_decode_blocks`` (a burst's joint blocks
byte-swapped, widened and checked in one pass, where the numpy form gathers, converts and makes
three reductions) and ``_write_frames`` (a batch's hand states, the late test and the rows'
writes, a dozen numpy calls). In the server, a synchronised burst of 8 × 6 is taken in 0.47×
the time and handed to the core in 0.70× (issue 19).

Inside a call the work that is the same for every joint runs over the joints in loops without a
branch, which LLVM runs four joints at a time (AVX2): the one-instant filter's update and view
(``_bring_forward``), and the fusion's medians, distances, weights and sums (``_fuse_rows``, a
person's views laid out ``(views, 3, 25)``). A value that depends on a test is taken by
``_select`` (one LLVM ``select``), not by a conditional expression, which Numba compiles to
branches that LLVM then masks or leaves scalar. Bit-equal to the branch-by-branch forms they
replaced; on recorded steps of 8 sensors × 6 dancers the step's first call takes 0.71–0.75× their time
(the filter 0.63×, the fusion 0.72–0.76×).
"""

from __future__ import annotations

import logging
import math
import sys

import numpy as np

from kuatro.fusion.fuse import ARMS, LEFT, LIMB_GROUP, OUTLIER_M, RIGHT, SWAP_GAIN_M
from kuatro.fusion.instant import JOINT_GROUP, InstantSettings
from kuatro.fusion.kernel import (
    FrameWrites,
    Fused,
    NumpyKernel,
    People,
    SteadyLayout,
    StepInput,
    StepKernel,
    StepStart,
    Views,
)
from kuatro.fusion.tracks import TrackTable
from kuatro.skeleton import N_JOINTS, TRUNK, HandState
from kuatro.wire.protocol import JOINT_BLOCK, NUMBER_WORDS, decode_joint_blocks

log = logging.getLogger(__name__)

try:
    from numba import njit
except ImportError:  # the numpy form is used instead
    njit = None

AVAILABLE = njit is not None
_LITTLE_ENDIAN = sys.byteorder == "little"


def _select(cond: bool, a: float, b: float) -> float:
    """``a if cond else b`` as one LLVM ``select`` when compiled: a conditional expression
    compiles to branches, which LLVM's vectoriser turns into masked loads and stores (slow on
    AMD's CPUs) or gives up on. Both values are computed, so keep them cheap and safe."""
    return a if cond else b


if njit is not None:
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def _select(typingctx, cond, a, b):  # type: ignore[no-redef]  # noqa: F811
        if a != b or not isinstance(cond, types.Boolean):
            return None

        def codegen(context, builder, signature, args):
            return builder.select(*args)

        return a(cond, a, b), codegen


# The compiled functions take the step's arrays in tuples, as they are grouped in the seam's
# records (Numba passes a tuple of arrays as cheaply as the arrays one by one).
TableArrays = tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]  # a TrackTable's positions, confidence, matrix, hands, instant_w
Arrivals = tuple[np.ndarray, np.ndarray, np.ndarray]  # a TrackTable's t, seen_t, arrived
Timing = tuple[float, float, float, float, float]  # StepInput's now, stale_s, expire_s, sticky_m, match_m
LayoutArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # SteadyLayout's start, source, sens, cols
PeopleArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # People's weight, gather, views, previous
Shape = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # LEFT, RIGHT, LIMB_GROUP, TRUNK (int64)
Limits = tuple[float, float, int]  # OUTLIER_M, SWAP_GAIN_M, the number of hand states
Estimates = tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray
]  # a TrackTable's positions, est_flat, est_row, instant (positions and instant as (rows, 25 · 3))
InstantNumbers = np.ndarray  # InstantSettings.numbers(): 18 floats (an array: one object to unbox, not 18)
Empties = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # (0, 25, 3), (0, 25), (0, 2) int8, (0, 3)


def _median(values: np.ndarray, count: int, valid_rows: int) -> float:
    """The median as ``fusion._nan_median`` takes it: of the sorted non-NaN values (the first
    ``count`` of ``values``; ``values`` may be reordered), the entries at ``(n-1)//2`` and
    ``n//2`` with ``n`` the number of wholly valid rows.

    Without a branch on the data: a sort's branches depend on the values, and each new frame's
    values defeat the branch predictor (an insertion sort took half of the fusion on the
    simulator's frames, issue 10). Up to eight values go through ``_median8``'s sorting network
    of min and max; more are ranked by counting."""
    if valid_rows == 0:
        return math.nan
    if count <= 8 and len(values) >= 8:
        for i in range(count, 8):
            values[i] = math.nan  # (not there: sorted last)
        v = values
        return _median8(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], valid_rows)
    lo, hi = max((valid_rows - 1) // 2, 0), max(valid_rows // 2, 0)
    a = b = 0.0
    for i in range(count):
        x = values[i]
        rank = 0
        for k in range(count):
            y = values[k]
            rank += (y < x) | ((y == x) & (k < i))
        a = x if rank == lo else a
        b = x if rank == hi else b
    return 0.5 * (a + b)


def _dist(a: np.ndarray, i: int, b: np.ndarray, k: int) -> float:
    """``|a[i] − b[k]|`` of rows of two ``(n, 3)`` arrays (NaN propagates). Indices, not row
    slices: a slice in a compiled loop costs a reference count, and these run a thousand
    times a step."""
    return math.sqrt((a[i, 0] - b[k, 0]) ** 2 + (a[i, 1] - b[k, 1]) ** 2 + (a[i, 2] - b[k, 2]) ** 2)


def _median8(
    x0: float, x1: float, x2: float, x3: float, x4: float, x5: float, x6: float, x7: float, rows: int
) -> float:
    """The median of eight values, NaN standing for a value that is not there (sorted last, as
    +inf), as ``_median`` takes it for ``rows`` wholly valid rows. Straight-line code (no branch,
    no memory), so that a loop of it over the joints runs four joints at a time."""
    v0, v1, v2, v3 = _inf_nan(x0), _inf_nan(x1), _inf_nan(x2), _inf_nan(x3)
    v4, v5, v6, v7 = _inf_nan(x4), _inf_nan(x5), _inf_nan(x6), _inf_nan(x7)
    # an optimal sorting network for eight values (Knuth, TAOCP vol. 3, §5.3.4), 19 comparators:
    # written out, as a loop over a table of them would not compile to straight min and max
    v0, v2 = min(v0, v2), max(v0, v2)
    v1, v3 = min(v1, v3), max(v1, v3)
    v4, v6 = min(v4, v6), max(v4, v6)
    v5, v7 = min(v5, v7), max(v5, v7)
    v0, v4 = min(v0, v4), max(v0, v4)
    v1, v5 = min(v1, v5), max(v1, v5)
    v2, v6 = min(v2, v6), max(v2, v6)
    v3, v7 = min(v3, v7), max(v3, v7)
    v0, v1 = min(v0, v1), max(v0, v1)
    v2, v3 = min(v2, v3), max(v2, v3)
    v4, v5 = min(v4, v5), max(v4, v5)
    v6, v7 = min(v6, v7), max(v6, v7)
    v2, v4 = min(v2, v4), max(v2, v4)
    v3, v5 = min(v3, v5), max(v3, v5)
    v1, v4 = min(v1, v4), max(v1, v4)
    v3, v6 = min(v3, v6), max(v3, v6)
    v1, v2 = min(v1, v2), max(v1, v2)
    v3, v4 = min(v3, v4), max(v3, v4)
    v5, v6 = min(v5, v6), max(v5, v6)
    lo, hi = max((rows - 1) // 2, 0), max(rows // 2, 0)
    median = 0.5 * (_pick8(v0, v1, v2, v3, v4, v5, v6, v7, lo) + _pick8(v0, v1, v2, v3, v4, v5, v6, v7, hi))
    return _select(rows > 0, median, math.nan)


def _inf_nan(x: float) -> float:
    return _select(x != x, math.inf, x)


def _pick8(v0: float, v1: float, v2: float, v3: float, v4: float, v5: float, v6: float, v7: float, k: int) -> float:
    """The ``k``-th of eight values, by selects (no indexing: it stays in registers)."""
    out = v0
    out = _select(k == 1, v1, out)
    out = _select(k == 2, v2, out)
    out = _select(k == 3, v3, out)
    out = _select(k == 4, v4, out)
    out = _select(k == 5, v5, out)
    out = _select(k == 6, v6, out)
    return _select(k == 7, v7, out)


def _side_gains(
    pos: np.ndarray,
    v: int,
    ref: np.ndarray,
    ref_mirrored: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    group: np.ndarray,
    near: np.ndarray,
    across: np.ndarray,
    out: np.ndarray,
) -> None:
    """``fusion._mirror_gain`` of view ``v`` of ``pos`` ``(views, 3, 25)`` against ``ref`` ``(3,
    25)`` → ``out (2,)``; ``ref_mirrored``: ``ref`` with each side's joints in the other's place.
    Each joint's distance to the reference's same joint and to its other side's, over all the
    joints at once (``near``, ``across``: scratch of 25), then the pairs' sums in their order."""
    for j in range(pos.shape[2]):
        near[j] = math.sqrt(
            (pos[v, 0, j] - ref[0, j]) ** 2 + (pos[v, 1, j] - ref[1, j]) ** 2 + (pos[v, 2, j] - ref[2, j]) ** 2
        )
        across[j] = math.sqrt(
            (pos[v, 0, j] - ref_mirrored[0, j]) ** 2
            + (pos[v, 1, j] - ref_mirrored[1, j]) ** 2
            + (pos[v, 2, j] - ref_mirrored[2, j]) ** 2
        )
    s0 = s1 = c0 = c1 = 0.0
    for i in range(len(left)):
        a, b = left[i], right[i]
        g = near[a] - across[a] + near[b] - across[b]
        if not math.isnan(g):
            if group[i] == 0:
                s0 += g
                c0 += 1
            else:
                s1 += g
                c1 += 1
    out[0] = s0 / c0 if c0 > 0 else math.nan
    out[1] = s1 / c1 if c1 > 0 else math.nan


def _mirrored(ref: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``ref`` ``(3, 25)`` with each side's joints in the other's place (``_MIRROR``) → ``out``."""
    for d in range(3):
        for j in range(ref.shape[1]):
            out[d, j] = ref[d, _MIRROR[j]]
    return out


def _view_medians(
    pos: np.ndarray,
    finite: np.ndarray,
    n_views: int,
    rows: np.ndarray,
    whole: np.ndarray,
    median: np.ndarray,
    column: np.ndarray,
) -> None:
    """Each joint's median over the views ``pos`` ``(slots, 3, 25)`` (``_median``'s: of the
    non-NaN values, with ``rows[j]`` the number of wholly finite views) → ``median`` ``(3, 25)``;
    ``whole[j]``: no view has some of the joint's coordinates NaN. Up to eight views, all the
    joints at once through ``_median8`` (the slots after ``n_views`` are NaN)."""
    n_joints = pos.shape[2]
    rows[:] = 0
    for v in range(n_views):
        for j in range(n_joints):
            rows[j] += finite[v, j]
    whole[:] = True
    for d in range(3):
        if pos.shape[0] == 8:
            for j in range(n_joints):
                x0, x1, x2, x3 = pos[0, d, j], pos[1, d, j], pos[2, d, j], pos[3, d, j]
                x4, x5, x6, x7 = pos[4, d, j], pos[5, d, j], pos[6, d, j], pos[7, d, j]
                count = (x0 == x0) + (x1 == x1) + (x2 == x2) + (x3 == x3)
                count += (x4 == x4) + (x5 == x5) + (x6 == x6) + (x7 == x7)
                whole[j] &= count == rows[j]
                median[d, j] = _median8(x0, x1, x2, x3, x4, x5, x6, x7, rows[j])
        else:  # more than eight views: ``_median``'s ranking
            for j in range(n_joints):
                count = 0
                for v in range(n_views):
                    if not math.isnan(pos[v, d, j]):
                        column[count] = pos[v, d, j]
                        count += 1
                whole[j] &= count == rows[j]
                median[d, j] = _median(column, count, rows[j])


def _fuse_rows(
    tab: TableArrays,
    table_rows: np.ndarray,
    people: PeopleArrays,
    shape: Shape,
    limits: Limits,
    seen_hands: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``fuse_many(unswap_many(views[gather], views, previous), ...)`` (a mirrored view's
    confidences and one-instant weights swapped with its positions: ``NumpyKernel.fuse``) of a
    track table's ``positions``, ``confidence`` and ``matrix`` without gathering: person ``p``'s
    view ``v`` is row ``g = gather[p, v]`` of the fresh rows ``table_rows``, table row
    ``table_rows[g]`` taken into the output frame as ``_gather_tracks`` does (``g ==
    len(table_rows)``: the padding view), with fusion weight ``weight[g]``; a view whose arms
    are put back has its hands' states in ``seen_hands`` ``(people, slots, 2)`` exchanged
    (``fuse.swap_hands``). The fresh rows are not gathered first (issue 10: on a busy machine
    the step's time follows the memory it touches).

    A person's views are laid out axis by axis over the joints, ``(views, 3, 25)``, and the work
    that is the same for every joint (the medians, the distances, the weighted sums) runs over
    all the joints in loops without a branch, which LLVM runs four joints at a time; what
    depends on one joint's case (two views, a median of other views, every view an outlier)
    runs joint by joint after. The same operations in the same order as ``NumpyKernel``'s:
    the same bits."""
    positions, confidence, matrix, _, joint_weight = tab
    weight, gather, views, previous = people
    left, right, group, _ = shape
    outlier_m, swap_gain_m, _ = limits
    n_people, n_views = gather.shape
    n_joints = positions.shape[1]
    n_rows = len(table_rows)
    out_pos = np.full((n_people, n_joints, 3), np.nan)
    out_conf = np.zeros((n_people, n_joints))
    # scratch, allocated once: allocations in the loops would cost most. At least eight view
    # slots, the ones after the person's NaN: the medians' sorting network reads eight.
    slots = max(n_views, 8)
    pos = np.full((slots, 3, n_joints), np.nan)
    finite = np.zeros((n_views, n_joints), dtype=np.bool_)
    seen_conf = np.zeros((n_views, n_joints))  # each view's confidences (swapped with its positions)
    seen_jw = np.ones((n_views, n_joints))  # each view's one-instant weights (swapped with them too)
    column = np.empty(slots)
    rows = np.zeros(n_joints, dtype=np.int64)  # each joint's wholly finite views
    whole = np.zeros(n_joints, dtype=np.bool_)
    median = np.full((3, n_joints), np.nan)
    mirrored = np.empty((3, n_joints))
    prev = np.empty((3, n_joints))
    near = np.empty(n_joints)
    across = np.empty(n_joints)
    gains = np.empty((n_views, 2))
    prev_gains = np.empty((2, 2))
    flip = np.zeros((n_views, 2), dtype=np.bool_)
    w = np.zeros((n_views, n_joints))
    valid = np.zeros((n_views, n_joints), dtype=np.bool_)
    n_valid = np.zeros(n_joints, dtype=np.int64)
    consensus = np.empty((3, n_joints))
    kept = np.zeros(n_joints, dtype=np.bool_)
    total = np.zeros(n_joints)
    sums = np.zeros((3, n_joints))
    conf = np.zeros(n_joints)
    for p in range(n_people):
        k = views[p]
        for v in range(n_views):
            r = gather[p, v]
            if r >= n_rows:  # the padding view: NaN, confidence 0
                for j in range(n_joints):
                    pos[v, 0, j] = pos[v, 1, j] = pos[v, 2, j] = math.nan
                    finite[v, j] = False
                    seen_conf[v, j] = 0.0
                    seen_jw[v, j] = 1.0
            else:
                tr = table_rows[r]
                m = _row_matrix(matrix, tr)
                for j in range(n_joints):
                    x, y, z = _to_output(m, positions[tr, j, 0], positions[tr, j, 1], positions[tr, j, 2])
                    pos[v, 0, j], pos[v, 1, j], pos[v, 2, j] = x, y, z
                    finite[v, j] = math.isfinite(x + y + z)
                    seen_conf[v, j] = confidence[tr, j]
                    seen_jw[v, j] = joint_weight[tr, j]
        # --- the mirror check (unswap_many)
        checked = k >= 2 and n_views >= 2  # (a mirror check needs two views)
        medians = checked and k > 2
        if medians:  # three views or more: each against the views' median
            _view_medians(pos, finite, n_views, rows, whole, median, column)
            _mirrored(median, mirrored)
            gains[:] = math.nan
            for v in range(min(k, n_views)):  # the empty slots after them stay NaN
                _side_gains(pos, v, median, mirrored, left, right, group, near, across, gains[v])
        elif checked:  # two views: each against the other
            gains[:] = math.nan
            for v in range(2):
                for d in range(3):
                    for j in range(n_joints):
                        prev[d, j] = pos[1 - v, d, j]
                _side_gains(pos, v, prev, _mirrored(prev, mirrored), left, right, group, near, across, gains[v])
        any_flip = False
        if checked:
            for v in range(n_views):
                for g in range(2):
                    flip[v, g] = gains[v, g] > 2 * swap_gain_m
                    any_flip |= flip[v, g]
        if k == 2 and any_flip:
            prev_gains[:] = math.nan
            for d in range(3):
                for j in range(n_joints):
                    prev[d, j] = previous[p, j, d]
            _mirrored(prev, mirrored)
            for v in range(2):
                _side_gains(pos, v, prev, mirrored, left, right, group, near, across, prev_gains[v])
            for g in range(2):
                if flip[0, g] and flip[1, g]:
                    flip[0, g] = flip[1, g] = False
                    if math.isfinite(prev_gains[0, g]) and math.isfinite(prev_gains[1, g]):
                        top = max(prev_gains[0, g], prev_gains[1, g])
                        for v in range(2):
                            flip[v, g] = prev_gains[v, g] == top and prev_gains[v, g] > 2 * swap_gain_m
        if any_flip:
            for v in range(n_views):
                for i in range(len(left)):
                    if flip[v, group[i]]:
                        a, b = left[i], right[i]
                        for d in range(3):
                            pos[v, d, a], pos[v, d, b] = pos[v, d, b], pos[v, d, a]
                        finite[v, a], finite[v, b] = finite[v, b], finite[v, a]
                        # what the view says of a joint goes with it (``fuse.swap_sides``)
                        seen_conf[v, a], seen_conf[v, b] = seen_conf[v, b], seen_conf[v, a]
                        seen_jw[v, a], seen_jw[v, b] = seen_jw[v, b], seen_jw[v, a]
                if flip[v, ARMS]:  # (a compiled-in constant)
                    seen_hands[p, v, 0], seen_hands[p, v, 1] = seen_hands[p, v, 1], seen_hands[p, v, 0]
            if medians:  # the medians of the views as they are now (the fusion's consensus)
                _view_medians(pos, finite, n_views, rows, whole, median, column)
        # --- the fusion (fuse_many)
        n_valid[:] = 0
        for v in range(n_views):
            wr = weight[gather[p, v]]
            for j in range(n_joints):
                x = seen_conf[v, j] * wr
                good = (x > 0) & finite[v, j]
                valid[v, j] = good
                w[v, j] = _select(good, x, 0.0)
                n_valid[j] += good
        # each joint's consensus: the views' median (taken again after a flip: a view seen from
        # behind is usual) when every finite view is valid and none has some coordinates NaN
        # (the same values); else its own case
        for j in range(n_joints):
            nv = n_valid[j]
            if nv == 0:
                continue
            if nv == 2:
                best, best_score = -1, -np.inf
                for v in range(n_views):
                    if not valid[v, j]:
                        continue
                    score = w[v, j]
                    dist = math.sqrt(
                        (pos[v, 0, j] - previous[p, j, 0]) ** 2
                        + (pos[v, 1, j] - previous[p, j, 1]) ** 2
                        + (pos[v, 2, j] - previous[p, j, 2]) ** 2
                    )
                    score -= 1e-3 * (1e3 * math.sqrt(3.0) if math.isnan(dist) else dist)
                    if best < 0 or score > best_score:
                        best, best_score = v, score
                for d in range(3):
                    consensus[d, j] = pos[best, d, j]
            elif medians and whole[j] and nv == rows[j]:  # the valid views are the finite ones
                for d in range(3):
                    consensus[d, j] = median[d, j]
            else:
                for d in range(3):
                    count = 0
                    for v in range(n_views):
                        if valid[v, j]:
                            column[count] = pos[v, d, j]
                            count += 1
                    consensus[d, j] = _median(column, count, nv)
        # each view's fade by its distance to the consensus, and the weighted sums, view by view
        # in their order (a term not kept adds +0.0: the same sums)
        total[:] = 0.0
        sums[:] = 0.0
        conf[:] = 0.0
        kept[:] = False
        for v in range(n_views):
            for j in range(n_joints):
                dist = math.sqrt(
                    (pos[v, 0, j] - consensus[0, j]) ** 2
                    + (pos[v, 1, j] - consensus[1, j]) ** 2
                    + (pos[v, 2, j] - consensus[2, j]) ** 2
                )
                f = min(max((2 * outlier_m - dist) / outlier_m, 0.0), 1.0)
                keep = valid[v, j] & (f > 0)
                wk = w[v, j] * f * seen_jw[v, j]
                total[j] += _select(keep, wk, 0.0)
                sums[0, j] += _select(keep, wk * pos[v, 0, j], 0.0)
                sums[1, j] += _select(keep, wk * pos[v, 1, j], 0.0)
                sums[2, j] += _select(keep, wk * pos[v, 2, j], 0.0)
                conf[j] = _select(keep, max(conf[j], seen_conf[v, j]), conf[j])
                kept[j] |= keep
        for j in range(n_joints):
            if n_valid[j] > 0 and not kept[j]:  # every view disagrees: the best-weighted one alone
                best = 0
                for v in range(n_views):
                    if w[v, j] > w[best, j]:
                        best = v
                wk = w[best, j] * 1.0 * seen_jw[best, j]
                total[j] = 0.0 + wk
                if valid[best, j]:
                    for d in range(3):
                        sums[d, j] = 0.0 + wk * pos[best, d, j]
                conf[j] = max(0.0, seen_conf[best, j])
        for j in range(n_joints):
            if total[j] > 0:
                out_pos[p, j, 0] = sums[0, j] / total[j]
                out_pos[p, j, 1] = sums[1, j] / total[j]
                out_pos[p, j, 2] = sums[2, j] / total[j]
                out_conf[p, j] = conf[j]
    return out_pos, out_conf


def _centres(positions: np.ndarray, confidence: np.ndarray, trunk: np.ndarray) -> np.ndarray:
    """``skeleton.body_centres``: the mean of the reported trunk joints, else of all reported
    (``_table_centres`` of every row under the identity, which changes no finite value)."""
    n = confidence.shape[0]
    eye = np.zeros((n, 4, 4))
    for i in range(n):
        for d in range(4):
            eye[i, d, d] = 1.0
    return _table_centres(positions, confidence, eye, np.arange(n), trunk)


def _votes(states: np.ndarray, present: np.ndarray, n_states: int) -> np.ndarray:
    """``fusion.vote_hands_many``: per person and hand, the state most views report (unknown
    views do not vote), ties to the higher state; unknown when no view knows."""
    n, n_views, hands = states.shape
    out = np.zeros((n, hands), dtype=np.int8)
    counts = np.zeros(n_states, dtype=np.int64)
    for i in range(n):
        for h in range(hands):
            counts[:] = 0
            for v in range(n_views):
                s = states[i, v, h]
                if present[i, v] and 0 < s < n_states:
                    counts[s] += 1
            best = 0
            for s in range(n_states - 1, 0, -1):  # from the highest: ties go to it
                if counts[s] > 0 and counts[s] > counts[best]:
                    best = s
            out[i, h] = best
    return out


def _note_rows(rows: np.ndarray, arrivals: Arrivals, confidence: np.ndarray, timing: Timing) -> np.ndarray:
    """Note the arrivals of ``rows`` of a track table (a capture time that changed since the
    last step arrived by ``now``: ``seen_t``, ``arrived`` updated in place) and sort them:
    ``(n,)`` int8, 2 where the track expired (nothing arrived for ``expire_s``), 1 where it is
    fresh (a frame arrived within ``stale_s`` and it reports a joint), 0 otherwise."""
    t, seen_t, arrived = arrivals
    now, stale_s, expire_s, _, _ = timing
    n, n_joints = len(rows), confidence.shape[1]
    out = np.zeros(n, dtype=np.int8)
    for i in range(n):
        r = rows[i]
        if not t[r] == seen_t[r]:  # NaN: a new row
            seen_t[r] = t[r]
            arrived[r] = now
        age = now - arrived[r]
        if age > expire_s:
            out[i] = 2
        elif age <= stale_s:
            for j in range(n_joints):
                if confidence[r, j] > 0:
                    out[i] = 1
                    break
    return out


def _row_matrix(matrix: np.ndarray, r: int) -> tuple[float, ...]:
    """The top three rows of row ``r``'s 4 × 4 matrix (sensor space → output frame), as twelve
    numbers: loaded once for a row's joints (a kernel's writes may alias the table to LLVM,
    which then loads them again for every joint)."""
    return (
        matrix[r, 0, 0], matrix[r, 0, 1], matrix[r, 0, 2], matrix[r, 0, 3],
        matrix[r, 1, 0], matrix[r, 1, 1], matrix[r, 1, 2], matrix[r, 1, 3],
        matrix[r, 2, 0], matrix[r, 2, 1], matrix[r, 2, 2], matrix[r, 2, 3],
    )  # fmt: skip


def _to_output(m: tuple[float, ...], a: float, b: float, c: float) -> tuple[float, float, float]:
    """The point ``(a, b, c)`` of a sensor's space in the output frame (``m``: ``_row_matrix``).
    Every kernel that takes a joint into the output frame does it here: the same operations
    in the same order, so that the views fused and the centres tested are the same bits."""
    return (
        a * m[0] + b * m[1] + c * m[2] + m[3],
        a * m[4] + b * m[5] + c * m[6] + m[7],
        a * m[8] + b * m[9] + c * m[10] + m[11],
    )


def _gather_tracks(
    tab: TableArrays, rows: np.ndarray, trunk: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows of a track table in the output frame: ``(n + 1, 25, 3)`` positions (each row's
    ``matrix`` applied), confidences and ``(n + 1, 2)`` hands, the last row padding (NaN,
    confidence 0, hands unknown), and the ``(n, 3)`` body centres."""
    positions, confidence, matrix, hands, _ = tab
    n, n_joints = len(rows), positions.shape[1]
    pos = np.empty((n + 1, n_joints, 3))  # every row written once: the rows, then the padding
    conf = np.empty((n + 1, n_joints))
    out_hands = np.empty((n + 1, 2), dtype=np.int8)
    pos[n] = np.nan
    conf[n] = 0.0
    out_hands[n] = 0
    for i in range(n):
        r = rows[i]
        m = _row_matrix(matrix, r)
        for j in range(n_joints):
            pos[i, j, 0], pos[i, j, 1], pos[i, j, 2] = _to_output(
                m, positions[r, j, 0], positions[r, j, 1], positions[r, j, 2]
            )
            conf[i, j] = confidence[r, j]
        out_hands[i, 0], out_hands[i, 1] = hands[r, 0], hands[r, 1]
    return pos, conf, out_hands, _centres(pos[:n], conf[:n], trunk)


def _fresh_rows(rows: np.ndarray, state: np.ndarray, last_state: np.ndarray) -> tuple[np.ndarray, bool]:
    """The rows whose ``state`` is 1 (fresh), and whether the same rows were fresh in
    ``last_state``, the step before (then the last step's layout may stand)."""
    n = 0
    for i in range(len(rows)):
        n += state[i] == 1
    fresh = np.empty(n, dtype=rows.dtype)
    n = 0
    same = len(last_state) == len(rows)
    for i in range(len(rows)):
        if state[i] == 1:
            fresh[n] = rows[i]
            n += 1
        if same and (state[i] == 1) != (last_state[i] == 1):
            same = False
    return fresh, same


def _fuse_table(
    tab: TableArrays, fresh: np.ndarray, people: PeopleArrays, shape: Shape, limits: Limits
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The fresh rows of a track table fused per person (``_fuse_rows``), their hands voted
    (``_votes``) and the fused centres (``_centres``), read from the table as it is: the same
    as gathering them (``_gather_tracks``) first."""
    hands = tab[3]
    gather = people[1]
    trunk = shape[3]
    n_states = limits[2]
    n_people, slots = gather.shape
    n = len(fresh)
    seen_hands = np.zeros((n_people, slots, 2), dtype=np.int8)
    present = np.empty((n_people, slots), dtype=np.bool_)
    for p in range(n_people):
        for s in range(slots):
            r = gather[p, s]
            present[p, s] = r < n
            if r < n:
                seen_hands[p, s, 0], seen_hands[p, s, 1] = hands[fresh[r], 0], hands[fresh[r], 1]
    out_pos, out_conf = _fuse_rows(tab, fresh, people, shape, limits, seen_hands)
    return out_pos, out_conf, _votes(seen_hands, present, n_states), _centres(out_pos, out_conf, trunk)


def _table_centres(
    positions: np.ndarray, confidence: np.ndarray, matrix: np.ndarray, fresh: np.ndarray, trunk: np.ndarray
) -> np.ndarray:
    """The body centres (``skeleton.body_centres``: the mean of the reported trunk joints, else
    of all reported) of the table's ``fresh`` rows, each joint taken into the output frame as
    ``_gather_tracks`` does: only the joints it reads (the same operations, the same bits)."""
    n, n_joints = len(fresh), positions.shape[1]
    out = np.full((n, 3), np.nan)
    is_trunk = np.zeros(n_joints, dtype=np.bool_)
    for j in trunk:
        is_trunk[j] = True
    for i in range(n):
        r = fresh[i]
        m = _row_matrix(matrix, r)
        for only_trunk in (True, False):
            x0 = x1 = x2 = 0.0
            count = 0
            for j in range(n_joints):
                if only_trunk and not is_trunk[j]:
                    continue
                p0, p1, p2 = _to_output(m, positions[r, j, 0], positions[r, j, 1], positions[r, j, 2])
                if confidence[r, j] > 0 and math.isfinite(p0 + p1 + p2):
                    x0 += p0
                    x1 += p1
                    x2 += p2
                    count += 1
            if count:
                out[i, 0], out[i, 1], out[i, 2] = x0 / count, x1 / count, x2 / count
                break
    return out


def _step_fused(
    rows: np.ndarray,
    arrivals: Arrivals,
    tab: TableArrays,
    timing: Timing,
    last_state: np.ndarray,
    layout: LayoutArrays,
    people: PeopleArrays,
    gather_rows: bool,
    est: Estimates,
    instant_numbers: InstantNumbers,
    bring: bool,
    empty: Empties,
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The start of a step (``StepKernel.begin``) in one call: ``_note_rows``, the fresh rows'
    centres (``_table_centres``) and — when the same rows are fresh again and a layout is given
    — the steady-state test (``_steady``: 1 holds, 0 not, -1 not made); when it holds and the
    last step's ``people`` have a weight for every fresh row and the padding, their fusion
    (``_fuse_table``). Returns ``(state, centres, steady, positions, confidences, hands,
    centres)``: the last four the fused people's when fused, else the gathered rows'
    (``_gather_tracks``: positions, confidences, hands, and ``empty``'s centres) when
    ``gather_rows``, else ``empty``'s. One set of four for both: each array a call returns costs
    its boxing into a Python object (about 0.5 µs), and an array made here its allocation too,
    where one passed in goes back as it came. With ``bring``,
    first the rows brought to the step's instant (``_bring_forward`` of ``est``: the table's raw
    positions, est_flat, est_row and instant, the last being ``tab``'s positions; ``tab``'s
    weights the one-instant weights it writes): in the same
    call, as each call costs several µs once the step's other work has left the caches."""
    # the mirror check's and the hand vote's constants: compiled in, not unboxed at each call
    shape = (_LEFT, _RIGHT, _LIMB_GROUP, _TRUNK)
    limits = (_OUTLIER_M, _SWAP_GAIN_M, _N_STATES)
    if bring:
        _bring_forward(rows, (est[0], tab[1], arrivals[0]), est[1], est[2], est[3], tab[4], timing[0], instant_numbers)
    state = _note_rows(rows, arrivals, tab[1], timing)
    fresh, same = _fresh_rows(rows, state, last_state)
    n = len(fresh)
    trunk = shape[3]
    if same and len(layout[2]) == n and n > 0:
        centres = _table_centres(tab[0], tab[1], tab[2], fresh, trunk)
        steady = 1 if _steady(centres, layout, timing[3], timing[4]) else 0
        if steady == 1 and len(people[0]) == n + 1:
            f_pos, f_conf, f_hands, f_centres = _fuse_table(tab, fresh, people, shape, limits)
            return state, centres, steady, f_pos, f_conf, f_hands, f_centres
    else:
        steady = -1
        centres = _table_centres(tab[0], tab[1], tab[2], fresh, trunk)
    if gather_rows:
        pos, conf, out_hands, centres = _gather_tracks(tab, fresh, trunk)
        return state, centres, steady, pos, conf, out_hands, empty[3]
    return state, centres, steady, empty[0], empty[1], empty[2], empty[3]


def _steady(centres: np.ndarray, layout: LayoutArrays, sticky_m: float, match_m: float) -> bool:
    """``IdentityTracker._unchanged``'s test: every track's own person, ahead by ``sticky_m``,
    is within ``match_m`` and nearer than any other person (the centre each person has for the
    track's sensor: track ``source[sensor, person]``'s, or ``start`` where -1)."""
    start, source, sens, cols = layout
    d = np.empty(start.shape[0])
    for i in range(len(sens)):
        s = sens[i]
        for c in range(start.shape[0]):
            k = source[s, c]
            d[c] = _dist(centres, i, centres, k) if k >= 0 else _dist(centres, i, start, c)
        if not _nearest_own(d, cols[i], sticky_m, match_m):
            return False
    return True


def _nearest_own(d: np.ndarray, own: int, sticky_m: float, match_m: float) -> bool:
    """Whether, of the distances ``d`` to each person, person ``own``'s less ``sticky_m`` is
    within ``match_m`` and below every other (a NaN anywhere else: no, as numpy's min says)."""
    current, other = math.nan, math.inf
    for c in range(len(d)):
        if c == own:
            current = d[c] - sticky_m
        elif d[c] != d[c]:  # NaN: numpy's min is NaN, and no comparison with it holds
            return False
        elif d[c] < other:
            other = d[c]
    return current <= match_m and current < other


def _sensor_steady(
    centres: np.ndarray, rows: np.ndarray, pc: np.ndarray, own: np.ndarray, sticky_m: float, match_m: float
) -> bool:
    """``IdentityTracker._sensor_steady``: each of one sensor's tracks (``rows`` of
    ``centres``) has its own person (column ``own`` of ``pc``), ahead by ``sticky_m``, within
    ``match_m`` and nearer than any other; no two tracks have the same one. When so, the
    persons' rows of ``pc`` take their tracks' centres."""
    n = len(rows)
    for i in range(n):
        for k in range(i):
            if own[i] == own[k]:
                return False
    d = np.empty(pc.shape[0])
    for i in range(n):
        for c in range(pc.shape[0]):
            d[c] = _dist(centres, rows[i], pc, c)
        if not _nearest_own(d, own[i], sticky_m, match_m):
            return False
    for i in range(n):
        for d in range(3):
            pc[own[i], d] = centres[rows[i], d]
    return True


def _sensors_steady(
    centres: np.ndarray,
    order: np.ndarray,
    starts: np.ndarray,
    s0: int,
    own: np.ndarray,
    pc: np.ndarray,
    follow: np.ndarray,
    sticky_m: float,
    match_m: float,
) -> int:
    """``IdentityTracker._sensors_steady``: ``_sensor_steady`` of each sensor from ``s0`` on
    (tracks ``order[starts[s]:starts[s + 1]]``, persons ``own`` at the same places) up to the
    first that fails or has a track with no person (returned; ``len(starts) - 1``: none);
    ``follow[person]`` = the last track that kept it."""
    for s in range(s0, len(starts) - 1):
        a, b = starts[s], starts[s + 1]
        for k in range(a, b):
            if own[k] < 0:
                return s
        if not _sensor_steady(centres, order[a:b], pc, own[a:b], sticky_m, match_m):
            return s
        for k in range(a, b):
            follow[own[k]] = order[k]
    return len(starts) - 1


def _layout_source(sens: np.ndarray, cols: np.ndarray, n_sensors: int, n_persons: int) -> np.ndarray:
    """``IdentityTracker._source``: for each sensor row ``s`` (1-based; row 0 is "before any
    sensor") and person, the track of the last sensor up to ``s`` that sees the person, -1 when
    none does; ``[[-2]]`` when two tracks of one sensor are on one person."""
    track_of = np.full((n_sensors + 1, n_persons), -1, dtype=np.intp)
    for i in range(len(sens)):
        if track_of[sens[i] + 1, cols[i]] >= 0:
            return np.full((1, 1), -2, dtype=np.intp)
        track_of[sens[i] + 1, cols[i]] = i
    for s in range(1, n_sensors + 1):
        for c in range(n_persons):
            if track_of[s, c] < 0:
                track_of[s, c] = track_of[s - 1, c]
    return track_of


def _bring_forward(
    rows: np.ndarray,
    table: tuple[np.ndarray, np.ndarray, np.ndarray],
    state: np.ndarray,
    est_row: np.ndarray,
    instant: np.ndarray,
    instant_w: np.ndarray,
    now: float,
    numbers: InstantNumbers,
) -> None:
    """``kuatro.fusion.instant.bring_forward``, row by row: each joint's filter takes in its
    track's new frame (the same operations as the numpy form), then the row's view at ``now``.
    ``table``: a TrackTable's positions as ``(rows, 25 · 3)``, confidence and t; ``state``: its
    ``estimate`` as ``(rows, ESTIMATE · 25)`` (``est_flat``: component ``k`` of joint ``j`` at
    ``k · 25 + j``); ``est_row``: per row the capture time last taken in and the frame interval;
    ``instant`` ``(rows, 25 · 3)``; ``instant_w``: each joint's weight in the fusion, when weighted.

    The state is laid out component by component over the joints, at offsets Numba knows, so
    that LLVM runs both loops four joints at a time. The update computes every case's values
    and keeps its case's by ``_select``: three divisions a joint where branch by branch made one
    or two, yet 0.64× the time of that form on a recorded step of 8 sensors × 6 dancers. The
    default settings' view loop has no test in it (LLVM would mask its loads and stores, which
    AMD's CPUs run slowly)."""
    positions, confidence, t = table
    q, r0, gate2, reset_s, ahead_periods = numbers[0], numbers[1], numbers[2], numbers[3], numbers[4]
    min_conf, v0, adapt, r_min, filtered = numbers[5], numbers[6], numbers[7], numbers[8], numbers[9]
    settle, r_clip, weighted = numbers[10], numbers[11], numbers[12]
    q_0, q_1, q_2, q_3 = q * numbers[13], q * numbers[14], q * numbers[15], q * numbers[16]  # per joint group
    r_acc = numbers[17]
    use_x, use_acc, use_w = filtered != 0.0, r_acc > 0, weighted != 0.0
    N = N_JOINTS
    q_joint = np.empty(N)  # each joint's process noise, by its group
    for j in range(N):
        g = _JOINT_GROUP[j]
        q_joint[j] = q_0 if g == 0 else q_1 if g == 1 else q_2 if g == 2 else q_3
    for i in range(len(rows)):
        row = rows[i]
        t_new = t[row]
        if not t_new == est_row[row, 0]:  # a new frame (NaN: the row's first)
            dt = t_new - est_row[row, 0]
            if not dt > 0 or dt > reset_s:  # new, or after a gap (or a capture time that went back)
                dt = 0.0
            restart = dt == 0.0
            est_row[row, 0], est_row[row, 1] = t_new, dt
            dt3, dt2 = dt * dt * dt * THIRD, dt * dt * 0.5  # (the process noise's: times each joint's q)
            per_s = 1.0 / (dt if dt > 0 else 1.0)  # (one division per row, not three per joint)
            # Every case's values, then the case's kept, by selects (no branch: four joints at a
            # time). Three divisions a joint, of which the settling rate's and the restart's noise
            # are seldom kept; the branch-by-branch form made one or two but ran scalar.
            for j in range(N):
                qj = q_joint[j]
                q3, q2, q1 = qj * dt3, qj * dt2, qj * dt
                v_0, v_1, v_2 = state[row, j], state[row, N + j], state[row, 2 * N + j]
                p0, p1, p2 = state[row, 3 * N + j], state[row, 4 * N + j], state[row, 5 * N + j]
                r, miss, n_old = state[row, 6 * N + j], state[row, 7 * N + j], state[row, 8 * N + j]
                a_0, a_1, a_2 = state[row, 9 * N + j], state[row, 10 * N + j], state[row, 11 * N + j]
                z0, z1, z2 = positions[row, 3 * j], positions[row, 3 * j + 1], positions[row, 3 * j + 2]
                x0 = state[row, 12 * N + j] + v_0 * dt
                x1 = state[row, 13 * N + j] + v_1 * dt
                x2 = state[row, 14 * N + j] + v_2 * dt
                y0, y1, y2 = z0 - x0, z1 - x1, z2 - x2
                d2 = y0 * y0 + y1 * y1 + y2 * y2
                c = confidence[row, j]
                seen = (c >= min_conf) & (c > 0) & math.isfinite(z0 + z1 + z2)  # (NaN and inf propagate)
                prior = seen & (not restart) & math.isfinite(d2)
                inside = prior & (d2 <= gate2)
                coast = prior & (d2 > gate2) & (miss == 0.0)  # an outlier, once
                pp = p0 + dt * (2.0 * p1 + dt * p2) + q3
                pv = p1 + dt * p2 + q2
                vv = p2 + q1
                # taken in
                s = 1.0 / (pp + r)
                kp, kv = pp * s, pv * s
                w0, w1, w2 = v_0 + kv * y0, v_1 + kv * y1, v_2 + kv * y2
                n = n_old + 1.0
                settling = 1.0 / (n + settle)
                rate = _select((n + settle) * adapt < 1.0, settling, adapt)  # (while the estimate settles)
                r_adapted = r + rate * (min(max(d2 * THIRD - pp, r_min), r_clip * r) - r)
                r_in = _select(adapt > 0, r_adapted, r)
                # started over: from the frame, at rest
                cc = max(c, 0.25)
                r_start = r0 / (cc * cc)
                state[row, j] = _select(inside, w0, _select(coast, v_0, 0.0))
                state[row, N + j] = _select(inside, w1, _select(coast, v_1, 0.0))
                state[row, 2 * N + j] = _select(inside, w2, _select(coast, v_2, 0.0))
                # the velocity's change per second
                state[row, 9 * N + j] = _select(inside, (w0 - v_0) * per_s, _select(coast, a_0, 0.0))
                state[row, 10 * N + j] = _select(inside, (w1 - v_1) * per_s, _select(coast, a_1, 0.0))
                state[row, 11 * N + j] = _select(inside, (w2 - v_2) * per_s, _select(coast, a_2, 0.0))
                state[row, 3 * N + j] = _select(inside, (1.0 - kp) * pp, _select(coast, pp, r0))
                state[row, 4 * N + j] = _select(inside, (1.0 - kp) * pv, _select(coast, pv, 0.0))
                state[row, 5 * N + j] = _select(inside, vv - kv * pv, _select(coast, vv, v0))
                state[row, 6 * N + j] = _select(inside, r_in, _select(coast, r, r_start))
                state[row, 8 * N + j] = _select(inside, n, _select(coast, n_old, 0.0))
                state[row, 12 * N + j] = _select(inside, x0 + kp * y0, _select(coast, x0, z0))
                state[row, 13 * N + j] = _select(inside, x1 + kp * y1, _select(coast, x1, z1))
                state[row, 14 * N + j] = _select(inside, x2 + kp * y2, _select(coast, x2, z2))
                state[row, 7 * N + j] = _select(coast, 1.0, 0.0)
        # the view at ``now``: at most ahead_periods of its frame interval forward
        ahead = now - t_new
        if ahead < 0:
            ahead = 0.0
        limit = ahead_periods * est_row[row, 1]
        if ahead > limit:
            ahead = limit
        half_a2 = 0.5 * ahead * ahead  # (the acceleration's factor before each joint's share)
        if use_x and use_acc and use_w:  # the settings' defaults: a loop without a test in it
            for j in range(N):
                i0 = state[row, 12 * N + j] + state[row, j] * ahead
                i1 = state[row, 13 * N + j] + state[row, N + j] * ahead
                i2 = state[row, 14 * N + j] + state[row, 2 * N + j] * ahead
                f = half_a2 * (r_acc / (r_acc + state[row, 6 * N + j]))
                instant[row, 3 * j] = i0 + state[row, 9 * N + j] * f
                instant[row, 3 * j + 1] = i1 + state[row, 10 * N + j] * f
                instant[row, 3 * j + 2] = i2 + state[row, 11 * N + j] * f
                g = _JOINT_GROUP[j]
                qj = q_0 if g == 0 else q_1 if g == 1 else q_2 if g == 2 else q_3
                p0, p1, p2 = state[row, 3 * N + j], state[row, 4 * N + j], state[row, 5 * N + j]
                instant_w[row, j] = 1.0 / (p0 + ahead * (2.0 * p1 + ahead * p2) + qj * ahead * ahead * ahead * THIRD)
            continue
        for j in range(N):  # (a test in a loop: LLVM would mask its loads and stores, slow on some CPUs)
            if use_x:
                b0, b1, b2 = state[row, 12 * N + j], state[row, 13 * N + j], state[row, 14 * N + j]
            else:
                b0, b1, b2 = positions[row, 3 * j], positions[row, 3 * j + 1], positions[row, 3 * j + 2]
            i0 = b0 + state[row, j] * ahead
            i1 = b1 + state[row, N + j] * ahead
            i2 = b2 + state[row, 2 * N + j] * ahead
            if use_acc:  # clean joints: their acceleration too
                f = half_a2 * (r_acc / (r_acc + state[row, 6 * N + j]))
                i0 += state[row, 9 * N + j] * f
                i1 += state[row, 10 * N + j] * f
                i2 += state[row, 11 * N + j] * f
            instant[row, 3 * j], instant[row, 3 * j + 1], instant[row, 3 * j + 2] = i0, i1, i2
            if use_w:
                g = _JOINT_GROUP[j]
                qj = q_0 if g == 0 else q_1 if g == 1 else q_2 if g == 2 else q_3
                p0, p1, p2 = state[row, 3 * N + j], state[row, 4 * N + j], state[row, 5 * N + j]
                instant_w[row, j] = 1.0 / (p0 + ahead * (2.0 * p1 + ahead * p2) + qj * ahead * ahead * ahead * THIRD)


def _decode_blocks(words: np.ndarray, number_words: np.ndarray, out: np.ndarray) -> bool:
    """``decode_joint_blocks``: the joint blocks' words (big-endian, as they came) → their numbers
    in ``out`` ``(n, 25, 4)``; whether every number is finite and every confidence in [0, 1]."""
    n = out.shape[0]
    per = number_words.shape[0]
    block = words.shape[0] // n if n else 0
    swapped = np.empty(n * per, dtype=np.uint32)
    for k in range(n):
        base = k * block
        for f in range(per):
            w = words[base + number_words[f]]
            swapped[k * per + f] = ((w & 0xFF) << 24) | ((w & 0xFF00) << 8) | ((w >> 8) & 0xFF00) | (w >> 24)
    numbers = swapped.view(np.float32)
    flat = out.reshape(n * per)
    bad = False
    for i in range(n * per):
        v = np.float64(numbers[i])
        flat[i] = v
        bad |= not (v - v == 0.0)  # (NaN and the infinities)
    for i in range(3, n * per, 4):
        bad |= not (flat[i] >= 0.0 and flat[i] <= 1.0)
    return not bad


def _write_frames(
    rows: np.ndarray,
    index: np.ndarray,
    first: int,
    positions: np.ndarray,
    confidence: np.ndarray,
    times: np.ndarray,
    hands: np.ndarray,
    jump_s: float,
    table: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> bool:
    """``NumpyKernel.write_frames``, a ``FrameWrites`` as its arrays, on the table's positions,
    confidence, t, stamp and hands."""
    t_positions, t_confidence, t_t, t_stamp, t_hands = table
    for h in range(hands.shape[1]):  # (in order: a later state of a row's hand wins)
        t_hands[hands[0, h], hands[1, h]] = hands[2, h]
    n = rows.shape[0]
    if jump_s < np.inf:
        for k in range(n):
            ahead = times[1, k] - t_stamp[rows[k]]
            if not (ahead >= 0.0 and ahead <= jump_s):  # (NaN: not within)
                return False
    gather = index.shape[0] > 0
    for k in range(n):
        r = rows[k]
        i = index[k] if gather else first + k
        for j in range(positions.shape[1]):
            t_positions[r, j, 0] = positions[i, j, 0]
            t_positions[r, j, 1] = positions[i, j, 1]
            t_positions[r, j, 2] = positions[i, j, 2]
            t_confidence[r, j] = confidence[i, j]
        t_t[r] = times[0, k]
        t_stamp[r] = times[1, k]
    return True


if njit is not None:
    # inlined: a call that passes arrays costs reference counting, in loops run a thousand times
    _median = njit(cache=True, inline="always", error_model="numpy")(_median)
    _row_matrix = njit(cache=True, inline="always", error_model="numpy")(_row_matrix)
    _to_output = njit(cache=True, inline="always", error_model="numpy")(_to_output)
    _dist = njit(cache=True, inline="always", error_model="numpy")(_dist)
    _inf_nan = njit(cache=True, inline="always", error_model="numpy")(_inf_nan)
    _pick8 = njit(cache=True, inline="always", error_model="numpy")(_pick8)
    _median8 = njit(cache=True, inline="always", error_model="numpy")(_median8)
    _view_medians = njit(cache=True, inline="always", error_model="numpy")(_view_medians)
    _mirrored = njit(cache=True, inline="always", error_model="numpy")(_mirrored)
    _side_gains = njit(cache=True, inline="always", error_model="numpy")(_side_gains)
    _fresh_rows = njit(cache=True, inline="always", error_model="numpy")(_fresh_rows)
    _nearest_own = njit(cache=True, inline="always", error_model="numpy")(_nearest_own)
    _fuse_rows = njit(cache=True, error_model="numpy")(_fuse_rows)
    _centres = njit(cache=True, error_model="numpy")(_centres)
    _votes = njit(cache=True, error_model="numpy")(_votes)
    _note_rows = njit(cache=True, error_model="numpy")(_note_rows)
    _gather_tracks = njit(cache=True, error_model="numpy")(_gather_tracks)
    _fuse_table = njit(cache=True, error_model="numpy")(_fuse_table)
    _table_centres = njit(cache=True, error_model="numpy")(_table_centres)
    _step_fused = njit(cache=True, error_model="numpy")(_step_fused)
    _steady = njit(cache=True, error_model="numpy")(_steady)
    _sensor_steady = njit(cache=True, error_model="numpy")(_sensor_steady)
    _sensors_steady = njit(cache=True, error_model="numpy")(_sensors_steady)
    _layout_source = njit(cache=True, error_model="numpy")(_layout_source)
    _bring_forward = njit(cache=True, error_model="numpy")(_bring_forward)
    _decode_blocks = njit(cache=True, error_model="numpy")(_decode_blocks)
    _write_frames = njit(cache=True, error_model="numpy")(_write_frames)

_SHAPE: Shape = (LEFT.astype(np.int64), RIGHT.astype(np.int64), LIMB_GROUP.astype(np.int64), TRUNK.astype(np.int64))
_LIMITS: Limits = (OUTLIER_M, SWAP_GAIN_M, len(HandState))
# the same as globals, which the compiled step takes in as constants (each argument of a call
# into Numba is unboxed at every call: a tuple of four arrays about 0.7 µs)
_LEFT, _RIGHT, _LIMB_GROUP, _TRUNK = _SHAPE
_OUTLIER_M, _SWAP_GAIN_M, _N_STATES = _LIMITS
_MIRROR = np.arange(N_JOINTS)  # each joint's other side (a trunk joint's: itself)
_MIRROR[_LEFT], _MIRROR[_RIGHT] = _RIGHT, _LEFT
_JOINT_GROUP = JOINT_GROUP.copy()  # (a global array: Numba compiles it in as a constant)
THIRD = 1.0 / 3.0  # (a product is cheaper than a division, in the compiled loop and the same in numpy)
_NO_STATE = np.zeros(0, dtype=np.int8)
_NO_INSTANT = np.array(InstantSettings().numbers())  # (not used: the types the compiled step takes)
_NO_LAYOUT = SteadyLayout(
    np.zeros((0, 3)), np.zeros((1, 0), dtype=np.intp), np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
)
_NO_PEOPLE = People(np.zeros(0), np.zeros((0, 1), dtype=np.intp), np.zeros(0, dtype=np.intp), np.zeros((0, 25, 3)))
# what a step returns for the arrays it did not make (empty: nothing to write into; writeable, as
# the arrays it makes are: Numba types a read-only array apart)
_EMPTY: Empties = (
    np.zeros((0, N_JOINTS, 3)),
    np.zeros((0, N_JOINTS)),
    np.zeros((0, 2), dtype=np.int8),
    np.zeros((0, 3)),
)
_warm = False


def _arrays(table: TrackTable) -> TableArrays:
    return table.view_positions, table.confidence, table.matrix, table.hands, table.instant_w


def _flat(joints: np.ndarray) -> np.ndarray:
    """``(rows, 25, 3)`` as ``(rows, 75)``, the same memory (the one-instant loops' offsets)."""
    return joints.reshape(len(joints), -1)


def _people(people: People) -> PeopleArrays:
    return people.weight, people.gather, people.views, people.previous


def _layout(layout: SteadyLayout) -> LayoutArrays:
    return layout.start, layout.source, layout.sens, layout.cols


class CompiledKernel:
    """The step compiled (see the module docstring): ``StepKernel`` with ``NumpyKernel``'s results.
    Building one loads (or, the first time after an install or a change, compiles) the kernels."""

    compiled = True

    def __init__(self) -> None:
        if njit is None:
            raise RuntimeError("the compiled fusion needs Numba (pip install kuatro[fast])")
        # the table's arrays as the step takes them, in their tuples: built again only when the
        # table's arrays are new (it grew) or it fuses other positions (``view_positions``)
        self._table_args: tuple[np.ndarray, np.ndarray, Arrivals, TableArrays, Estimates] | None = None
        self._kept_numbers: tuple[tuple[float, ...], np.ndarray] | None = None
        warm_up()

    def _numbers(self, numbers: tuple[float, ...] | None) -> np.ndarray:
        """``InstantSettings.numbers()`` as the compiled step takes them: an array, kept while
        the step gets the same tuple (a core's, every step)."""
        if numbers is None:
            return _NO_INSTANT
        kept = self._kept_numbers
        if kept is None or kept[0] is not numbers:
            kept = self._kept_numbers = (numbers, np.array(numbers, dtype=np.float64))
        return kept[1]

    def bring_forward(self, table: TrackTable, rows: np.ndarray, now: float, numbers: tuple[float, ...]) -> None:
        raw = (_flat(table.positions), table.confidence, table.t)
        numbers = self._numbers(numbers)  # type: ignore[assignment]
        _bring_forward(
            rows, raw, table.est_flat, table.est_row, _flat(table.instant), table.instant_w, float(now), numbers
        )  # type: ignore[arg-type]

    @staticmethod
    def decode_joints(raw: bytes, n: int) -> tuple[np.ndarray, bool]:
        if not _LITTLE_ENDIAN:  # (``_decode_blocks`` swaps the bytes of a little-endian machine's words)
            return decode_joint_blocks(raw, n)
        out = np.empty((n, N_JOINTS, 4))
        return out, _decode_blocks(np.frombuffer(raw, dtype=np.uint32), NUMBER_WORDS, out)

    @staticmethod
    def write_frames(table: TrackTable, writes: FrameWrites, jump_s: float) -> bool:
        w = writes
        arrays = (table.positions, table.confidence, table.t, table.stamp, table.hands)
        return _write_frames(
            w.rows, w.index, w.first, w.positions, w.confidence, w.times, w.hands, float(jump_s), arrays
        )

    def begin(self, table: TrackTable, rows: np.ndarray, step: StepInput) -> StepStart:
        last_state, layout = step.last_state, step.layout
        if last_state is None or layout is None:
            last_state, layout = _NO_STATE, _NO_LAYOUT
        people = _NO_PEOPLE if step.people is None else step.people
        timing = (float(step.now), float(step.stale_s), float(step.expire_s), float(step.sticky_m), float(step.match_m))
        args, view = self._table_args, table.view_positions
        if args is None or args[0] is not view or args[1] is not table.positions:
            est = (_flat(table.positions), table.est_flat, table.est_row, _flat(table.instant))
            args = self._table_args = (
                view,
                table.positions,
                (table.t, table.seen_t, table.arrived),
                _arrays(table),
                est,
            )
        state, centres, steady, a_pos, a_conf, a_hands, a_centres = _step_fused(
            rows,
            args[2],
            args[3],
            timing,
            last_state,
            _layout(layout),
            _people(people),
            step.gather_views,
            args[4],
            self._numbers(step.instant),
            step.instant is not None,
            _EMPTY,
        )
        # the kernel fuses exactly when steady with a weight for every fresh row and the padding
        # (the four arrays after steady: the fused people's, or else the gathered rows')
        fused = (
            Fused(a_pos, a_conf, a_hands, a_centres) if steady == 1 and len(people.weight) == len(centres) + 1 else None
        )
        views = Views(a_pos, a_conf, a_hands) if step.gather_views and fused is None else None
        return StepStart(state, centres, steady, views, fused)

    def fuse(self, table: TrackTable, fresh: np.ndarray, people: People, views: Views | None) -> Fused:
        return Fused(*_fuse_table(_arrays(table), fresh, _people(people), _SHAPE, _LIMITS))

    def steady(self, centres: np.ndarray, layout: SteadyLayout, sticky_m: float, match_m: float) -> bool:
        return _steady(centres, _layout(layout), sticky_m, match_m)

    def sensors_steady(
        self,
        centres: np.ndarray,
        order: np.ndarray,
        starts: np.ndarray,
        s0: int,
        own: np.ndarray,
        pc: np.ndarray,
        follow: np.ndarray,
        sticky_m: float,
        match_m: float,
    ) -> int:
        return _sensors_steady(centres, order, starts, s0, own, pc, follow, sticky_m, match_m)

    def layout_source(self, sens: np.ndarray, cols: np.ndarray, n_sensors: int, n_persons: int) -> np.ndarray | None:
        source = _layout_source(sens, cols, n_sensors, n_persons)
        return None if source[0, 0] == -2 else source


def make_kernel(compiled: bool = True) -> StepKernel:
    """The compiled kernel when ``compiled`` and Numba is installed, else the numpy one."""
    return CompiledKernel() if compiled and AVAILABLE else NumpyKernel()


def cache_is_cold() -> bool:
    """Whether Numba's on-disk cache (``__pycache__`` beside this module, or ``NUMBA_CACHE_DIR``)
    lacks a current entry for a kernel: the first start after an install or an upgrade, when
    building a core compiles for tens of seconds. An index that does not match the source (a
    changed file) counts as missing, as Numba itself treats it. False when it cannot tell."""
    if njit is None:
        return False
    try:
        for kernel in (
            _step_fused,
            _steady,
            _sensors_steady,
            _fuse_table,
            _layout_source,
            _bring_forward,
            _decode_blocks,
            _write_frames,
        ):
            if not kernel._cache._cache_file._load_index():  # {} when missing or stale
                return True
    except Exception:  # Numba's cache internals moved: say nothing rather than fail the start
        return False
    return False


def warm_up() -> None:
    """Load (or, the first time after an install or a change, compile) the kernels now, once per
    process: when a core is built, not in the first step of a show, where it would stall the
    output for a fraction of a second (or seconds, when compiling). A compile is logged before
    it starts: the server's port is not open yet, and a builder must not see a silent hang."""
    global _warm
    if _warm or njit is None:
        return
    _warm = True
    if cache_is_cold():
        log.warning("compiling the fusion kernel (first start after install, about 30 s)")
    kernel = CompiledKernel()
    # every entry point, with the track table's types (kuatro.fusion.tracks)
    table = TrackTable(2)
    table.add(("warm", 0), np.eye(4))
    table.positions[0], table.confidence[0], table.t[0] = 0.0, 1.0, 0.0
    rows = np.zeros(1, dtype=np.intp)
    layout = SteadyLayout(np.zeros((1, 3)), np.array([[-1], [0]], dtype=np.intp), rows, rows)
    people = People(np.ones(2), np.zeros((1, 1), dtype=np.intp), np.ones(1, dtype=np.intp), np.full((1, 25, 3), np.nan))
    step = StepInput(0.0, 0.25, 5.0, 0.3, 0.6)
    kernel.bring_forward(table, rows, 0.0, InstantSettings().numbers())
    kernel.begin(table, rows, step)
    table.brought_forward = True
    kernel.begin(table, rows, StepInput(0.0, 0.25, 5.0, 0.3, 0.6, instant=InstantSettings().numbers()))
    kernel.begin(table, rows, StepInput(0.0, 0.25, 5.0, 0.3, 0.6, np.ones(1, dtype=np.int8), layout, people, True))
    kernel.fuse(table, rows, people, None)
    centres = np.zeros((1, 3))
    kernel.steady(centres, layout, 0.3, 0.6)
    kernel.sensors_steady(centres, rows, np.zeros(2, dtype=np.intp), 0, rows, centres.copy(), rows.copy(), 0.3, 0.6)
    kernel.layout_source(rows, rows, 1, 1)
    # the intake's: the server's batches (views of its decoded numbers) and in-process ones
    values, _ = kernel.decode_joints(JOINT_BLOCK, 1)
    times, hands = np.zeros((2, 1)), np.zeros((3, 1), dtype=np.intp)
    for positions, confidence in ((values[:, :, :3], values[:, :, 3]), (np.zeros((1, 25, 3)), np.zeros((1, 25)))):
        kernel.write_frames(
            table, FrameWrites(rows, np.zeros(0, dtype=np.intp), 0, positions, confidence, times, hands), 60.0
        )


__all__ = ["AVAILABLE", "CompiledKernel", "cache_is_cold", "make_kernel", "warm_up"]
