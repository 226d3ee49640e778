"""Robust fits: RANSAC over whole skeletons, then trimmed refits, so that inferred limbs,
left/right swaps and the occasional wrongly paired body don't pull the transform."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kuatro.calibration.base import rows_where, unique_ints
from kuatro.calibration.rigid import fit_model, residuals
from kuatro.calibration.subsets import fit_rigid_groups, residuals_many

SCORE_PAIRS = 2000  # pairs each RANSAC hypothesis is scored on


@dataclass(frozen=True)
class RobustFit:
    """A transform, the pairs it kept (``inliers`` mask), the last threshold used (m) and the
    pairs the trimmed refits started from (``start``: RANSAC's inliers, or every weighted pair)."""

    matrix: np.ndarray
    inliers: np.ndarray
    threshold_m: float
    start: np.ndarray | None = None


def robust_fit(
    source: np.ndarray,
    target: np.ndarray,
    weight: np.ndarray,
    *,
    model: str = "rigid",
    body: np.ndarray | None = None,
    ransac: int = 48,
    refits: int = 6,
    k: float = 3.0,
    floor_m: float = 0.06,
    max_strain: float = 0.1,
    seed: int = 0,
    start: np.ndarray | None = None,
) -> RobustFit:
    """Fit ``model`` robustly.

    1. RANSAC (``ransac`` hypotheses, seeded): each fits one skeleton pair (``body``) with the
       rigid model and scores the weight of the pairs within 10 cm; the best one seeds step 2.
       Skipped when ``ransac`` is 0 or there is a single body, or given as ``start`` (the
       ``start`` of an earlier fit of the same pairs with the same RANSAC arguments: RANSAC
       fits rigid skeletons whatever the model, so it would find the same).
    2. Trimmed refits: fit the kept pairs, keep those whose residual is under
       ``max(floor_m, k · median residual)``, refit; stop when the kept set no longer changes.
       For Gaussian noise in 3-D the median distance is ≈1.54 σ, so ``k = 3`` keeps ≈4.6 σ.
    """
    n = len(source)
    weighted = weight > 0
    every = bool(weighted.all())  # (pairs from pairing all have weight: no mask to apply)
    keep = weighted
    if start is not None:
        keep = start & weighted
    elif body is not None and ransac > 0:
        bodies = unique_ints(body if every else body[keep])
        if len(bodies) > 1:
            keep = _ransac_bodies(source, target, weight, body, bodies, ransac, seed) & weighted
    first = keep
    threshold = np.inf
    matrix = fit_model(model, *(rows_where(a, keep) for a in (source, target, weight)), max_strain=max_strain)
    for _ in range(refits):
        d = residuals(matrix, source, target)
        threshold = max(floor_m, k * float(np.median(d if every else d[weighted])))
        new_keep = d <= threshold
        if not every:
            new_keep &= weighted
        if new_keep.sum() < max(12, n // 10):  # too few left: trimming has gone wrong; stop
            break
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
        matrix = fit_model(model, *(rows_where(a, keep) for a in (source, target, weight)), max_strain=max_strain)
    return RobustFit(matrix=matrix, inliers=keep, threshold_m=float(threshold), start=first)


def _ransac_bodies(
    source: np.ndarray,
    target: np.ndarray,
    weight: np.ndarray,
    body: np.ndarray,
    bodies: np.ndarray,
    tries: int,
    seed: int,
    *,
    score_pairs: int = SCORE_PAIRS,
) -> np.ndarray:
    """The inliers (within 10 cm) of the best of ``tries`` one-skeleton hypotheses. Each is
    scored on an evenly spread subsample of ``score_pairs`` pairs (issue 10: scoring every pair
    of a 30 s take for every hypothesis took most of the fit; the winner is clear either way),
    and the winner's inliers are then found among all pairs."""
    rng = np.random.default_rng(seed)
    picks = rng.choice(bodies, size=min(tries, len(bodies)), replace=False)
    # the picked skeleton pairs' rows, grouped by skeleton pair, each group in row order
    # (sorting only those rows, not every body number: issue 10)
    rows = np.flatnonzero(np.isin(body, picks, kind="table"))
    order = rows[np.argsort(body[rows], kind="stable")]
    starts = np.searchsorted(body[order], picks)
    ends = np.searchsorted(body[order], picks, side="right")
    sample = np.linspace(0, len(source) - 1, min(score_pairs, len(source))).round().astype(np.intp)
    s_src, s_dst, s_w = source[sample], target[sample], weight[sample]
    runs = [order[lo:hi] for lo, hi in zip(starts, ends)]
    runs = [idx[weight[idx] > 0] for idx in runs]
    runs = [idx for idx in runs if len(idx) >= 6]
    if not runs:
        return weight > 0
    # Every hypothesis fitted and scored in one batch (subsets.fit_rigid_groups).
    idx = np.concatenate(runs)
    matrices = fit_rigid_groups(source[idx], target[idx], weight[idx], np.array([len(r) for r in runs]))
    scores = (residuals_many(matrices, s_src, s_dst) < 0.10) @ s_w
    best = matrices[int(np.argmax(scores))]  # the first of equal scores
    return residuals(best, source, target) < 0.10
