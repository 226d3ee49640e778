"""Model choice by validation (the issue: "choose per sensor by the residual on held-out time
spans and regions of the space, not in sample").

Skeleton pairs are split into contiguous time spans and into regions along the main axis of
where the person stood; each candidate model is fitted without a span (or region) and scored on
it. An affine fit that merely follows noise in one spot loses on the region folds, where it
must extrapolate.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from kuatro.calibration.base import PointPairs, rows_where, unique_ints
from kuatro.calibration.metrics import subset, tracked_in_both
from kuatro.calibration.rigid import residuals

Fitter = Callable[[PointPairs], np.ndarray]


@dataclass(frozen=True)
class HeldOut:
    """Residuals of one model, metres: in sample, on held-out time spans and regions."""

    model: str
    in_sample_rms_m: float
    time_rms_m: float
    region_rms_m: float
    median_m: float  # held-out median over both kinds of fold

    @property
    def score_m(self) -> float:
        """What the choice minimises: the RMS over every held-out residual of both kinds."""
        return float(np.sqrt((self.time_rms_m**2 + self.region_rms_m**2) / 2.0))

    def as_dict(self) -> dict[str, float]:
        return {
            "in_sample_rms_m": round(self.in_sample_rms_m, 6),
            "held_out_rms_m": round(self.score_m, 6),
            "time_rms_m": round(self.time_rms_m, 6),
            "region_rms_m": round(self.region_rms_m, 6),
            "held_out_median_m": round(self.median_m, 6),
        }


def folds(pairs: PointPairs, *, time_folds: int = 5, region_folds: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Fold numbers per pair: ``(by time span, by region)``. Whole skeleton pairs stay together."""
    bodies, inv = unique_ints(pairs.body, return_inverse=True)
    counts = np.bincount(inv)
    t_body = np.bincount(inv, weights=pairs.t) / counts
    centre = np.stack([np.bincount(inv, weights=pairs.target[:, k]) / counts for k in range(3)], axis=1)
    by_time = _quantile_bins(t_body, time_folds)
    # Regions along the principal axis of where the bodies were (in the target's frame).
    c = centre - centre.mean(axis=0)
    axis = np.linalg.svd(c, full_matrices=False)[2][0] if len(c) > 1 else np.array([1.0, 0.0, 0.0])
    by_region = _quantile_bins(c @ axis, region_folds)
    return by_time[inv], by_region[inv]


