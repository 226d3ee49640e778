"""Fusing the views that several sensors have of each person into one skeleton.

Per joint: a confidence-weighted average of the sensors that report it, leaving out the ones
that disagree grossly with the others (an outlier limb, a left/right swap, a drifted sensor).
Vectorised over people, sensors and joints at once: the core hands over one padded
``(people, views, 25, 3)`` array per step (issue 10: a loop over people cost 3 ms at 8 sensors ×
6 users). A padding slot is NaN with confidence 0 and changes nothing.
"""

from __future__ import annotations

import numpy as np

from kuatro.skeleton import JOINT_INDEX, HandState

# Sensors that see a person from behind often report the skeleton mirrored: left and right
# limbs swapped, at full confidence. Arms and legs are checked as groups: LEFT[i] and RIGHT[i]
# are one pair of joints, of group LIMB_GROUP[i].
_LIMBS = {
    "arms": ("Shoulder", "Elbow", "Wrist", "Hand", "HandTip", "Thumb"),
    "legs": ("Hip", "Knee", "Ankle", "Foot"),
}
LEFT = np.array([JOINT_INDEX[j + "Left"] for group in _LIMBS.values() for j in group])
RIGHT = np.array([JOINT_INDEX[j + "Right"] for group in _LIMBS.values() for j in group])
_SIDES = np.concatenate([LEFT, RIGHT])
_SWAPPED = np.concatenate([RIGHT, LEFT])
_GROUP_START = np.cumsum([0] + [len(g) for g in _LIMBS.values()])[:-1]  # of each group in LEFT
_GROUP_SIZE = np.array([len(g) for g in _LIMBS.values()])
LIMB_GROUP = np.repeat(np.arange(len(_LIMBS)), _GROUP_SIZE)  # the limb group of each entry of LEFT and RIGHT
SWAP_GAIN_M = 0.10  # mean distance per joint that a swap must save before it is believed
ARMS = list(_LIMBS).index("arms")  # the limb group whose swap swaps the hands' states too

_ONES3 = np.ones(3)

OUTLIER_M = 0.15  # beyond this from the sensors' consensus a view fades out (gone at 2x)


