"""Smoothing the fused output without lag: the One Euro filter (Casiez, Roussel & Vogel, "1 €
Filter: A Simple Speed-based Low-pass Filter for Noisy Input in Interactive Systems", CHI 2012).

Per joint, a first-order low-pass filter whose cutoff rises with the joint's speed: a still
joint is smoothed hard (its jitter goes), a moving one hardly at all (no lag where a gesture
needs it). Vectorised over people × joints; each person's state starts with their first frame
and ends when they leave. A joint that goes unreported restarts from its next report.

    smoother = OneEuro(SmoothingSettings(min_cutoff=1.0, beta=10.0, d_cutoff=1.0))
    positions = smoother(t, user_ids, positions)   # (n, 25, 3) → smoothed, same shape
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from kuatro.errors import ConfigError
from kuatro.skeleton import N_JOINTS


@dataclass(frozen=True)
class SmoothingSettings:
    """The filter's three settings (the paper's names).

    ``min_cutoff`` (Hz): the cutoff of a still joint; lower removes more jitter and lags more
    when slow. ``beta`` (per m/s): how fast the cutoff rises with speed; higher lags less when
    fast. ``d_cutoff`` (Hz): the cutoff of the speed estimate itself. The defaults were chosen
    on the simulator (``bench/smoothing.py``): jitter about 0.6× the raw fusion's for 10 ms
    more lag on fast joints."""

    min_cutoff: float = 1.0
    beta: float = 10.0
    d_cutoff: float = 1.0

    def __post_init__(self) -> None:
        for name in ("min_cutoff", "d_cutoff"):
            value = getattr(self, name)
            if not (
                isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
            ):
                raise ConfigError(f"smoothing: {name}: expected a positive number of Hz, got {value!r}")
        if not (
            isinstance(self.beta, (int, float))
            and not isinstance(self.beta, bool)
            and math.isfinite(self.beta)
            and self.beta >= 0
        ):
            raise ConfigError(f"smoothing: beta: expected a number ≥ 0, got {self.beta!r}")

    @classmethod
    def from_mapping(cls, options: dict[str, Any]) -> SmoothingSettings:
        """From the installation file's ``smoothing:`` block; unknown keys are errors."""
        known = ("min_cutoff", "beta", "d_cutoff")
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise ConfigError(f"smoothing: unknown setting {unknown[0]!r} (expected {', '.join(known)})")
        return cls(**options)


def _alpha(cutoff_hz: np.ndarray | float, dt: np.ndarray) -> np.ndarray:
    """The smoothing factor of a first-order low-pass filter at ``cutoff_hz`` for steps ``dt``."""
    tau = 1.0 / (2 * np.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / dt)


class OneEuro:
    """The One Euro filter over the fused people of successive frames."""

    def __init__(self, settings: SmoothingSettings | None = None) -> None:
        self.settings = settings or SmoothingSettings()
        self._ids = np.zeros(0, dtype=np.int64)
        self._x = np.zeros((0, N_JOINTS, 3))  # filtered positions (NaN: no state)
        self._dx = np.zeros((0, N_JOINTS, 3))  # filtered velocities, m/s
        self._t = np.zeros(0)  # when each person's state was last updated

    def __call__(self, t: float, user_ids: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Smooth ``(n, 25, 3)`` ``positions`` of ``user_ids`` at time ``t`` (seconds). People
        not in ``user_ids`` are forgotten."""
        s = self.settings
        ids = np.asarray(user_ids, dtype=np.int64)
        n = len(ids)
        x_prev = np.full((n, N_JOINTS, 3), np.nan)
        dx_prev = np.zeros((n, N_JOINTS, 3))
        t_prev = np.full(n, -np.inf)
        if len(self._ids) and n:
            order = np.argsort(self._ids)
            at = np.minimum(np.searchsorted(self._ids, ids, sorter=order), len(order) - 1)
            row = order[at]
            known = self._ids[row] == ids
            x_prev[known], dx_prev[known], t_prev[known] = (
                self._x[row[known]],
                self._dx[row[known]],
                self._t[row[known]],
            )
        dt = (t - t_prev)[:, None, None]  # (n, 1, 1): inf for someone new
        fresh = ~np.isfinite(x_prev) | ~(dt > 0)  # nothing to filter against: take the sample
        with np.errstate(invalid="ignore"):
            dx = (positions - x_prev) / dt
            dx_hat = np.where(fresh, 0.0, dx_prev + _alpha(s.d_cutoff, dt) * (dx - dx_prev))
            speed = np.sqrt(np.einsum("pjd,pjd->pj", dx_hat, dx_hat))[..., None]
            a = _alpha(s.min_cutoff + s.beta * speed, dt)
            out = np.where(fresh, positions, x_prev + a * (positions - x_prev))
        gone = ~np.isfinite(positions)  # an unreported joint is NaN out, and restarts later
        out[gone] = np.nan
        dx_hat[gone] = 0.0
        self._ids, self._x, self._dx, self._t = ids.copy(), out.copy(), dx_hat, np.full(n, float(t))
        return out


__all__ = ["OneEuro", "SmoothingSettings"]
