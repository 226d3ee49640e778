"""How every method reports its fit, the same way (the issue: fitness = 1 / (1 + MSE in m²), plus
the RMS residual in cm that users understand)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .base import CalibrationResult, PointPairs
from .rigid import fitness_of_mse, residuals


def subset(pairs: PointPairs, mask: np.ndarray) -> PointPairs:
    """The pairs where ``mask`` is true (a boolean or index array)."""
    return PointPairs(
        source=pairs.source[mask], target=pairs.target[mask], weight=pairs.weight[mask],
        t=pairs.t[mask], joint=pairs.joint[mask], body=pairs.body[mask],
    )  # fmt: skip


def tracked_in_both(pairs: PointPairs) -> np.ndarray:
    """Pairs whose joint both sensors tracked (not inferred): weight = 1 · 1."""
    return pairs.weight >= 1.0 - 1e-9


def residual_summary(matrix: np.ndarray, pairs: PointPairs) -> dict[str, float]:
    """Weighted RMS and MSE over all pairs, and RMS and median over the joints tracked in both
    views (what the data README quotes), metres."""
    d = residuals(matrix, pairs.source, pairs.target)
    w = pairs.weight
    mse = float(w @ d**2 / w.sum()) if w.sum() > 0 else float("nan")
    both = tracked_in_both(pairs)
    db = d[both] if both.any() else d
    return {
        "rms_m": float(np.sqrt(mse)),
        "mse_m2": mse,
        "rms_tracked_m": float(np.sqrt(np.mean(db**2))),
        "median_tracked_m": float(np.median(db)),
    }


def make_result(matrix: np.ndarray, method: str, pairs: PointPairs, extra: dict[str, Any] | None = None) -> CalibrationResult:
    """A ``CalibrationResult`` whose residuals are measured over every pair given to the method
    (so methods compare on equal terms, whatever each rejected internally)."""
    summary = residual_summary(matrix, pairs)
    out = {"rms_tracked_m": summary["rms_tracked_m"], "median_tracked_m": summary["median_tracked_m"]}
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
