"""How close each gesture of the section is to holding (``--debug``), and its near misses: a
rise to within ``NEAR_MISS`` of the threshold that falls back without firing."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable

from kuatro.piece.gestures import Gesture, Motion

log = logging.getLogger("kuatro.perform")

NEAR_MISS = 0.7  # a rise this close to the threshold that falls back is a near miss …
NEAR_MISS_RESET = 0.3  # … once it has fallen back this far


class NearMisses:
    """Per gesture, the highest closeness since it was last low."""

    def __init__(self, emit: Callable[..., None]) -> None:
        self.emit = emit
        self._peaks: dict[str, float] = {}

    def update(self, gestures: Iterable[Gesture], m: Motion, near: dict[str, float]) -> None:
        """Fill ``near`` (0 at a gesture's release level, 1 at its threshold) for ``gestures``
        and everything inside them; under ``--debug`` log each near miss."""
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
                elif c < NEAR_MISS_RESET and peak >= NEAR_MISS:
                    self._peaks[g.name] = 0.0
                    if log.isEnabledFor(logging.DEBUG):  # --debug: in the log and the events file
                        log.debug("near miss at %.1f s: %s reached %.0f%% of its threshold", m.t, g.name, 100 * peak)
                        self.emit(m.t, "near-miss", gesture=g.name, closeness=round(peak, 3))
                elif c < NEAR_MISS_RESET:
                    self._peaks[g.name] = 0.0
