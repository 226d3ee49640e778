"""``kabsch`` (the default): robust weighted least-squares transforms, with the model chosen by
held-out residuals."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import kuatro
from kuatro.calibration.base import Calibration, CalibrationResult, PointPairs
from kuatro.calibration.metrics import make_result, residual_summary
from kuatro.calibration.regression import combine, per_body
from kuatro.calibration.rigid import MODELS
from kuatro.calibration.robust import robust_fit
from kuatro.calibration.selection import RowsFitter, choose, evaluate
from kuatro.calibration.subsets import robust_fit_rows

AUTO_CANDIDATES = ("rigid", "similarity", "affine")


@dataclass(frozen=True)
class KabschOptions:
    """``model``: ``auto`` (choose by held-out residual among rigid, similarity and constrained
    affine), or one of ``rigid``, ``similarity``, ``affine``, ``yaw`` (4-DoF, level sensors).
    ``max_strain``: how far the affine model may stretch (singular values within 1 ± it).
    ``ransac``: skeleton-pair hypotheses tried before the trimmed refits (0: none)."""

    model: str = "auto"
    max_strain: float = 0.1
    ransac: int = 48
    trim_k: float = 3.0
    trim_floor_m: float = 0.06

    def __post_init__(self) -> None:
        if self.model != "auto" and self.model not in MODELS:
            raise ValueError(f"model must be auto or one of {', '.join(MODELS)}, got {self.model!r}")
        if not 0.0 <= self.max_strain < 1.0:
            raise ValueError(f"max_strain must be in [0, 1), got {self.max_strain}")


@dataclass(frozen=True)
class _RobustRows:
    """The trimmed robust fit (no RANSAC) of ``model`` on many subsets at once."""

    model: str
    k: float
    floor_m: float
    max_strain: float

    def fit_rows(self, pairs: PointPairs, rows: np.ndarray) -> np.ndarray:
        return robust_fit_rows(
            pairs.source,
            pairs.target,
            pairs.weight,
            rows,
            model=self.model,
            k=self.k,
            floor_m=self.floor_m,
            max_strain=self.max_strain,
        )


class _RegressionRows:
    """The paper's regression on many sets of whole skeleton pairs: each skeleton pair's
    estimate is computed once, and each set averages its own."""

    def fit_rows(self, pairs: PointPairs, rows: np.ndarray) -> np.ndarray:
        est = per_body(pairs)
        index = np.searchsorted(est.bodies, pairs.body)
        out = []
        for row in rows:
            select = np.zeros(len(est.bodies), dtype=bool)
            select[index[row]] = True
            out.append(combine(est, select).matrix)
        return np.stack(out)


class Kabsch(Calibration):
    name = "kabsch"
    description = "closed-form weighted Kabsch/Umeyama with outlier rejection; model chosen by held-out residual"
    Options = KabschOptions

    def _fitter(self, model: str, *, ransac: int | None = None) -> Callable[[PointPairs], np.ndarray]:
        o = self.options

        def fit(p: PointPairs) -> np.ndarray:
            return robust_fit(
                p.source,
                p.target,
                p.weight,
                model=model,
                body=p.body,
                ransac=o.ransac if ransac is None else ransac,
                k=o.trim_k,
                floor_m=o.trim_floor_m,
                max_strain=o.max_strain,
                seed=self.seed,
            ).matrix

        return fit

    def _rows_fitter(self, model: str) -> _RobustRows:
        o = self.options
        return _RobustRows(model, o.trim_k, o.trim_floor_m, o.max_strain)

    def _fit(self, pairs: PointPairs) -> CalibrationResult:
        o = self.options
        rigid = robust_fit(
            pairs.source,
            pairs.target,
            pairs.weight,
            model="rigid",
            body=pairs.body,
            ransac=o.ransac,
            k=o.trim_k,
            floor_m=o.trim_floor_m,
            seed=self.seed,
        )
        rigid_summary = residual_summary(rigid.matrix, pairs)
        extra: dict[str, object] = {
            f"rigid_{k}": rigid_summary[k] for k in ("rms_m", "rms_tracked_m", "median_tracked_m")
        }
        if o.model == "auto":
            # Folds refit from the trimmed start only: RANSAC's one job (a sane start) is done.
            # (every fold at once: the same fits as self._fitter(m, ransac=0) one by one)
            fitters: dict[str, RowsFitter] = {m: self._rows_fitter(m) for m in AUTO_CANDIDATES}
            fitters["regression"] = _RegressionRows()
            scores = evaluate(pairs, fitters, rigid.inliers)
            model = choose(scores, AUTO_CANDIDATES, bound="regression")
            extra["held_out"] = {name: s.as_dict() for name, s in scores.items()}
        else:
            model = o.model
        if model == "rigid":
            matrix = rigid.matrix
        else:  # from the rigid fit's RANSAC inliers: the same RANSAC would find them again
            matrix = robust_fit(
                pairs.source,
                pairs.target,
                pairs.weight,
                model=model,
                k=o.trim_k,
                floor_m=o.trim_floor_m,
                max_strain=o.max_strain,
                start=rigid.start,
            ).matrix
        extra["model"] = model
        extra["inliers"] = int(rigid.inliers.sum())
        return make_result(matrix, self.name, pairs, extra, summary=rigid_summary if model == "rigid" else None)


@kuatro.hookimpl
def register_calibrations(register: Callable[[type], None]) -> None:
    register(Kabsch)
