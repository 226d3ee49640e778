"""How every method reports its fit, the same way (the issue: fitness = 1 / (1 + MSE in m²), plus
the RMS residual in cm that users understand)."""

from __future__ import annotations

from typing import Any

import numpy as np

from kuatro.calibration.base import CalibrationResult, PointPairs
from kuatro.calibration.rigid import fitness_of_mse, residuals


def subset(pairs: PointPairs, mask: np.ndarray) -> PointPairs:
    """The pairs where ``mask`` is true (a boolean or index array)."""
    mask = np.asarray(mask)
    if mask.dtype == bool:
        mask = np.flatnonzero(mask)  # (indices gather rows several times faster than a mask)
    return PointPairs(
        source=pairs.source.take(mask, axis=0),
        target=pairs.target.take(mask, axis=0),
        weight=pairs.weight.take(mask),
        t=pairs.t.take(mask),
        joint=pairs.joint.take(mask),
        body=pairs.body.take(mask),
    )


def tracked_in_both(pairs: PointPairs) -> np.ndarray:
    """Pairs whose joint both sensors tracked (not inferred): weight = 1 · 1."""
    return pairs.weight >= 1.0 - 1e-9


GROSS_M = 0.25  # residuals beyond max(this, 5 × median) are gross errors (swaps, outliers)


def residual_summary(matrix: np.ndarray, pairs: PointPairs) -> dict[str, float]:
    """Residuals of ``matrix`` over the pairs, metres.

    ``rms_m``/``mse_m2`` (what the file and the fitness report) are weighted over every pair
    except gross errors — a residual beyond ``max(25 cm, 5 × median)`` is a left/right swap or an
    outlier joint and says nothing about the calibration (on the real two-camera take no residual
    of a good fit is that large, so there it is the plain RMS). ``rms_tracked_m`` and
    ``median_tracked_m`` are over the joints tracked in both views, with no exclusion (what the
    data README quotes); ``gross`` is the fraction excluded.
    """
    d = residuals(matrix, pairs.source, pairs.target)
    w = pairs.weight
    gate = max(GROSS_M, 5.0 * float(np.median(d))) if len(d) else GROSS_M
    ok = d <= gate
    sw = float(w[ok].sum())
    mse = float(w[ok] @ d[ok] ** 2 / sw) if sw > 0 else float("nan")
    both = tracked_in_both(pairs)
    db = d[both] if both.any() else d
    return {
        "rms_m": float(np.sqrt(mse)),
        "mse_m2": mse,
        "rms_tracked_m": float(np.sqrt(np.mean(db**2))),
        "median_tracked_m": float(np.median(db)),
        "gross": float(1.0 - ok.mean()) if len(d) else 0.0,
    }


def make_result(
    matrix: np.ndarray,
    method: str,
    pairs: PointPairs,
    extra: dict[str, Any] | None = None,
    *,
    summary: dict[str, float] | None = None,
) -> CalibrationResult:
    """A ``CalibrationResult`` whose residuals are measured over the pairs given to the method
    (``residual_summary``), so methods compare on equal terms whatever each rejected inside.
    ``summary``: ``residual_summary(matrix, pairs)`` when the caller has it already."""
    summary = residual_summary(matrix, pairs) if summary is None else summary
    out = {k: summary[k] for k in ("rms_tracked_m", "median_tracked_m", "gross")}
    out.update(extra or {})
    return CalibrationResult(
        matrix=np.asarray(matrix, dtype=np.float64),
        method=method,
        rms_m=summary["rms_m"],
        fitness=float(fitness_of_mse(summary["mse_m2"])),
        pairs=len(pairs),
        extra=out,
    )


def fitness_per_body(matrix: np.ndarray, pairs: PointPairs) -> tuple[np.ndarray, np.ndarray]:
    """``(t, fitness)`` per skeleton pair: the paper's Fig. 5 (fitness per frame over time)."""
    d2 = residuals(matrix, pairs.source, pairs.target) ** 2
    bodies, inv = np.unique(pairs.body, return_inverse=True)
    w = pairs.weight
    sw = np.bincount(inv, weights=w, minlength=len(bodies))
    sse = np.bincount(inv, weights=w * d2, minlength=len(bodies))
    t = np.bincount(inv, weights=pairs.t, minlength=len(bodies)) / np.bincount(inv, minlength=len(bodies))
    ok = sw > 0
    order = np.argsort(t[ok])
    return t[ok][order], np.asarray(fitness_of_mse(sse[ok] / sw[ok]))[order]
