"""Hands: a hand open, closed or in the lasso (two-finger) state, as the Kinect reports it."""

from __future__ import annotations

from typing import Any

import numpy as np

from kuatro.piece.gestures.base import Gesture, origin
from kuatro.piece.gestures.checks import nonnegative
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.state import PersonState
from kuatro.skeleton import HANDS, JOINT_INDEX, HandState


class Hand(Gesture):
    """A hand (``"left"``/``"right"``) in ``state`` (``"open"``, ``"closed"``, ``"lasso"``) for
    ``settle_s``; released when in another state for ``settle_s`` (Kinect hand states flicker)."""

    def __init__(self, side: str, state: str, *, settle_s: float = 0.15, **common: Any) -> None:
        where = origin(common)
        if side not in HANDS:
            raise where.error(f"a hand is 'left' or 'right', got {side!r}")
        try:
            self.state = HandState.parse(state)
        except (ValueError, AttributeError) as e:
            raise where.error(str(e)) from None
        self.side, self.state_name = HANDS.index(side), state
        self.focus = JOINT_INDEX["HandLeft" if side == "left" else "HandRight"]
        self.settle_s = nonnegative(settle_s, "settle_s", where)
        self._timer = PersonState(0.0)  # time in (positive) or out of (negative) the state
        self._state = PersonState(False)
        super().__init__(where=where, **common)

    def _default_name(self) -> str:
        return f"{HANDS[self.side]}-hand-{self.state_name}"

    def _reset(self) -> None:
        self._timer.clear()

    def level(self, m: Motion) -> np.ndarray:
        match = m.hands[:, self.side] == int(self.state)
        timer = self._timer.get(m.user_ids)
        timer = np.where(match, np.maximum(timer, 0.0) + m.dt, np.minimum(timer, 0.0) - m.dt)
        self._timer.set(m.user_ids, timer)
        old = self._state.get(m.user_ids)
        eps = 1e-9
        held = np.where(timer >= self.settle_s - eps, True, np.where(timer <= -self.settle_s + eps, False, old))
        if self.settle_s == 0:
            held = match
        self._state.set(m.user_ids, held)
        return held
