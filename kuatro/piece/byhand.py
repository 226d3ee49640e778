"""Cues and transitions fired by hand during a rehearsal (``kuatro.piece.keys``): the keys are
polled once per frame; a digit fires that cue of the section, ``n`` makes its transition."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from kuatro.piece.gestures import Fire, Motion

log = logging.getLogger("kuatro.perform")


class HandKeys:
    """The keys of ``source`` (None: no keys), read once per frame."""

    def __init__(self, source: Callable[[], list[str]] | None) -> None:
        self.source = source
        self._step: int | None = None
        self._pressed: set[str] = set()

    def now(self, m: Motion) -> set[str]:
        """The keys pressed since the last frame (polled once per frame, whatever the calls)."""
        if self._step != m.step:
            self._step = m.step
            self._pressed = set(self.source()) if self.source is not None else set()
        return self._pressed

    @staticmethod
    def fire(gesture: Any, m: Motion) -> Fire:
        """A firing made by hand (a key): at the first person's focus joint, at mid dynamics."""
        pos = None
        if len(m):
            focus = getattr(gesture, "focus", 0)
            p = m.positions[0, focus]
            pos = None if np.isnan(p).any() else (float(p[0]), float(p[1]), float(p[2]))
        log.info("by hand: %s", gesture.name)
        return Fire(gesture, m.t, int(m.user_ids[0]) if len(m) else None, pos, 1.0, by_hand=True)
