"""``ga``: the paper's genetic algorithm (K-Multiscope §3.3), scored from precomputed sums."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import kuatro
from kuatro.calibration.base import Calibration, CalibrationResult, PointPairs
from kuatro.calibration.ga import GAParams, run_ga
from kuatro.calibration.metrics import make_result


@dataclass(frozen=True)
class GAOptions:
    """``population`` and ``epochs`` as in the paper (200, 250); ``mode``: ``3d`` (three
    rotations + three translations) or ``2d`` (the paper's yaw + floor translation)."""

    population: int = 200
    epochs: int = 250
    mode: str = "3d"
    crossover: float = 0.7

    def __post_init__(self) -> None:
        if self.mode not in ("2d", "3d"):
            raise ValueError(f"mode must be 2d or 3d, got {self.mode!r}")
        if self.population < 4 or self.epochs < 1:
            raise ValueError("population must be at least 4 and epochs at least 1")


class GeneticAlgorithm(Calibration):
    name = "ga"
    description = "the paper's genetic algorithm: rotation + translation genes, fitness 1/(1+MSE) (MOCO 2019 §3.3)"
    Options = GAOptions

    def params(self) -> GAParams:
        o = self.options
        return GAParams(population=o.population, epochs=o.epochs, mode=o.mode, crossover=o.crossover)

    def _fit(self, pairs: PointPairs) -> CalibrationResult:
        out = run_ga(pairs.source, pairs.target, pairs.weight, self.params(), seed=self.seed)
        return make_result(out.matrix, self.name, pairs, {"history": out.history.tolist(), "mode": self.options.mode})


@kuatro.hookimpl
def register_calibrations(register: Callable[[type], None]) -> None:
    register(GeneticAlgorithm)