def _quantile_bins(x: np.ndarray, k: int) -> np.ndarray:
    ranks = np.argsort(np.argsort(x, kind="stable"), kind="stable")
    return np.minimum(ranks * k // max(len(x), 1), k - 1)


class RowsFitter(Protocol):
    """A fitter that fits many subsets of one set of pairs at once (``subsets.robust_fit_rows``):
    ``fit_rows(pairs, rows (F, n) bool) → (F, 4, 4)``, row ``f`` the fit of the pairs where
    ``rows[f]``. The folds keep whole skeleton pairs together."""

    def fit_rows(self, pairs: PointPairs, rows: np.ndarray) -> np.ndarray: ...


def _fit_rows(fit: Fitter | RowsFitter, pairs: PointPairs, rows: np.ndarray) -> np.ndarray:
    if hasattr(fit, "fit_rows"):
        return fit.fit_rows(pairs, rows)
    return np.stack([fit(subset(pairs, r)) for r in rows])  # type: ignore[operator]


def evaluate(
    pairs: PointPairs,
    fitters: Mapping[str, Fitter | RowsFitter],
    evaluate_mask: np.ndarray | None = None,
    *,
    time_folds: int = 5,
    region_folds: int = 3,
    max_bodies: int = 150,
) -> dict[str, HeldOut]:
    """Held-out residuals of each fitter. Residuals are measured on joints tracked in both views
    and within ``evaluate_mask`` (e.g. not outliers of a robust fit), the same set for every model
    so that they compare fairly. Beyond ``max_bodies`` skeleton pairs, an evenly spread subset is
    used: consecutive frames at 30 fps add little to a comparison, and every model is fitted
    nine times (issue 10: 500 bodies made the choice most of a calibration's time). A fitter
    with ``fit_rows`` (``RowsFitter``) gets the whole set and every fold's training part in one
    call."""
    bodies = unique_ints(pairs.body)
    if len(bodies) > max_bodies:
        chosen = bodies[np.linspace(0, len(bodies) - 1, max_bodies).round().astype(int)]
        sel = np.isin(pairs.body, chosen)
        pairs = subset(pairs, sel)
        evaluate_mask = None if evaluate_mask is None else evaluate_mask[sel]
    by_time, by_region = folds(pairs, time_folds=time_folds, region_folds=region_folds)
    mask = tracked_in_both(pairs)
    if evaluate_mask is not None:
        mask &= evaluate_mask
    if not mask.any():
        mask = pairs.weight > 0
    # Row 0: every pair (the in-sample fit); then each fold's training part, of each kind.
    rows = [np.ones(len(pairs), dtype=bool)]
    tests: list[tuple[int, np.ndarray]] = []  # (kind, test mask) per row after the first
    _, inv = unique_ints(pairs.body, return_inverse=True)
    for kind, fold_of in enumerate((by_time, by_region)):
        body_fold = np.zeros(inv.max() + 1 if len(inv) else 0, dtype=fold_of.dtype)
        body_fold[inv] = fold_of  # a fold holds whole skeleton pairs (``folds``)
        for f in np.unique(fold_of):
            test = fold_of == f
            if np.count_nonzero(body_fold != f) < 3:  # skeleton pairs left to train on
                continue
            rows.append(~test)
            tests.append((kind, test & mask))
    train = np.stack(rows)
    out: dict[str, HeldOut] = {}
    for name, fit in fitters.items():
        matrices = _fit_rows(fit, pairs, train)
        in_sample = residuals(matrices[0], rows_where(pairs.source, mask), rows_where(pairs.target, mask))
        kinds: list[list[np.ndarray]] = [[], []]
        for m, (kind, sel) in zip(matrices[1:], tests):
            kinds[kind].append(residuals(m, rows_where(pairs.source, sel), rows_where(pairs.target, sel)))
        # (the folds of one kind partition the pairs: the order of the residuals does not
        # change their RMS or median)
        time_d, region_d = (np.concatenate(k) if k else np.zeros(0) for k in kinds)
        time_d, region_d = time_d[np.isfinite(time_d)], region_d[np.isfinite(region_d)]
        both = np.concatenate([time_d, region_d])
        out[name] = HeldOut(
            model=name,
            in_sample_rms_m=float(np.sqrt(np.mean(in_sample**2))),
            time_rms_m=float(np.sqrt(np.mean(time_d**2))) if len(time_d) else float("nan"),
            region_rms_m=float(np.sqrt(np.mean(region_d**2))) if len(region_d) else float("nan"),
            median_m=float(np.median(both)) if len(both) else float("nan"),
        )
    return out


def choose(
    scores: Mapping[str, HeldOut], candidates: tuple[str, ...], *, tolerance: float = 0.02, bound: str | None = None
) -> str:
    """The simplest candidate (earliest in ``candidates``) whose held-out residual is within
    ``tolerance`` (relative) of the best one: a more flexible model must earn its keep. When
    that candidate is worse than the model named ``bound`` (e.g. the paper's regression), the
    best candidate is taken instead, so the choice is never worse than that yardstick."""
    best = min(candidates, key=lambda name: scores[name].score_m)
    limit = scores[best].score_m * (1.0 + tolerance)
    if bound is not None and bound in scores:
        limit = min(limit, max(scores[bound].score_m, scores[best].score_m))
    return next(name for name in candidates if scores[name].score_m <= limit)
