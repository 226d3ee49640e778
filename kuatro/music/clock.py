"""The musical clock: beats on performance time, and phrases scheduled as ``NoteEvent``s.

    clock = MusicalClock(bpm=60, beats_per_bar=3, start_s=0.0)
    events = clock.schedule(phrase, at_s=now, velocity_scale=velocity_from_speed(speed),
                            position=hand, source="intro/left-hand-rises/opening",
                            quantise="beat")
    clock.set_tempo(72, at_s=now)          # from now on; earlier events keep their times

Performance time is the seconds of the performance's clock (virtual under ``--fast``). Beat 0
(the first bar line) is at ``start_s``. Tempo is piecewise constant; a change applies from
its time on and may not be placed before an earlier change. Scheduled events are absolute:
a later tempo change does not move them.
"""

from __future__ import annotations

import bisect
import math
from typing import overload

import numpy as np
import numpy.typing as npt

from kuatro.errors import PieceError
from kuatro.music.phrase import Phrase
from kuatro.sound import NoteEvent

Grid = float | str | None
"""A quantisation grid: beats (``0.5`` = every half beat), ``"beat"``, ``"bar"``, or None."""

_EPS_BEATS = 1e-6  # a start this close to a grid point is on it (float noise, not lateness)


class MusicalClock:
    """Beats ↔ performance seconds under a tempo map; scheduling of phrases.

    :param bpm: the first tempo, beats (quarter notes) per minute.
    :param start_s: performance time of beat 0.
    :param beats_per_bar: for ``quantise="bar"`` and ``bar_at`` (3 for a sarabande).
    :param quantise: the default grid for ``schedule`` (None: start exactly when asked).
    """

    def __init__(
        self, bpm: float = 60.0, *, start_s: float = 0.0, beats_per_bar: float = 4.0, quantise: Grid = None
    ) -> None:
        _check_bpm(bpm)
        if not beats_per_bar > 0:
            raise PieceError(f"beats_per_bar must be positive, got {beats_per_bar!r}")
        self.beats_per_bar = float(beats_per_bar)
        self.quantise_default = quantise
        self._grid_beats(quantise)  # validate now, not at the first trigger
        # Tempo segments: parallel lists of (start second, start beat, bpm).
        self._t = [float(start_s)]
        self._b = [0.0]
        self._bpm = [float(bpm)]

    @property
    def start_s(self) -> float:
        return self._t[0]

    def tempo_at(self, t_s: float) -> float:
        """The tempo (bpm) in force at ``t_s``."""
        return self._bpm[self._segment_by_time(t_s)]

    def set_tempo(self, bpm: float, at_s: float) -> None:
        """Change to ``bpm`` from ``at_s`` on. :raises PieceError: before the last change."""
        _check_bpm(bpm)
        if at_s < self._t[-1]:
            raise PieceError(f"set_tempo at {at_s:.3f} s: before the last tempo change at {self._t[-1]:.3f} s")
        beat = self.beats_at(at_s)
        if at_s == self._t[-1]:
            self._bpm[-1] = float(bpm)
            return
        self._t.append(float(at_s))
        self._b.append(beat)
        self._bpm.append(float(bpm))

    def _segment_by_time(self, t_s: float) -> int:
        return max(0, bisect.bisect_right(self._t, t_s) - 1)

    def _segment_by_beat(self, beat: float) -> int:
        return max(0, bisect.bisect_right(self._b, beat) - 1)

    def beats_at(self, t_s: float) -> float:
        """Beats since beat 0 at performance time ``t_s`` (negative before ``start_s``)."""
        k = self._segment_by_time(t_s)
        return self._b[k] + (t_s - self._t[k]) * self._bpm[k] / 60.0

    def seconds_at(self, beat: float) -> float:
        """Performance time of ``beat`` (the inverse of ``beats_at``)."""
        k = self._segment_by_beat(beat)
        return self._t[k] + (beat - self._b[k]) * 60.0 / self._bpm[k]

    def bar_at(self, t_s: float) -> tuple[int, float]:
        """``(bar, beat in bar)`` at ``t_s``: bar 1 starts at beat 0, beats in bar from 0."""
        beats = self.beats_at(t_s)
        bar = math.floor(beats / self.beats_per_bar + _EPS_BEATS)
        return bar + 1, max(0.0, beats - bar * self.beats_per_bar)

    def _grid_beats(self, grid: Grid) -> float | None:
        if grid is None:
            return None
        if isinstance(grid, str):
            if grid == "beat":
                return 1.0
            if grid == "bar":
                return self.beats_per_bar
            raise PieceError(f"quantise: expected 'beat', 'bar' or a number of beats, got {grid!r}")
        if isinstance(grid, bool) or not (isinstance(grid, (int, float)) and math.isfinite(grid) and grid > 0):
            raise PieceError(f"quantise: a grid must be a positive number of beats, got {grid!r}")
        return float(grid)

    def quantise(self, t_s: float, grid: Grid = "beat") -> float:
        """The first grid point at or after ``t_s`` (grid points count from beat 0)."""
        step = self._grid_beats(grid)
        if step is None:
            return t_s
        beats = self.beats_at(t_s)
        k = math.ceil(beats / step - _EPS_BEATS / step)
        return self.seconds_at(k * step)

    def schedule(
        self,
        phrase: Phrase,
        at_s: float,
        velocity_scale: float = 1.0,
        channel: int | None = None,
        position: tuple[float, float, float] | None = None,
        source: str = "",
        *,
        quantise: Grid | str = "default",
    ) -> list[NoteEvent]:
        """The notes of ``phrase`` starting at ``at_s`` (moved to the next grid point when
        quantising; ``quantise="default"`` uses the clock's), as ``NoteEvent``s in performance
        seconds, sorted by time.

        :param velocity_scale: multiplies every velocity (result kept in 1..127).
        :param channel: replaces the notes' channels when given.
        :param position: where the gesture happened, passed to every event.
        :param source: passed to every event (``"section/gesture/phrase"``).
        """
        if not (isinstance(velocity_scale, (int, float)) and math.isfinite(velocity_scale) and velocity_scale >= 0):
            raise PieceError(f"schedule: velocity_scale must be a number ≥ 0, got {velocity_scale!r}")
        if channel is not None and not 0 <= channel <= 15:
            raise PieceError(f"schedule: channel {channel} is outside 0..15")
        grid = self.quantise_default if quantise == "default" else quantise
        start = self.quantise(at_s, grid) if grid is not None else at_s
        base = self.beats_at(start)
        events = []
        for n in phrase.notes:
            t_on = start if n.onset_beats == 0 else self.seconds_at(base + n.onset_beats)
            t_off = self.seconds_at(base + n.onset_beats + n.duration_beats)
            events.append(
                NoteEvent(
                    t=t_on,
                    pitch=n.pitch,
                    velocity=min(127, max(1, round(n.velocity * velocity_scale))),
                    duration_s=t_off - t_on,
                    channel=n.channel if channel is None else channel,
                    position=position,
                    source=source,
                )
            )
        events.sort(key=lambda e: (e.t, e.pitch))
        return events

    def duration_s(self, phrase: Phrase, at_s: float) -> float:
        """How long ``phrase`` lasts (its ``length_beats``) when it starts at ``at_s``."""
        base = self.beats_at(at_s)
        return self.seconds_at(base + phrase.length_beats) - at_s


