"""Zones of the stage: boxes and upright cylinders, in stage coordinates (metres, y = height
above the floor when the calibration has a ``stage`` frame).

A zone answers with a signed distance (negative inside), vectorised over any number of points,
so that a gesture can put hysteresis on its boundary.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from kuatro.piece.where import Where, caller

# What `from ... import *` gives: the names a composer uses, not this module's imports.
__all__ = ["Box", "Cylinder", "Zone"]


def _finite(values: Sequence[float], what: str, where: Where) -> tuple[float, ...]:
    try:
        if any(isinstance(v, (str, bytes, bool)) for v in values):
            raise TypeError  # "0.5" is text, not half a metre
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise where.error(f"bad zone: {what} must be numbers, got {values!r}") from None
    if not all(math.isfinite(v) for v in out):
        raise where.error(f"bad zone: {what} must be finite, got {values!r}")
    return out


class Zone:
    """A region of the stage. Subclasses implement ``signed_distance``."""

    def __init__(self) -> None:
        self.where = caller()

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance in metres from each point ``(..., 3)`` to the zone's surface: negative
        inside, positive outside, NaN for NaN points."""
        raise NotImplementedError

    def contains(self, points: np.ndarray) -> np.ndarray:
        return self.signed_distance(points) <= 0


class Box(Zone):
    """An axis-aligned box between two corners ``(x, y, z)``."""

    def __init__(self, low: Sequence[float], high: Sequence[float]) -> None:
        super().__init__()
        if len(low) != 3 or len(high) != 3:
            raise self.where.error(f"bad zone: Box corners need 3 coordinates each, got {low!r} and {high!r}")
        lo = np.array(_finite(low, "Box corners", self.where))
        hi = np.array(_finite(high, "Box corners", self.where))
        if np.any(hi <= lo):
            raise self.where.error(
                f"bad zone: Box high corner {tuple(high)} must exceed low corner {tuple(low)} on every axis"
            )
        self.low, self.high = lo, hi
        self.centre = (lo + hi) / 2
        self.half = (hi - lo) / 2

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        q = np.abs(np.asarray(points, dtype=np.float64) - self.centre) - self.half
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(q.max(axis=-1), 0.0)
        return outside + inside

    def __repr__(self) -> str:
        return f"Box({tuple(self.low)}, {tuple(self.high)})"


class Cylinder(Zone):
    """An upright cylinder: a circle of ``radius`` around ``centre`` ``(x, z)`` on the floor,
    from height ``bottom`` to ``top``."""

    def __init__(self, centre: Sequence[float], radius: float, *, bottom: float = 0.0, top: float = 2.5) -> None:
        super().__init__()
        if len(centre) != 2:
            raise self.where.error(f"bad zone: Cylinder centre is (x, z) on the floor, got {centre!r}")
        cx, cz = _finite(centre, "Cylinder centre", self.where)
        (r, b, t) = _finite((radius, bottom, top), "Cylinder radius, bottom and top", self.where)
        if r <= 0:
            raise self.where.error(f"bad zone: Cylinder radius must be positive, got {radius!r}")
        if t <= b:
            raise self.where.error(f"bad zone: Cylinder top {top!r} must be above its bottom {bottom!r}")
        self.centre, self.radius, self.bottom, self.top = (cx, cz), r, b, t

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        radial = np.hypot(p[..., 0] - self.centre[0], p[..., 2] - self.centre[1]) - self.radius
        mid, half = (self.top + self.bottom) / 2, (self.top - self.bottom) / 2
        vertical = np.abs(p[..., 1] - mid) - half
        q = np.stack([radial, vertical], axis=-1)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(q.max(axis=-1), 0.0)
        return outside + inside

    def __repr__(self) -> str:
        return f"Cylinder({self.centre}, {self.radius}, bottom={self.bottom}, top={self.top})"
