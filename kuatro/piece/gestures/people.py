"""People coming and going: someone enters the stage, someone leaves it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from kuatro.piece.gestures.base import Gesture, origin
from kuatro.piece.gestures.firing import Fire
from kuatro.piece.gestures.motion import Motion


class Enters(Gesture):
    """A person appears (fires once, at their centre). Every entrance counts: no refractory
    time unless given."""

    pulse = True

    def __init__(self, *, refractory_s: float = 0.0, **common: Any) -> None:
        where = origin(common)
        super().__init__(refractory_s=refractory_s, where=where, **common)

    def _default_name(self) -> str:
        return "person-enters"

    def level(self, m: Motion) -> np.ndarray:
        return np.isin(m.user_ids, list(m.new_users)) if m.new_users else np.zeros(len(m), dtype=bool)

    def _focus_points(self, m: Motion) -> np.ndarray:
        return m.centres


class Leaves(Gesture):
    """A person leaves (no sensor sees them for the grace period); fires at their last centre.
    Only meaningful on its own: inside ``&``/``|`` it is never held (they are gone). Every exit
    counts: no refractory time unless given."""

    pulse = True

    def __init__(self, *, refractory_s: float = 0.0, **common: Any) -> None:
        where = origin(common)
        super().__init__(refractory_s=refractory_s, where=where, **common)

    def _default_name(self) -> str:
        return "person-leaves"

    def level(self, m: Motion) -> np.ndarray:
        return np.zeros(len(m), dtype=bool)

    def _compute_fires(self, m: Motion) -> list[Fire]:
        out = []
        for uid, centre in m.lost:
            if self.who == "any" and m.t - self._last_fire_any < self.refractory_s:
                continue
            self._last_fire_any = m.t
            pos = None if any(math.isnan(c) for c in centre) else centre
            out.append(Fire(self, m.t, uid, pos, 0.0))
            if self.who == "any":
                break
        return out
