"""Heights: a joint above or below another joint, or a height above the floor (metres)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from kuatro.piece.gestures.base import origin
from kuatro.piece.gestures.checks import nonnegative, number
from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.thresholds import Threshold
from kuatro.piece.where import Where


def _height(ref: str | float, where: Where) -> tuple[int | None, float]:
    if isinstance(ref, str):
        return resolve_joint(ref, where), 0.0
    try:
        if isinstance(ref, (bytes, bool)):
            raise TypeError
        h = float(ref)
    except (TypeError, ValueError):
        raise where.error(f"expected a joint name or a height in metres, got {ref!r}") from None
    if not math.isfinite(h):
        raise where.error(f"a height must be finite, got {ref!r}")
    return None, h


def _ref_name(ref: str | float) -> str:
    return ref if isinstance(ref, str) else f"{float(ref):g}m"


class Above(Threshold):
    """``joint`` higher than ``ref`` (another joint or a height, metres) by ``by``; released
    when it is ``hysteresis`` lower again."""

    def __init__(
        self, joint: str, ref: str | float, *, by: float = 0.0, hysteresis: float = 0.05, **common: Any
    ) -> None:
        where = origin(common)
        self.joint_name, self.ref_name = joint, _ref_name(ref)
        self.focus = resolve_joint(joint, where)
        self.ref_joint, self.ref_height = _height(ref, where)
        h = nonnegative(hysteresis, "hysteresis", where)
        by = number(by, "by", where)
        self.on, self.off = by, by - h
        super().__init__(where=where, **common)

    def _default_name(self) -> str:
        return f"{self.joint_name}-above-{self.ref_name}"

    def _ref(self, m: Motion) -> np.ndarray:
        if self.ref_joint is None:
            return np.full(len(m), self.ref_height)
        return m.positions[:, self.ref_joint, 1]

    def _signal(self, m: Motion) -> np.ndarray:
        return m.positions[:, self.focus, 1] - self._ref(m)


class Below(Above):
    """``joint`` lower than ``ref`` (another joint or a height, metres) by ``by``; released when
    it is ``hysteresis`` higher again."""

    def _default_name(self) -> str:
        return f"{self.joint_name}-below-{self.ref_name}"

    def _signal(self, m: Motion) -> np.ndarray:
        return self._ref(m) - m.positions[:, self.focus, 1]
