"""What a gesture's firing tells the score: who, when, where and how fast."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Fired(Protocol):
    """What a firing needs of the gesture that made it: its name (a ``Gesture``, or a stand-in
    such as a timeout). Named here so that this module does not import ``base``, which imports it."""

    name: str


@dataclass(frozen=True, slots=True)
class Fire:
    """A gesture firing: who did it (server user id, None when ``who="all"``), where (the
    gesture's focus joint, stage metres, None when not seen), and how fast that joint moved
    (m/s: what movement-driven dynamics read). ``part``: for a gesture made of parts
    (``any_of``), the name of the part that fired; ``by_hand``: made by a key, not a dancer."""

    gesture: Fired
    t: float
    user_id: int | None
    position: tuple[float, float, float] | None
    speed_m_s: float
    part: str | None = None
    by_hand: bool = False

    @property
    def name(self) -> str:
        return self.gesture.name


def point(p: np.ndarray) -> tuple[float, float, float] | None:
    """A position ``(3,)`` as a tuple, None when any coordinate is NaN (not seen)."""
    if np.isnan(p).any():
        return None
    return (float(p[0]), float(p[1]), float(p[2]))
