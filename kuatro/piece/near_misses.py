"""How close each gesture of the section is to holding (``--debug``), and its near misses: a
rise to within ``NEAR_MISS`` of the threshold that falls back without firing."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable

import numpy as np

from kuatro.piece.gestures import Gesture, Motion

log = logging.getLogger("kuatro.perform")

NEAR_MISS = 0.7  # a rise this close to the threshold that falls back is a near miss …
NEAR_MISS_RESET = 0.3  # … once it has fallen back this far


class NearMisses:
    """Per gesture, the highest closeness since it was last low."""

    def __init__(self, emit: Callable[..., None]) -> None:
        self.emit = emit
        self._peaks: dict[str, float] = {}
        self._who: dict[str, int | None] = {}  # gesture -> the person who came closest

    def update(self, gestures: Iterable[Gesture], m: Motion, near: dict[str, float], section: str = "") -> None:
        """Fill ``near`` (0 at a gesture's release level, 1 at its threshold) for ``gestures``
        and everything inside them; under ``--debug`` log each near miss, with the person who
        made it and the section."""
        near.clear()
        for top in gestures:
            for g in top.walk():
                closeness = getattr(g, "closeness", None)
                if closeness is None:
                    continue
                c = closeness()
                if c != c:  # NaN: no one seen
                    continue
                near[g.name] = c
                peak = self._peaks.get(g.name, 0.0)
                if c >= 1.0:
                    self._peaks[g.name] = 0.0  # it held: not a miss
                elif c > peak:
                    self._peaks[g.name] = c
                    self._who[g.name] = _closest(g, m)
                elif c < NEAR_MISS_RESET and peak >= NEAR_MISS:
                    self._peaks[g.name] = 0.0
                    if log.isEnabledFor(logging.DEBUG):  # --debug: in the log and the events file
                        who = self._who.get(g.name)
                        person = "" if who is None else f" (person {who})"
                        log.debug(
                            "near miss at %.1f s in %r: %s reached %.0f%% of its threshold%s",
                            m.t,
                            section,
                            g.name,
                            100 * peak,
                            person,
                        )
                        self.emit(
                            m.t, "near-miss", gesture=g.name, closeness=round(peak, 3), person=who, section=section
                        )
                elif c < NEAR_MISS_RESET:
                    self._peaks[g.name] = 0.0


def _closest(g: Gesture, m: Motion) -> int | None:
    """The user id of the person whose reading came closest to ``g``'s threshold now (None when
    the gesture keeps no per-person reading)."""
    signal = getattr(g, "signal", None)
    if signal is None or len(signal) != len(m) or not len(m) or np.isnan(signal).all():
        return None
    return int(m.user_ids[int(np.nanargmax(signal))])