def _check_bpm(bpm: float) -> None:
    if isinstance(bpm, bool) or not (isinstance(bpm, (int, float)) and math.isfinite(bpm) and bpm > 0):
        raise PieceError(f"tempo must be a positive number of beats per minute, got {bpm!r}")


@overload
def velocity_from_speed(
    speed_m_s: float, *, slow_m_s: float = ..., fast_m_s: float = ..., quiet: float = ..., loud: float = ...
) -> float: ...
@overload
def velocity_from_speed(
    speed_m_s: npt.ArrayLike, *, slow_m_s: float = ..., fast_m_s: float = ..., quiet: float = ..., loud: float = ...
) -> npt.NDArray[np.float64]: ...
def velocity_from_speed(
    speed_m_s: npt.ArrayLike,
    *,
    slow_m_s: float = 0.2,
    fast_m_s: float = 2.5,
    quiet: float = 0.35,
    loud: float = 1.3,
) -> float | npt.NDArray[np.float64]:
    """A velocity scale from a movement speed: ``quiet`` at or below ``slow_m_s``, ``loud`` at
    or above ``fast_m_s``, in between along the square root of the speed (a sweeping arm is
    not twice as loud as a walking one; the ear hears velocity roughly logarithmically).
    Works element-wise on arrays. NaN speeds (an untracked joint) give ``quiet``."""
    if not 0 <= slow_m_s < fast_m_s:
        raise PieceError(f"velocity_from_speed: need 0 ≤ slow_m_s < fast_m_s, got {slow_m_s}, {fast_m_s}")
    s = np.asarray(speed_m_s, dtype=float)
    s = np.where(np.isfinite(s), s, 0.0)
    x = np.clip(
        (np.sqrt(np.clip(s, 0.0, None)) - np.sqrt(slow_m_s)) / (np.sqrt(fast_m_s) - np.sqrt(slow_m_s)), 0.0, 1.0
    )
    out = quiet + (loud - quiet) * x
    return float(out) if out.ndim == 0 else out
