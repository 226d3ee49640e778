"""``play``: the action that sounds a phrase when a cue fires, and its options (how loud, on
which channel and grid, transposed, with which instrument)."""

from __future__ import annotations

import math
from typing import Any

from kuatro.music.clock import velocity_from_speed
from kuatro.piece.controls import Follow
from kuatro.piece.where import Where, caller, did_you_mean

# What `from ... import *` gives: the names a composer uses, not this module's imports.
__all__ = ["Play"]

_GRID_WORDS = ("beat", "bar")


def _check_grid(value: Any, where: Where) -> None:
    if value is None or value in _GRID_WORDS:
        return
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise where.error(f"quantise is 'beat', 'bar', a positive number of beats, or None, got {value!r}")


class Play:
    """Play a phrase when a cue fires: by name (from ``Piece.phrases``) or a phrase object
    (a ``Phrase``, or stochastic material such as a choice or a Markov chain).

    ``dynamics``: ``"movement"`` takes the loudness from the speed of the gesture's joint
    (``kuatro.music.velocity_from_speed`` between ``slow_m_s`` and ``fast_m_s``); a number is a
    fixed scale of the written velocities (1.0 as written); ``follow(source, to=(lo, hi))``
    reads a continuous source as the phrase starts (the scale it gives, within 0.05..4).
    ``quantise``: the grid the phrase starts on (``"beat"``, ``"bar"``, beats, or None for at
    once); by default the piece's. ``channel`` replaces the notes' MIDI channel; ``transpose``
    moves them by semitones: a whole number, or ``follow(source, to=(lo, hi))`` read as the
    phrase starts (rounded to a semitone: a register that follows the dancers). ``program``
    (General MIDI, 0-based) sets the instrument of the phrase's channel before it sounds.
    ``name`` is what ``stop(name)`` and ``fade(name, s)`` call its notes (default: the phrase's
    name).
    """

    def __init__(
        self,
        phrase: Any,
        *,
        dynamics: str | float = "movement",
        slow_m_s: float = 0.2,
        fast_m_s: float = 2.5,
        channel: int | None = None,
        transpose: int | Follow = 0,
        quantise: Any = "default",
        program: int | None = None,
        name: str | None = None,
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        if name is not None and (not isinstance(name, str) or not name or "/" in name):
            raise self.where.error(f"name= is non-empty text without '/', got {name!r}")
        self.name = name
        if phrase is None or (isinstance(phrase, str) and not phrase):
            raise self.where.error("play() needs a phrase (a name from the piece's phrases, or a phrase)")
        self.phrase = phrase
        if isinstance(dynamics, str) and dynamics != "movement":
            raise self.where.error(
                "dynamics is 'movement', a velocity scale or follow(...), got "
                f"{dynamics!r}{did_you_mean(dynamics, ['movement'])}"
            )
        if (
            dynamics != "movement"
            and not isinstance(dynamics, Follow)
            and (isinstance(dynamics, bool) or not (isinstance(dynamics, (int, float)) and 0 < dynamics <= 4))
        ):
            raise self.where.error(f"dynamics is 'movement' or a velocity scale (0 < scale ≤ 4), got {dynamics!r}")
        self.dynamics = dynamics
        if not (isinstance(slow_m_s, (int, float)) and isinstance(fast_m_s, (int, float)) and 0 <= slow_m_s < fast_m_s):
            raise self.where.error(f"need 0 <= slow_m_s < fast_m_s, got {slow_m_s!r}, {fast_m_s!r}")
        self.slow_m_s, self.fast_m_s = float(slow_m_s), float(fast_m_s)
        if channel is not None and not (isinstance(channel, int) and 0 <= channel <= 15):
            raise self.where.error(f"channel is 0..15, got {channel!r}")
        self.channel = channel
        if isinstance(transpose, Follow):
            if not all(abs(v) <= 48 for v in transpose.to):
                raise self.where.error(f"transpose=follow(...): to= is semitones within ±48, got {transpose.to!r}")
        elif isinstance(transpose, bool) or not isinstance(transpose, int) or abs(transpose) > 48:
            raise self.where.error(
                f"transpose is a whole number of semitones (within ±48) or follow(...), got {transpose!r}"
            )
        self.transpose = transpose
        if program is not None and (
            isinstance(program, bool) or not isinstance(program, int) or not 0 <= program <= 127
        ):
            raise self.where.error(f"program is a General MIDI program number 0..127, got {program!r}")
        self.program = program
        if quantise != "default":
            _check_grid(quantise, self.where)
        self.quantise = quantise

    @property
    def voice(self) -> str:
        """What its notes are called for ``stop``/``fade``: ``name``, else the phrase's name."""
        return self.name or self.phrase_name

    def plays(self) -> list[Play]:
        """The plays inside this action: itself (``kuatro.piece.actions.Action``'s protocol)."""
        return [self]

    def gestures(self) -> list[Any]:
        return []

    def reset(self) -> None:
        """Nothing to forget (an action's protocol)."""

    def describe(self) -> str:
        """The phrase's name, for the display's list of cues."""
        return self.phrase_name

    def run(self, runtime: Any, fire: Any) -> None:
        """Play it (``kuatro.piece.actions.Runtime``)."""
        runtime.play(fire, self)

    @property
    def phrase_name(self) -> str:
        if isinstance(self.phrase, str):
            return self.phrase
        return str(getattr(self.phrase, "name", "") or type(self.phrase).__name__)

    def followers(self) -> list[Follow]:
        """The continuous sources this play reads when it starts."""
        return [f for f in (self.dynamics, self.transpose) if isinstance(f, Follow)]

    def semitones(self) -> int:
        """The transposition now (a ``follow`` read at its current level; 0 before it has one)."""
        if isinstance(self.transpose, Follow):
            v = self.transpose.value()
            return 0 if math.isnan(v) else int(round(v))
        return self.transpose

    def velocity_scale(self, speed_m_s: float) -> float:
        """How loud, as a scale of the written velocities, for a gesture of this speed."""
        if isinstance(self.dynamics, Follow):
            v = self.dynamics.value()
            return 1.0 if math.isnan(v) else float(min(4.0, max(0.05, v)))
        if self.dynamics != "movement":
            return float(self.dynamics)
        return float(velocity_from_speed(speed_m_s, slow_m_s=self.slow_m_s, fast_m_s=self.fast_m_s))
