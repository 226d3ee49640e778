"""Threshold gestures: a signal per person with **hysteresis** — on when the signal reaches
``on``, off only when it falls back to ``off`` (below ``on``), so that a hand hovering at the
threshold does not chatter."""

from __future__ import annotations

from typing import Any

import numpy as np

from kuatro.piece.gestures.base import Gesture
from kuatro.piece.gestures.checks import nonnegative
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.state import PersonState
from kuatro.piece.where import Where


class Threshold(Gesture):
    """Held when ``signal >= on``, released when ``signal <= off`` (``off < on``); a NaN
    signal (joint not seen) keeps the state. Subclasses set ``on``/``off`` and provide
    ``_signal``."""

    on: float = 0.0
    off: float = 0.0

    def __init__(self, **common: Any) -> None:
        super().__init__(**common)
        self._state = PersonState(False)

    def _signal(self, m: Motion) -> np.ndarray:
        raise NotImplementedError

    def closeness(self) -> float:
        """How near the last frame came to holding: 0 at ``off``, 1 at ``on`` (the best of the
        people; NaN before any frame or when no one is seen). ``--debug`` shows it."""
        s = getattr(self, "signal", None)
        if s is None or not len(s) or np.isnan(s).all():
            return float("nan")
        span = self.on - self.off
        return float((np.nanmax(s) - self.off) / span) if span else float(np.nanmax(s) >= self.on)

    def level(self, m: Motion) -> np.ndarray:
        s = self._signal(m)
        self.signal = s
        old = self._state.get(m.user_ids)
        with np.errstate(invalid="ignore"):
            held = np.where(s >= self.on, True, np.where(s <= self.off, False, old))
        self._state.set(m.user_ids, held)
        return held


def distance_thresholds(
    what: str, below: float | None, above: float | None, hysteresis: float, where: Where
) -> tuple[bool, float, float]:
    """``(closer, on, off)`` for a distance gesture given exactly one of ``below``/``above``.
    Closer: the signal is minus the distance, so "on" is still "signal >= on"."""
    if (below is None) == (above is None):
        raise where.error(f"{what} needs exactly one of below= or above= (metres)")
    h = nonnegative(hysteresis, "hysteresis", where)
    closer = below is not None
    limit = nonnegative(below if below is not None else above, "distance", where)  # type: ignore[arg-type]
    return (closer, -limit, -limit - h) if closer else (closer, limit, limit - h)
