"""``play``: the action that sounds a phrase when a cue fires, and its options (how loud, on
which channel and grid, transposed, with which instrument)."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from kuatro.errors import KuatroError
from kuatro.music.clock import velocity_from_speed
from kuatro.music.patterns import NotePattern, Pattern
from kuatro.piece.controls import Follow
from kuatro.piece.where import Where, caller, did_you_mean

# What `from ... import *` gives: the names a composer uses, not this module's imports.
__all__ = ["Play"]


def endless(material: Any) -> bool:
    """Whether ``material`` is a note pattern that never ends by itself (``NotePattern.endless``)."""
    return isinstance(material, NotePattern) and material.endless


def endless_error(phrase: Any, material: Any, where: Where, verb: str = "play") -> KuatroError:
    """The mistake of playing an endless note pattern once: what to write instead."""
    label = repr(phrase) if isinstance(phrase, str) else "notes(...)"
    what = (
        f"the pattern {phrase!r}"
        if isinstance(phrase, str)
        else (f"the pattern {material.name!r}" if material.name else "this note pattern")
    )
    return where.error(
        f"{verb}({label}): {what} never ends, and a cue plays a phrase to its end: give it events=N "
        f"(notes(..., events=16)), or write loop({label}) to play it on through the section, or hold({label}) to "
        "play it while the gesture is held"
    )


_GRID_WORDS = ("beat", "bar")


def _check_grid(value: Any, where: Where) -> None:
    if value is None or value in _GRID_WORDS:
        return
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise where.error(f"quantise is 'beat', 'bar', a positive number of beats, or None, got {value!r}")


def _dynamics(value: Any, where: Where, prefix: str) -> Any:
    if isinstance(value, str) and value != "movement":
        raise where.error(
            f"{prefix}dynamics is 'movement', a velocity scale or follow(...), got "
            f"{value!r}{did_you_mean(value, ['movement'])}"
        )
    if (
        value != "movement"
        and not isinstance(value, Follow)
        and (isinstance(value, bool) or not (isinstance(value, (int, float)) and 0 < value <= 4))
    ):
        raise where.error(f"{prefix}dynamics is 'movement' or a velocity scale (0 < scale ≤ 4), got {value!r}")
    return value


def _speed(what: str) -> Any:
    def check(value: Any, where: Where, prefix: str) -> float:
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise where.error(f"{prefix}{what} is a speed in m/s, zero or more, got {value!r}")
        return float(value)

    return check


def _check_speeds(slow: Any, fast: Any, where: Where, prefix: str) -> None:
    if isinstance(slow, Pattern) or isinstance(fast, Pattern):
        return  # drawn at each firing, checked then
    if not (isinstance(slow, (int, float)) and isinstance(fast, (int, float)) and 0 <= slow < fast):
        raise where.error(f"{prefix}need 0 <= slow_m_s < fast_m_s, got {slow!r}, {fast!r}")


def _channel(value: Any, where: Where, prefix: str) -> int | None:
    if value is not None and (isinstance(value, bool) or not (isinstance(value, int) and 0 <= value <= 15)):
        raise where.error(f"{prefix}channel is 0..15, got {value!r}")
    return value


def _transpose(value: Any, where: Where, prefix: str) -> int | Follow:
    if isinstance(value, Follow):
        if not all(abs(v) <= 48 for v in value.to):
            raise where.error(f"{prefix}transpose=follow(...): to= is semitones within ±48, got {value.to!r}")
    elif isinstance(value, bool) or not isinstance(value, int) or abs(value) > 48:
        raise where.error(
            f"{prefix}transpose is a whole number of semitones (within ±48) or follow(...), got {value!r}"
        )
    return value


def _program(value: Any, where: Where, prefix: str) -> int | None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 127):
        raise where.error(f"{prefix}program is a General MIDI program number 0..127, got {value!r}")
    return value


def _quantise(value: Any, where: Where, prefix: str) -> Any:
    if value != "default":
        if prefix:
            try:
                _check_grid(value, where)
            except KuatroError as e:
                raise where.error(prefix + str(e).removeprefix(f"{where}: ")) from None
        else:
            _check_grid(value, where)
    return value


_CHECKS: dict[str, Callable[[Any, Where, str], Any]] = {
    "dynamics": _dynamics,
    "slow_m_s": _speed("slow_m_s"),
    "fast_m_s": _speed("fast_m_s"),
    "channel": _channel,
    "transpose": _transpose,
    "quantise": _quantise,
    "program": _program,
}
#: The parameters of ``play()`` that a composer sets, each possibly a pattern.
PARAMETERS: tuple[str, ...] = tuple(_CHECKS)
#: What a rest (None, "~") drawn from a parameter's pattern gives: the parameter's default.
PATTERN_DEFAULTS: dict[str, Any] = {
    "dynamics": "movement",
    "slow_m_s": 0.2,
    "fast_m_s": 2.5,
    "channel": None,
    "transpose": 0,
    "quantise": None,  # at once, as quantise=None
    "program": None,
}
_REST_WORDS = ("~", "r", "rest")


class Play:
    """Play a phrase when a cue fires: by name (from ``Piece.phrases``) or a phrase object
    (a ``Phrase``, a note pattern with ``events=``, or stochastic material such as a choice or
    a Markov chain).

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

    Every parameter of ``PATTERNED`` may instead be a value pattern (``seq``, ``choose``,
    ``walk``, ...): the performance draws its next value at each firing (a loop: at each turn),
    from a stream of the cue's own seeded from the performance's seed; a finite pattern starts
    again when it ends, and a rest (None, ``"~"``) is the parameter's default. ``patterns``
    holds them; ``drawn(values)`` is the play with drawn values in their place. The values a
    pattern without chance gives are checked when the script loads.
    """

    #: The parameters that take a pattern (``PATTERN_DEFAULTS``: what a rest in it gives).
    PATTERNED = PARAMETERS  # (every one: the same names as ``PARAMETERS``)

    def __init__(
        self,
        phrase: Any,
        *,
        dynamics: str | float | Follow | Pattern[Any] = "movement",
        slow_m_s: float | Pattern[Any] = 0.2,
        fast_m_s: float | Pattern[Any] = 2.5,
        channel: int | Pattern[Any] | None = None,
        transpose: int | Follow | Pattern[Any] = 0,
        quantise: Any = "default",
        program: int | Pattern[Any] | None = None,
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
        given = {
            "dynamics": dynamics,
            "slow_m_s": slow_m_s,
            "fast_m_s": fast_m_s,
            "channel": channel,
            "transpose": transpose,
            "quantise": quantise,
            "program": program,
        }
        #: The parameters given as patterns, drawn at each firing (``drawn``).
        self.patterns: dict[str, Pattern[Any]] = {k: v for k, v in given.items() if isinstance(v, Pattern)}
        for param, pattern in self.patterns.items():
            if isinstance(pattern, NotePattern):
                raise self.where.error(
                    f"{param}= takes a value pattern (seq, choose, walk, ...), not a note pattern: notes(...) and "
                    "mini(...) are phrases to play"
                )
        for param, value in given.items():
            if param not in self.patterns:
                setattr(self, param, _CHECKS[param](value, self.where, ""))
            else:
                setattr(self, param, value)
        _check_speeds(self.slow_m_s, self.fast_m_s, self.where, "")
        self._check_patterns()

    def _check_patterns(self) -> None:
        """The values of the patterns that involve no chance, checked now (the first turn of
        each: a period, a finite pattern's length, else the first 64), kept in ``known``."""
        #: parameter → the values its chance-free pattern gives, as checked (``drawn``).
        self.known: dict[str, list[Any]] = {}
        for param, pattern in self.patterns.items():
            if not pattern.deterministic:
                continue
            n = min(256, pattern.period or pattern.length or 64)
            try:
                values = pattern.take(n)
            except KuatroError as e:
                raise self.where.error(f"{param}=: {e}") from None
            self.known[param] = [
                getattr(self.drawn({param: value}, what=f"{param}=: value {k + 1} of the pattern, {value!r}: "), param)
                for k, value in enumerate(values)
            ]

    def drawn(self, values: dict[str, Any], *, what: str = "") -> Play:
        """This play with ``values`` (drawn from its patterns) in their place, each checked as
        a written value would be (a rest is the parameter's default; a real number of
        semitones is rounded). :raises PieceError: a value the parameter cannot take."""
        out = copy.copy(self)
        out.patterns, out.known = {}, {}
        for param, value in values.items():
            if isinstance(value, np.generic):
                value = value.item()
            if value is None or (isinstance(value, str) and value in _REST_WORDS):
                value = PATTERN_DEFAULTS[param]
            prefix = what or f"{param}= drew {value!r}: "
            if isinstance(value, Follow):
                raise self.where.error(f"{prefix}a pattern gives numbers (a follow(...) is given to {param}= itself)")
            if param == "transpose" and isinstance(value, float) and math.isfinite(value):
                value = int(round(value))
            setattr(out, param, _CHECKS[param](value, self.where, prefix))
        _check_speeds(out.slow_m_s, out.fast_m_s, self.where, what)
        return out

    def channels(self) -> set[int]:
        """The MIDI channels this play may set its notes on (the phrase's own counts as 0): a
        pattern's known values, or, with chance in it, those a fixed draw of 256 gives (what
        the performance sends each channel's program to before the first note)."""
        if "channel" not in self.patterns:
            return {self.channel or 0}
        values = self.known.get("channel")
        if values is None:
            drawn = self.patterns["channel"].take(256, np.random.default_rng(0))
            values = [v for v in drawn if isinstance(v, (int, np.integer)) and not isinstance(v, bool)]
        return {int(v or 0) for v in values if v is None or 0 <= v <= 15} or {0}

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
