"""The calibration method interface."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from kuatro.errors import CalibrationError
from kuatro.support.options import NoOptions, build_options


def rows_where(a: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``a[mask]`` for a boolean ``mask`` over the first axis: the same copy, several times
    faster for rows of a few values (``np.compress`` copies whole rows; boolean indexing goes
    element by element). Issue 10: the trimmed refits gather their inliers at every step."""
    return np.compress(mask, a, axis=0)


def unique_ints(x: np.ndarray, *, return_inverse: bool = False) -> Any:
    """``np.unique(x, return_inverse=...)`` of integers such as skeleton-pair numbers: the same
    arrays, by counting when the values are non-negative and dense (numpy sorts or hashes; a
    count is several times faster, and every robust fit and fold asks for them: issue 10)."""
    x = np.asarray(x)
    if x.ndim != 1 or x.dtype.kind not in "iu" or not len(x) or x.min() < 0 or x.max() > 4 * len(x) + 1024:
        return np.unique(x, return_inverse=return_inverse)
    present = np.bincount(x) > 0
    values = np.flatnonzero(present).astype(x.dtype, copy=False)
    if not return_inverse:
        return values
    return values, (np.cumsum(present) - 1)[x]


@dataclass(frozen=True)
class PointPairs:
    """Corresponding joint positions seen by two sensors at the same instant.

    ``source`` (n, 3) in the sensor being calibrated, ``target`` (n, 3) in the sensor it maps
    to, ``weight`` (n,) ≥ 0 (joint confidences), ``t`` (n,) capture time, ``joint`` (n,) joint
    index and ``body`` (n,) the index of the skeleton pair each point belongs to.
    """

    source: np.ndarray
    target: np.ndarray
    weight: np.ndarray
    t: np.ndarray
    joint: np.ndarray
    body: np.ndarray

    def __len__(self) -> int:
        return len(self.source)


@dataclass(frozen=True)
class CalibrationResult:
    """A transform ``p_target = matrix · [p_source, 1]`` and how well it fits."""

    matrix: np.ndarray  # (4, 4)
    method: str
    rms_m: float  # residual RMS over the pairs used, metres
    fitness: float  # 1 / (1 + MSE in m²)
    pairs: int  # joint pairs used
    extra: dict[str, Any] = field(default_factory=dict)


class Calibration:
    """Base of calibration methods. Override ``_fit``."""

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    Options: ClassVar[type] = NoOptions
    min_pairs: ClassVar[int] = 12

    def __init__(self, options: Mapping[str, Any] | None = None, *, seed: int = 0) -> None:
        self.options = build_options(self.Options, options, f"calibrations.{self.name}")
        self.seed = seed

    def fit(self, pairs: PointPairs) -> CalibrationResult:
        """The transform that maps ``pairs.source`` onto ``pairs.target``."""
        if len(pairs) < self.min_pairs:
            raise CalibrationError(
                f"{self.name}: {len(pairs)} joint pairs are too few (need at least {self.min_pairs})"
            )
        return self._fit(pairs)

    def _fit(self, pairs: PointPairs) -> CalibrationResult:
        raise NotImplementedError
