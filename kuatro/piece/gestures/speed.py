"""Speed: a joint moving faster than a threshold (m/s), optionally in a direction."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from kuatro.piece.gestures.base import origin
from kuatro.piece.gestures.checks import nonnegative
from kuatro.piece.gestures.directions import DIRECTIONS
from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.thresholds import Threshold


class Moves(Threshold):
    """``joint`` faster than ``faster_than`` m/s — in ``direction`` when given (``"up"``,
    ``"down"``, ``"+x"``, …, ``"horizontal"`` or a vector); released below
    ``(1 - hysteresis)`` of it."""

    def __init__(
        self,
        joint: str,
        faster_than: float,
        *,
        direction: str | Sequence[float] | None = None,
        hysteresis: float = 0.4,
        **common: Any,
    ) -> None:
        where = origin(common)
        self.joint_name = joint
        self.focus = resolve_joint(joint, where)
        v = nonnegative(faster_than, "faster_than", where)
        if v <= 0:
            raise where.error("faster_than must be a positive speed in m/s")
        h = nonnegative(hysteresis, "hysteresis", where)
        if h >= 1:
            raise where.error(f"hysteresis for a speed is a fraction below 1, got {hysteresis!r}")
        self.on, self.off = v, v * (1.0 - h)
        self.horizontal = direction == "horizontal"
        self.direction: np.ndarray | None = None
        if isinstance(direction, str) and not self.horizontal:
            if direction not in DIRECTIONS:
                raise where.error(
                    f"unknown direction {direction!r} (use one of {', '.join(DIRECTIONS)}, horizontal, or a vector)"
                )
            self.direction = np.array(DIRECTIONS[direction])
        elif direction is not None and not self.horizontal:
            d = np.asarray(direction, dtype=np.float64)
            if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) == 0:
                raise where.error(f"a direction vector has 3 finite numbers, not all zero, got {direction!r}")
            self.direction = d / np.linalg.norm(d)
        self.direction_name = direction if isinstance(direction, str) else ("vector" if direction is not None else "")
        super().__init__(where=where, **common)

    def _default_name(self) -> str:
        d = f"-{self.direction_name}" if self.direction_name else ""
        return f"{self.joint_name}-moves{d}"

    def _signal(self, m: Motion) -> np.ndarray:
        v = m.velocity[:, self.focus]
        if self.horizontal:
            return np.hypot(v[:, 0], v[:, 2])
        if self.direction is not None:
            return v @ self.direction
        return m.speed[:, self.focus]
