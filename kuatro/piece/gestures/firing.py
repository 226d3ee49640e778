"""What a gesture's firing tells the score: who, when, where and how fast."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # for the annotation only: a Fire names the gesture that made it
    from kuatro.piece.gestures.base import Gesture


@dataclass(frozen=True, slots=True)
class Fire:
    """A gesture firing: who did it (server user id, None when ``who="all"``), where (the
    gesture's focus joint, stage metres, None when not seen), and how fast that joint moved
    (m/s: what movement-driven dynamics read)."""

    gesture: Gesture
    t: float
    user_id: int | None
    position: tuple[float, float, float] | None
    speed_m_s: float

    @property
    def name(self) -> str:
        return self.gesture.name


def point(p: np.ndarray) -> tuple[float, float, float] | None:
    """A position ``(3,)`` as a tuple, None when any coordinate is NaN (not seen)."""
    if np.isnan(p).any():
        return None
    return (float(p[0]), float(p[1]), float(p[2]))
