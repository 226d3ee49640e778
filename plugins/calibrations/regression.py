"""``regression``: the paper's per-skeleton affine regression (K-Multiscope §3.2)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import kuatro
from kuatro.calibration.base import Calibration, CalibrationResult, PointPairs
from kuatro.calibration.metrics import make_result
from kuatro.calibration.regression import fit_regression
from kuatro.errors import CalibrationError


@dataclass(frozen=True)
class RegressionOptions:
    """``outlier_m``: joint pairs whose distances from the centre of gravity differ by more
    than this between the views are dropped (the paper: 10 cm)."""

    outlier_m: float = 0.10
    min_joints: int = 6


class Regression(Calibration):
    name = "regression"
    description = "the paper's affine regression per skeleton pair, averaged with weights 1/error (MOCO 2019 §3.2)"
    Options = RegressionOptions

    def _fit(self, pairs: PointPairs) -> CalibrationResult:
        try:
            fit = fit_regression(pairs, outlier_m=self.options.outlier_m, min_joints=self.options.min_joints)
        except ValueError as e:
            raise CalibrationError(f"regression: {e}") from e
        return make_result(fit.matrix, self.name, pairs, {"skeletons": fit.skeletons, "joints_used": fit.joints_used})


@kuatro.hookimpl
def register_calibrations(register: Callable[[type], None]) -> None:
    register(Regression)
