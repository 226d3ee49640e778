"""``kabsch`` (the default): robust weighted least-squares transforms, with the model chosen by
held-out residuals."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import kuatro
from kuatro.calibration.base import Calibration, CalibrationResult, PointPairs
from kuatro.calibration.metrics import make_result, residual_summary
from kuatro.calibration.regression import fit_regression
from kuatro.calibration.rigid import MODELS
from kuatro.calibration.robust import robust_fit
from kuatro.calibration.selection import choose, evaluate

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


class Kabsch(Calibration):
    name = "kabsch"
    description = "closed-form weighted Kabsch/Umeyama with outlier rejection; model chosen by held-out residual"
    Options = KabschOptions

    def _fitter(self, model: str, *, ransac: int | None = None) -> Callable[[PointPairs], np.ndarray]:
        o = self.options

        def fit(p: PointPairs) -> np.ndarray:
            return robust_fit(
                p.source, p.target, p.weight, model=model, body=p.body, ransac=o.ransac if ransac is None else ransac,
                k=o.trim_k, floor_m=o.trim_floor_m, max_strain=o.max_strain, seed=self.seed,
            ).matrix  # fmt: skip

        return fit

    def _fit(self, pairs: PointPairs) -> CalibrationResult:
        o = self.options
        rigid = robust_fit(pairs.source, pairs.target, pairs.weight, model="rigid", body=pairs.body, ransac=o.ransac,
                           k=o.trim_k, floor_m=o.trim_floor_m, seed=self.seed)  # fmt: skip
        rigid_summary = residual_summary(rigid.matrix, pairs)
        extra: dict[str, object] = {f"rigid_{k}": rigid_summary[k] for k in ("rms_m", "rms_tracked_m", "median_tracked_m")}
        if o.model == "auto":
            # Folds refit from the trimmed start only: RANSAC's one job (a sane start) is done.
            fitters = {m: self._fitter(m, ransac=0) for m in AUTO_CANDIDATES}
            fitters["regression"] = lambda p: fit_regression(p).matrix
            scores = evaluate(pairs, fitters, rigid.inliers)
            model = choose(scores, AUTO_CANDIDATES, bound="regression")
            extra["held_out"] = {name: s.as_dict() for name, s in scores.items()}
        else:
            model = o.model
        matrix = rigid.matrix if model == "rigid" else self._fitter(model)(pairs)
        extra["model"] = model
        extra["inliers"] = int(rigid.inliers.sum())
        return make_result(matrix, self.name, pairs, extra)


@kuatro.hookimpl
def register_calibrations(register: Callable[[type], None]) -> None:
    register(Kabsch)