def fuse_many(
    positions: np.ndarray,
    confidence: np.ndarray,
    sensor_weight: np.ndarray | None = None,
    *,
    outlier_m: float = OUTLIER_M,
    previous: np.ndarray | None = None,
    joint_weight: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fuse the views of ``p`` people at once.

    :param positions: ``(p, k, 25, 3)`` in the common frame, NaN where a sensor does not report
        (and in padding slots).
    :param confidence: ``(p, k, 25)`` in [0, 1] (0 in padding slots).
    :param sensor_weight: ``(p, k)`` multiplies the confidences (live re-calibration weights a
        suspect sensor down); ones by default.
    :param previous: ``(p, 25, 3)`` the last fused skeletons (NaN for someone new), which break
        a two-sensor disagreement of equal confidence in favour of continuity.
    :param joint_weight: ``(p, k, 25)`` > 0 where valid: multiplies each kept view's weight in
        the average only (not in the choice of the consensus or of the views kept): one instant's
        inverse predicted variances (``kuatro.fusion.instant``); ones by default.
    :returns: ``(p, 25, 3)`` positions (NaN where no sensor reports) and ``(p, 25)`` confidences
        (the best confidence among the sensors kept).
    """
    # (Masks are applied by boolean assignment, not broadcast against the xyz axis: numpy is
    # several times slower at that, and this runs every frame.)
    w = confidence if sensor_weight is None else confidence * sensor_weight[..., None]
    valid = (w > 0) & _finite(positions)  # (p, k, 25)
    invalid = ~valid
    w = np.where(valid, w, 0.0)
    filled = positions.copy()
    filled[invalid] = 0.0
    masked = filled.copy()
    masked[invalid] = np.nan
    n_valid = valid.sum(axis=1)  # (p, 25)
    consensus = _nan_median(masked, n_valid)  # (p, 25, 3): robust for k >= 3
    # With two views the median is their midpoint, which cannot tell who is wrong: when they
    # disagree, keep the more confident one, or the one nearer the previous fused position.
    two = n_valid == 2
    if two.any():
        score = w
        if previous is not None:
            dist_prev = _norm(masked - previous[:, None])
            score = w - 1e-3 * np.where(np.isnan(dist_prev), 1e3 * np.sqrt(3), dist_prev)  # ties only
        best = np.argmax(np.where(valid, score, -np.inf), axis=1)  # (p, 25)
        pp, jj = np.nonzero(two)
        consensus[pp, jj] = positions[pp, best[pp, jj], jj]
    dist = _norm(masked - consensus[:, None])  # NaN where not valid
    # A view counts fully up to ``outlier_m`` from the consensus and fades out by twice that:
    # a hard cut would make the fused joint jump whenever a disagreement crossed it.
    fade = np.minimum(np.maximum((2 * outlier_m - dist) / outlier_m, 0.0), 1.0)
    keep = fade > 0  # False where NaN, i.e. not valid
    # A joint whose views all disagree with the consensus keeps the best-weighted view.
    lost = (n_valid > 0) & ~keep.any(axis=1)
    if lost.any():
        best = np.argmax(w, axis=1)
        pp, jj = np.nonzero(lost)
        keep[pp, best[pp, jj], jj] = True
        fade[pp, best[pp, jj], jj] = 1.0
    wk = np.where(keep, w * fade, 0.0)
    if joint_weight is not None:
        wk *= joint_weight
    total = wk.sum(axis=1)
    reported = total > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        fused = np.einsum("pkj,pkjd->pjd", wk, filled) / total[..., None]
    fused[~reported] = np.nan
    conf = np.where(keep, confidence, 0.0).max(axis=1)
    return fused, np.where(reported, conf, 0.0)


def _finite(positions: np.ndarray) -> np.ndarray:
    """``(..., 3)`` → ``(...)``: all three coordinates finite (NaN and inf propagate in the sum)."""
    return np.isfinite(positions @ _ONES3)  # a matrix product: faster than reducing over xyz


def _norm(d: np.ndarray) -> np.ndarray:
    """``(..., 3)`` → ``(...)`` lengths (NaN propagates)."""
    return np.sqrt(np.einsum("...d,...d->...", d, d))


def fuse(
    positions: np.ndarray,
    confidence: np.ndarray,
    sensor_weight: np.ndarray | None = None,
    *,
    outlier_m: float = OUTLIER_M,
    previous: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``fuse_many`` for one person: ``(k, 25, 3)`` views, ``(k, 25)`` confidences, ``(k,)``
    weights, ``(25, 3)`` previous → ``(25, 3)`` positions and ``(25,)`` confidences."""
    fused, conf = fuse_many(
        positions[None],
        confidence[None],
        None if sensor_weight is None else np.asarray(sensor_weight)[None],
        outlier_m=outlier_m,
        previous=None if previous is None else previous[None],
    )
    return fused[0], conf[0]


def _mirror_gain(views: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per limb group, how much nearer each view's limbs come to ``reference`` (``(p, k, 25,
    3)`` or broadcastable to it) when its left and right sides are swapped: ``(p, k, groups)``
    metres, NaN where nothing can be compared."""
    limbs = views[..., _SIDES, :]  # left limbs, then right limbs
    kept = limbs - reference[..., _SIDES, :]
    swapped = limbs - reference[..., _SWAPPED, :]
    gain = _norm(kept) - _norm(swapped)
    gain = gain[..., : len(LEFT)] + gain[..., len(LEFT) :]  # (p, k, limb joints)
    seen = ~np.isnan(gain)
    sums = np.add.reduceat(np.where(seen, gain, 0.0), _GROUP_START, axis=-1)
    counts = np.add.reduceat(seen, _GROUP_START, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return sums / counts  # a limb no view reports: NaN


def unswap_many(positions: np.ndarray, views: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """``positions`` ``(p, k, 25, 3)`` with mirrored limbs put back (``mirror_flips``, then
    ``swap_sides``); person ``i`` has its ``views[i]`` views in the first slots, NaN padding after
    them. Returns a new array when anything changed."""
    flip = mirror_flips(positions, views, previous)
    return positions if flip is None else swap_sides(positions, flip)


def mirror_flips(positions: np.ndarray, views: np.ndarray, previous: np.ndarray | None) -> np.ndarray | None:
    """Which views of ``positions`` ``(p, k, 25, 3)`` are mirrored: ``(p, k, groups)``, True where
    a view's arms (or legs) are to be swapped back; None when none is. Person ``i`` has its
    ``views[i]`` views in the first slots, NaN padding after them.

    A view whose left and right arms (or legs) are each much nearer the other side of what the
    *other views* report (the other view, or the median of three or more) is swapped back.
    Only two views that mirror each other fall back on the ``previous`` fused skeleton (``(p,
    25, 3)``, NaN for someone new) to tell which one is mirrored. A lone view is left as it is:
    judged against the fused past, one wrong frame would lock the mirror in (measured on the
    simulator: kicks and still legs were flipped)."""
    p, k = positions.shape[:2]
    if k < 2:
        return None
    views = np.asarray(views)
    pair = views == 2
    if k == 2:
        others = positions[:, ::-1]
    else:
        # the median of all views: one mirrored view among three or more cannot move it much;
        # two views are judged against each other
        others = _nan_median(positions, _finite(positions).sum(axis=1))[:, None]
        if pair.any():
            others = np.repeat(others, k, axis=1)
            others[pair] = positions[pair][:, np.r_[1, 0, 2:k]]
    gains = _mirror_gain(positions, others)  # (p, k, groups)
    flip = (gains > 2 * SWAP_GAIN_M) & (views >= 2)[:, None, None]
    # two views that mirror each other: the one mirrored against the past is wrong
    both = pair[:, None] & flip[:, 0] & flip[:, 1]  # (p, groups)
    if both.any():
        flip[:, :2] &= ~both[:, None]
        if previous is not None:
            prev_gains = _mirror_gain(positions[:, :2], previous[:, None])  # (p, 2, groups)
            judged = both & np.isfinite(prev_gains).all(axis=1)
            wrong = (prev_gains == prev_gains.max(axis=1, keepdims=True)) & (prev_gains > 2 * SWAP_GAIN_M)
            flip[:, :2] |= judged[:, None] & wrong
    return flip if flip.any() else None


def swap_sides(values: np.ndarray, flip: np.ndarray) -> np.ndarray:
    """A copy of ``values`` ``(p, k, 25, ...)`` (positions, confidences, weights: anything per
    joint) with the left and right joints of each limb group ``flip`` ``(p, k, groups)`` marks
    exchanged: what a mirrored view reported of a joint goes with it (the simulator's sensors,
    like a Kinect seeing a back, report each joint's confidence with its position)."""
    swap = np.repeat(flip, _GROUP_SIZE, axis=2).reshape(flip.shape[:2] + (len(LEFT),) + (1,) * (values.ndim - 3))
    out = values.copy()
    left, right = values[:, :, LEFT], values[:, :, RIGHT]
    out[:, :, LEFT] = np.where(swap, right, left)
    out[:, :, RIGHT] = np.where(swap, left, right)
    return out


def swap_hands(states: np.ndarray, flip: np.ndarray) -> np.ndarray:
    """A copy of the views' hand states ``(p, k, 2)`` with left and right exchanged where
    ``flip`` ``(p, k, groups)`` puts a view's arms back: a sensor that sees a back reports the
    left hand's state as the right's."""
    return np.where(flip[:, :, ARMS, None], states[:, :, ::-1], states)


def unswap(positions: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """``unswap_many`` for one person's ``(k, 25, 3)`` views and ``(25, 3)`` past."""
    out = unswap_many(positions[None], np.array([positions.shape[0]]), None if previous is None else previous[None])
    return out[0]


def _nan_median(masked: np.ndarray, n_valid: np.ndarray) -> np.ndarray:
    """``(p, m, n, 3)`` → ``(p, n, 3)``: per row, per axis, the median over the views (axis 1)
    ignoring NaN (NaN where nothing is valid; a row is valid or NaN as a whole). Sorting puts
    NaN last, so the median sits at ``(n-1)//2`` and ``n//2``: much cheaper than
    ``np.nanmedian``, which goes through masked arrays (and the stable sort of a few values
    is twice as fast as the default one)."""
    ordered = np.sort(masked, axis=1, kind="stable")
    person = np.arange(masked.shape[0])[:, None, None]
    joint = np.arange(masked.shape[2])[None, :, None]
    axis = np.arange(masked.shape[3])[None, None, :]
    lo = np.maximum((n_valid - 1) // 2, 0)[..., None]
    hi = np.maximum(n_valid // 2, 0)[..., None]
    median = 0.5 * (ordered[person, lo, joint, axis] + ordered[person, hi, joint, axis])
    median[n_valid == 0] = np.nan
    return median


def vote_hands_many(states: np.ndarray, present: np.ndarray | None = None) -> np.ndarray:
    """Hand state per person and hand from ``(p, k, 2)`` views (``present``: ``(p, k)``, False
    in padding slots): the state most views report, ties to the higher state (SPEC.md §1).
    ``unknown`` views do not vote unless no view knows. → ``(p, 2)``."""
    votes = states[..., None] == np.arange(1, len(HandState))  # (p, k, 2, known states)
    if present is not None:
        votes &= present[:, :, None, None]
    counts = votes.sum(axis=1)  # (p, 2, known states)
    # argmax over reversed counts picks the highest state among the tied maxima
    best = len(HandState) - 1 - np.argmax(counts[..., ::-1], axis=-1)
    return np.where(counts.any(axis=-1), best, HandState.UNKNOWN).astype(np.int8)


def vote_hands(states: np.ndarray) -> np.ndarray:
    """``vote_hands_many`` for one person's ``(k, 2)`` views → ``(2,)``."""
    return vote_hands_many(np.asarray(states)[None])[0]
