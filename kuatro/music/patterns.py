"""Patterns: streams of values over time, and the note events they make.

    ostinato = notes(pitch=euclid(3, 8, on=seq(["D3", "A3", "F3"])), duration=0.5, scale=scale("D", "dorian"))
    ostinato.phrase(rng, events=16)            # → a Phrase of 16 events (8 beats)
    drift = notes(pitch=walk("D4", step=2, low="A3", high="D5"), duration=choose({0.5: 3, 1.0: 1}))
    line = mini("d4 [f4 a4] ~ <c5 e5>", step=0.5)  # TidalCycles-like text, one cycle = 2 beats

The protocol, for whoever plays patterns (a cue, a loop, a mapping):

- ``Pattern[T].stream(rng)`` → a fresh ``Iterator[T]``, endless unless the pattern is
  ``finite``. ``rng`` is the performance's ``np.random.Generator`` (or an int seed); the same
  generator state gives the same values. Two calls give two independent runs from the start;
  nothing is kept between them, so a pattern needs no reset.
- ``Pattern.finite`` (the stream ends), ``Pattern.period`` (``N``: value ``i + N`` always equals
  value ``i``; None when random or unknown), ``take(n, rng)``.
- A note pattern (``NotePattern``, from ``notes(...)`` or ``mini(...)``) streams ``Event``s:
  ``pitch`` (a MIDI number, a tuple of them for a chord, or None for a rest),
  ``onset_beats`` (from the stream's start), ``duration_beats`` (to the next event),
  ``length_beats`` (how long it sounds), ``velocity``, ``channel``; ``Event.notes()`` gives
  its ``Note``s. ``NotePattern.phrase(rng, events=N | beats=B)`` is a ``Phrase`` of the first
  events, and calling the pattern, ``pattern(rng)``, is ``phrase(rng)`` with the ``events=``
  it was made with: that is how ``play(pattern)`` plays it today (``kuatro.piece.material``'s
  callable material). ``NotePattern.endless`` says it needs a bound or a loop.
- Any other parameter (a ``play``'s transposition, a mapping's value) takes a value pattern
  by drawing ``next(stream)`` each time it needs a value.

Values in patterns are numbers, pitch names (``"D4"``), chords (``chord("Dm7")`` or tuples),
None or ``"~"`` for a rest, or patterns: inside ``seq``/``choose``/``shuffle`` a finite pattern
plays through at each turn, an endless one gives one value per turn and carries on where it
was (so ``seq([60, white(62, 70)])`` alternates 60 and a random note).

The ideas come from isobar (PSequence, PChoice, PWhite, PBrown, PEuclidean), SuperCollider
(Pbind, Pseq, Prand, Pshuf) and TidalCycles' mini-notation; the code is Kuatro's own. A
module of ``kuatro.music`` above ``phrase`` and ``scales``.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from kuatro.errors import PieceError
from kuatro.music.note import DEFAULT_VELOCITY, Note, _beats
from kuatro.music.phrase import Phrase
from kuatro.music.pitch import parse_pitch
from kuatro.music.scales import Chord, Scale, chord

__all__ = [
    "Event",
    "NotePattern",
    "Pattern",
    "choose",
    "euclid",
    "euclidean",
    "mini",
    "notes",
    "seq",
    "series",
    "shuffle",
    "snap",
    "stutter",
    "walk",
    "white",
]

T = TypeVar("T")
Rng = np.random.Generator | int | None
_END = object()
_REST_WORDS = ("~", "r", "rest")


def _generator(rng: Rng) -> np.random.Generator | None:
    if rng is None or isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise PieceError(f"a pattern draws from a numpy Generator or an int seed, got {rng!r}")


def _need(rng: np.random.Generator | None, who: str) -> np.random.Generator:
    if rng is None:
        raise PieceError(
            f"{who} draws at random: pass the performance's generator or a seed (np.random.default_rng(7), or 7)"
        )
    return rng


def _count(value: object, label: str, who: str, *, minimum: int = 1) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise PieceError(f"{who}: {label} is a whole number ≥ {minimum} (or None: endless), got {value!r}")
    return int(value)


def _number(value: Any) -> Any:
    """A value as arithmetic sees it: pitch names → MIDI numbers, chords → tuples."""
    if isinstance(value, str):
        return None if value in _REST_WORDS else parse_pitch(value)
    if isinstance(value, Chord):
        return value.pitches
    return value


def _lcm(*periods: int | None) -> int | None:
    if any(p is None for p in periods):
        return None
    return math.lcm(*(p for p in periods if p is not None))


class Pattern(Generic[T]):
    """A stream of values: ``stream(rng)`` runs it afresh (see the module's protocol)."""

    finite: bool = False
    #: True when the values never depend on chance.
    deterministic: bool = False

    def stream(self, rng: Rng = None) -> Iterator[T]:
        """A fresh run of the pattern, drawing chance from ``rng`` (a Generator or a seed)."""
        return self._stream(_generator(rng))

    def _stream(self, rng: np.random.Generator | None) -> Iterator[T]:
        raise NotImplementedError

    @property
    def period(self) -> int | None:
        """``N`` such that value ``i + N`` equals value ``i`` for every ``i``; None when the
        pattern is random (or its period is not known)."""
        return None

    @property
    def length(self) -> int | None:
        """How many values a finite pattern gives (None: endless, or it depends on chance)."""
        return None

    def take(self, n: int, rng: Rng = None) -> list[T]:
        """The first ``n`` values (fewer if the pattern ends first)."""
        out: list[T] = []
        for value in self.stream(rng):
            if len(out) >= n:
                break
            out.append(value)
        return out

    def limit(self, n: int) -> Pattern[T]:
        """The first ``n`` values, then the end."""
        return _Limit(self, _count(n, "n", "limit") or 1)

    def map(self, f: Callable[[T], Any]) -> Pattern[Any]:
        """``f`` applied to every value."""
        return _Map(self, f)

    def _binary(self, other: Any, op: Callable[[Any, Any], Any], swap: bool = False) -> Pattern[Any]:
        return _Binary(other, self, op) if swap else _Binary(self, other, op)

    def __add__(self, other: Any) -> Pattern[Any]:
        return self._binary(other, operator.add)

    def __radd__(self, other: Any) -> Pattern[Any]:
        return self._binary(other, operator.add, swap=True)

    def __sub__(self, other: Any) -> Pattern[Any]:
        return self._binary(other, operator.sub)

    def __rsub__(self, other: Any) -> Pattern[Any]:
        return self._binary(other, operator.sub, swap=True)

    def __mul__(self, other: Any) -> Pattern[Any]:
        return self._binary(other, operator.mul)

    def __rmul__(self, other: Any) -> Pattern[Any]:
        return self._binary(other, operator.mul, swap=True)


def as_pattern(value: Any) -> Pattern[Any]:
    """A pattern as it is, anything else a constant (one value, endlessly)."""
    return value if isinstance(value, Pattern) else _Constant(value)


class _Constant(Pattern[T]):
    deterministic = True

    def __init__(self, value: T) -> None:
        self.value = value

    def _stream(self, rng: np.random.Generator | None) -> Iterator[T]:
        while True:
            yield self.value

    @property
    def period(self) -> int | None:
        return 1

    def __repr__(self) -> str:
        return repr(self.value)


class _Items:
    """The items of seq/choose/shuffle: a finite pattern plays through, an endless one gives
    one value per turn and carries on (each position has its own run)."""

    def __init__(self, items: Sequence[Any], rng: np.random.Generator | None) -> None:
        self.items, self.rng = items, rng
        self.runs: dict[int, Iterator[Any]] = {}

    def play(self, i: int) -> Iterator[Any]:
        item = self.items[i]
        if not isinstance(item, Pattern):
            yield item
        elif item.finite:
            yield from item._stream(self.rng)
        else:
            run = self.runs.get(i)
            if run is None:
                run = self.runs[i] = item._stream(self.rng)
            for value in run:  # one value, if the run has one left
                yield value
                break


def _turn_length(item: Any) -> int | None:
    """Values one item gives per turn (None: it depends on chance)."""
    if not isinstance(item, Pattern):
        return 1
    return item.length if item.finite else 1


def _items(items: Any, who: str) -> list[Any]:
    if isinstance(items, (str, bytes)) or not isinstance(items, Iterable):
        raise PieceError(f"{who} takes a list of values, got {items!r}")
    out = list(items)
    if not out:
        raise PieceError(f"{who}: nothing to play (an empty list)")
    return out


class _Seq(Pattern[Any]):
    def __init__(self, items: Sequence[Any], repeats: int | None) -> None:
        self.items, self.repeats = list(items), repeats
        self.finite = repeats is not None and all(not isinstance(i, Pattern) or i.finite for i in self.items)
        self.deterministic = all(not isinstance(i, Pattern) or i.deterministic for i in self.items)

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        items = _Items(self.items, rng)
        turn = 0
        while self.repeats is None or turn < self.repeats:
            for i in range(len(self.items)):
                yield from items.play(i)
            turn += 1

    def _cycle(self) -> int | None:
        """Values per turn (None: it depends on chance)."""
        lengths = [_turn_length(i) for i in self.items]
        return None if any(n is None for n in lengths) else sum(n for n in lengths if n is not None)

    @property
    def length(self) -> int | None:
        cycle = self._cycle()
        return None if not self.finite or cycle is None or self.repeats is None else cycle * self.repeats

    @property
    def period(self) -> int | None:
        cycle = self._cycle()
        if cycle is None or self.repeats is not None or not self.deterministic:
            return None
        # A finite item replays the same values at each turn; an endless one advances one value
        # per turn, so the whole repeats once every endless item's period has come round.
        turns = _lcm(*(i.period if isinstance(i, Pattern) and not i.finite else 1 for i in self.items))
        return None if turns is None else cycle * turns

    def __repr__(self) -> str:
        return f"seq({self.items!r}, repeats={self.repeats!r})"


def seq(items: Iterable[Any], *, repeats: int | None = None) -> Pattern[Any]:
    """The items in order, ``repeats`` times (None: for ever). Items may be patterns."""
    return _Seq(_items(items, "seq"), _count(repeats, "repeats", "seq"))


def _draw(rng: np.random.Generator, cumulative: Sequence[float]) -> int:
    u = rng.random() * cumulative[-1]
    for i, c in enumerate(cumulative):
        if u < c:
            return i
    return len(cumulative) - 1


class _Choose(Pattern[Any]):
    def __init__(self, items: list[Any], weights: list[float], events: int | None, repeat: bool) -> None:
        self.items, self.weights, self.events, self.repeat = items, weights, events, repeat
        self.finite = events is not None

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        g = _need(rng, "choose()")
        items = _Items(self.items, g)
        last: int | None = None
        k = 0
        while self.events is None or k < self.events:
            weights = list(self.weights)
            if not self.repeat and last is not None and any(w > 0 for j, w in enumerate(weights) if j != last):
                weights[last] = 0.0
            cumulative = list(np.cumsum(weights))
            last = _draw(g, cumulative)
            for value in items.play(last):
                yield value
                k += 1

    def __repr__(self) -> str:
        return f"choose({dict(zip(map(repr, self.items), self.weights))})"


def choose(
    items: Mapping[Any, float] | Iterable[Any], *, events: int | None = None, repeat: bool = True
) -> Pattern[Any]:
    """A random choice at each turn: among a list (equal chances) or ``{item: weight}``
    (weights ≥ 0). ``events`` turns (None: for ever). ``repeat=False`` never picks the same
    item twice running (``one_of``'s rule)."""
    if isinstance(items, Mapping):
        table = dict(items)
        if not table:
            raise PieceError("choose: nothing to choose from")
        values, weights = list(table), list(table.values())
    else:
        values = _items(items, "choose")
        weights = [1.0] * len(values)
    for v, w in zip(values, weights):
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w < 0:
            raise PieceError(f"choose: the weight of {v!r} is a number ≥ 0, got {w!r}")
    if not any(w > 0 for w in weights):
        raise PieceError("choose: every weight is 0")
    return _Choose(values, [float(w) for w in weights], _count(events, "events", "choose"), bool(repeat))


class _Shuffle(Pattern[Any]):
    def __init__(self, items: list[Any], repeats: int | None) -> None:
        self.items, self.repeats = items, repeats
        self.finite = repeats is not None and all(not isinstance(i, Pattern) or i.finite for i in items)

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        g = _need(rng, "shuffle()")
        items = _Items(self.items, g)
        turn = 0
        while self.repeats is None or turn < self.repeats:
            for i in g.permutation(len(self.items)):
                yield from items.play(int(i))
            turn += 1


def shuffle(items: Iterable[Any], *, repeats: int | None = None) -> Pattern[Any]:
    """The items in a new random order at each turn (each once per turn), ``repeats`` turns."""
    return _Shuffle(_items(items, "shuffle"), _count(repeats, "repeats", "shuffle"))


def _real(value: Any, label: str, who: str) -> float:
    value = _number(value)
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
    ):
        raise PieceError(f"{who}: {label} is a number or a pitch name, got {value!r}")
    return value  # type: ignore[no-any-return]


class _Walk(Pattern[Any]):
    def __init__(
        self, start: float, steps: list[float] | float, low: float | None, high: float | None, events: int | None
    ) -> None:
        self.start, self.steps, self.low, self.high, self.events = start, steps, low, high, events
        self.finite = events is not None
        self.whole = isinstance(start, int) and (
            isinstance(steps, int) or (isinstance(steps, list) and all(isinstance(s, int) for s in steps))
        )

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        g = _need(rng, "walk()")
        x = self.start
        k = 0
        while self.events is None or k < self.events:
            yield x
            k += 1
            if isinstance(self.steps, list):
                step = self.steps[int(g.integers(len(self.steps)))]
            elif self.whole:
                step = int(g.integers(-int(self.steps), int(self.steps) + 1))
            else:
                step = float(g.uniform(-self.steps, self.steps))
            x = self._fold(x + step)

    def _fold(self, x: Any) -> Any:
        # Bounce off the bounds (as a ball off the walls), so the walk never sticks to one.
        lo, hi = self.low, self.high
        for _ in range(64):
            if hi is not None and x > hi:
                x = 2 * hi - x
            elif lo is not None and x < lo:
                x = 2 * lo - x
            else:
                return x
        return min(max(x, lo if lo is not None else x), hi if hi is not None else x)


def walk(start: Any, *, step: Any = 1, low: Any = None, high: Any = None, events: int | None = None) -> Pattern[Any]:
    """A random walk from ``start``: each value moves by a step drawn from ``step`` — a number
    ``k`` (whole: one of −k…k; fractional: uniform in ±k) or a list of steps
    (``[-2, -1, 1, 2]``) — and bounces back off ``low``/``high``. Pitch names are numbers."""
    s = _real(start, "start", "walk")
    if isinstance(step, (list, tuple)):
        steps: list[float] | float = [_real(v, "a step", "walk") for v in step]
        if not steps:
            raise PieceError("walk: step= is an empty list")
    else:
        steps = _real(step, "step", "walk")
        if steps < 0:
            raise PieceError(f"walk: step is ≥ 0, got {step!r}")
    lo = None if low is None else _real(low, "low", "walk")
    hi = None if high is None else _real(high, "high", "walk")
    if lo is not None and hi is not None and lo >= hi:
        raise PieceError(f"walk: need low < high, got {low!r}, {high!r}")
    if (lo is not None and s < lo) or (hi is not None and s > hi):
        raise PieceError(f"walk: start {start!r} is outside low..high")
    return _Walk(s, steps, lo, hi, _count(events, "events", "walk"))


class _White(Pattern[Any]):
    def __init__(self, low: float, high: float, events: int | None) -> None:
        self.low, self.high, self.events = low, high, events
        self.finite = events is not None
        self.whole = isinstance(low, int) and isinstance(high, int)

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        g = _need(rng, "white()")
        k = 0
        while self.events is None or k < self.events:
            yield int(g.integers(self.low, self.high + 1)) if self.whole else float(g.uniform(self.low, self.high))
            k += 1


def white(low: Any, high: Any, *, events: int | None = None) -> Pattern[Any]:
    """Uniform random values from ``low`` to ``high``: whole numbers (both included) when both
    are whole or pitch names, else real numbers in ``[low, high)``."""
    lo, hi = _real(low, "low", "white"), _real(high, "high", "white")
    if lo > hi:
        raise PieceError(f"white: need low ≤ high, got {low!r}, {high!r}")
    return _White(lo, hi, _count(events, "events", "white"))


class _Series(Pattern[Any]):
    def __init__(self, values: list[Any], repeats: int | None) -> None:
        self.values, self.repeats = values, repeats
        self.finite = repeats is not None

    deterministic = True

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        turn = 0
        while self.repeats is None or turn < self.repeats:
            yield from self.values
            turn += 1

    @property
    def period(self) -> int | None:
        return len(self.values) if self.repeats is None else None

    @property
    def length(self) -> int | None:
        return None if self.repeats is None else len(self.values) * self.repeats


def series(start: Any, stop: Any, step: Any = 1, *, repeats: int | None = None) -> Pattern[Any]:
    """``start``, ``start + step``, … up to but not including ``stop`` (as Python's
    ``range``, fractions of a beat allowed), ``repeats`` times (None: for ever)."""
    a, b, d = _real(start, "start", "series"), _real(stop, "stop", "series"), _real(step, "step", "series")
    if d == 0 or (b - a) * d <= 0:
        raise PieceError(f"series({start!r}, {stop!r}, {step!r}) is empty: step must go from start towards stop")
    n = math.ceil((b - a) / d - 1e-9)
    if n > 100_000:
        raise PieceError(f"series: {n} values is too many for one turn")
    whole = all(isinstance(v, int) for v in (a, b, d))
    values = [a + k * d if whole else round(a + k * d, 9) for k in range(n)]
    return _Series(values, _count(repeats, "repeats", "series"))


def euclidean(hits: int, steps: int, rotate: int = 0) -> tuple[bool, ...]:
    """Bjorklund's even spread of ``hits`` onsets over ``steps`` (Toussaint's Euclidean
    rhythms): ``euclidean(3, 8)`` is x..x..x. as True/False; ``rotate`` starts it that many
    steps later (left rotation)."""
    for label, v in (("hits", hits), ("steps", steps), ("rotate", rotate)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise PieceError(f"euclid: {label} is a whole number, got {v!r}")
    if not 0 <= hits <= steps or steps < 1:
        raise PieceError(f"euclid: need 0 ≤ hits ≤ steps and steps ≥ 1, got E({hits},{steps})")
    a: list[list[bool]] = [[True] for _ in range(hits)]
    b: list[list[bool]] = [[False] for _ in range(steps - hits)]
    while len(b) > 1 and a:
        m = min(len(a), len(b))
        a, b = [a[i] + b[i] for i in range(m)], a[m:] if len(a) > m else b[m:]
    flat = tuple(x for group in a + b for x in group)
    r = int(rotate) % steps
    return flat[r:] + flat[:r]


class _Euclid(Pattern[Any]):
    def __init__(self, rhythm: tuple[bool, ...], on: Any, off: Any, repeats: int | None) -> None:
        self.rhythm, self.on, self.off, self.repeats = rhythm, on, off, repeats
        self.finite = repeats is not None
        self.deterministic = as_pattern(on).deterministic and as_pattern(off).deterministic

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        on, off = as_pattern(self.on)._stream(rng), as_pattern(self.off)._stream(rng)
        turn = 0
        while self.repeats is None or turn < self.repeats:
            for hit in self.rhythm:
                value = next(on if hit else off, _END)
                if value is _END:  # a finite on= or off= has run out
                    return
                yield value
            turn += 1

    @property
    def period(self) -> int | None:
        if self.repeats is not None:
            return None
        sources = _lcm(as_pattern(self.on).period, as_pattern(self.off).period)
        return None if sources is None else len(self.rhythm) * sources

    @property
    def length(self) -> int | None:
        return None if self.repeats is None else len(self.rhythm) * self.repeats


def euclid(
    hits: int, steps: int, rotate: int = 0, *, on: Any = 1, off: Any = None, repeats: int | None = None
) -> Pattern[Any]:
    """The Euclidean rhythm E(``hits``, ``steps``) as a pattern: ``on`` at a hit and ``off``
    (default None: a rest) between them. ``on``/``off`` may be patterns: each hit draws the
    next value of ``on`` (``euclid(3, 8, on=seq(["D3", "A3"]))``: an ostinato whose notes move
    on at the hits only). ``rotate`` starts the rhythm later."""
    return _Euclid(euclidean(hits, steps, rotate), on, off, _count(repeats, "repeats", "euclid"))


class _Limit(Pattern[T]):
    finite = True

    def __init__(self, pattern: Pattern[T], n: int) -> None:
        self.pattern, self.n = pattern, n
        self.deterministic = pattern.deterministic

    def _stream(self, rng: np.random.Generator | None) -> Iterator[T]:
        for k, value in enumerate(self.pattern._stream(rng)):
            if k >= self.n:
                return
            yield value

    @property
    def length(self) -> int | None:
        inner = self.pattern.length if self.pattern.finite else self.n
        return None if inner is None else min(inner, self.n)


class _Map(Pattern[Any]):
    def __init__(self, pattern: Pattern[Any], f: Callable[[Any], Any]) -> None:
        self.pattern, self.f = pattern, f
        self.finite = pattern.finite
        self.deterministic = pattern.deterministic

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        return map(self.f, self.pattern._stream(rng))

    @property
    def period(self) -> int | None:
        return self.pattern.period

    @property
    def length(self) -> int | None:
        return self.pattern.length


def _apply(op: Callable[[Any, Any], Any], a: Any, b: Any) -> Any:
    a, b = _number(a), _number(b)
    if a is None or b is None:
        return None  # a rest stays a rest
    if isinstance(a, tuple):
        return tuple(_apply(op, x, b) for x in a)
    if isinstance(b, tuple):
        return tuple(_apply(op, a, y) for y in b)
    return op(a, b)


class _Binary(Pattern[Any]):
    def __init__(self, a: Any, b: Any, op: Callable[[Any, Any], Any]) -> None:
        self.a, self.b, self.op = as_pattern(a), as_pattern(b), op
        self.finite = self.a.finite or self.b.finite
        self.deterministic = self.a.deterministic and self.b.deterministic

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        for x, y in zip(self.a._stream(rng), self.b._stream(rng)):
            yield _apply(self.op, x, y)

    @property
    def period(self) -> int | None:
        return None if self.finite else _lcm(self.a.period, self.b.period)


class _Stutter(Pattern[Any]):
    def __init__(self, pattern: Pattern[Any], times: int) -> None:
        self.pattern, self.times = pattern, times
        self.finite = pattern.finite
        self.deterministic = pattern.deterministic

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Any]:
        for value in self.pattern._stream(rng):
            for _ in range(self.times):
                yield value

    @property
    def period(self) -> int | None:
        p = self.pattern.period
        return None if p is None else p * self.times


def stutter(pattern: Any, times: int = 2) -> Pattern[Any]:
    """Every value of ``pattern`` ``times`` times in a row."""
    return _Stutter(as_pattern(pattern), _count(times, "times", "stutter") or 1)


def snap(pattern: Any, to: Scale, direction: str = "nearest") -> Pattern[Any]:
    """Every pitch of ``pattern`` moved to the nearest note of the scale ``to`` (``Scale.snap``;
    rests and chords too), so a walk or a random choice keeps to the mode."""
    if not isinstance(to, Scale):
        raise PieceError(f"snap: to= is a scale (scale('D', 'dorian')), got {to!r}")
    to.snap(60, direction)  # checks the direction now
    return as_pattern(pattern).map(lambda v: _snap_value(v, to, direction))


def _snap_value(value: Any, s: Scale, direction: str) -> Any:
    v = _pitch_value(value, "snap")
    if v is None:
        return None
    if isinstance(v, tuple):
        return tuple(s.snap(p, direction) for p in v)
    return s.snap(v, direction)


# -- note events ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Event:
    """One event of a note pattern; ``pitch`` None is a rest. Times in beats."""

    pitch: int | tuple[int, ...] | None
    onset_beats: float
    duration_beats: float
    length_beats: float
    velocity: int = DEFAULT_VELOCITY
    channel: int = 0

    @property
    def pitches(self) -> tuple[int, ...]:
        if self.pitch is None:
            return ()
        return self.pitch if isinstance(self.pitch, tuple) else (self.pitch,)

    def notes(self) -> list[Note]:
        """The event's notes (none for a rest), at its onset."""
        return [Note(p, self.onset_beats, self.length_beats, self.velocity, self.channel) for p in self.pitches]


def _pitch_value(value: Any, who: str) -> int | tuple[int, ...] | None:
    """A pitch value: a MIDI number, a name, a chord (``Chord`` or a tuple), or a rest. Text is
    a pitch name only: ``"G7"`` is the G of octave 7, the chord is ``chord("G7")``."""
    if value is None or (isinstance(value, str) and value.strip().lower() in _REST_WORDS):
        return None
    if isinstance(value, str):
        try:
            return parse_pitch(value)
        except PieceError:
            hint = (
                f": the chord is chord({value!r})" if _is_chord(value) else " (expected e.g. D4, F#3, or ~ for a rest)"
            )
            raise PieceError(f"{who}: {value!r} is not a pitch name{hint}") from None
    if isinstance(value, (Chord, tuple, list)):
        pitches = tuple(_pitch_value(v, who) for v in value)
        if not pitches or any(not isinstance(p, int) for p in pitches):
            raise PieceError(f"{who}: a chord is a list of pitches, got {value!r}")
        return pitches  # type: ignore[return-value]
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise PieceError(f"{who}: a pitch is a MIDI number, a name (D4) or a chord, got {value!r}")
    return int(value)


def _is_chord(text: str) -> bool:
    try:
        chord(text)
    except PieceError:
        return False
    return True


class NotePattern(Pattern[Event]):
    """Note events from one pattern per key (SuperCollider's Pbind), made by ``notes()`` or
    ``mini()``. Each event draws the next value of every key; the stream ends when one does,
    or after ``events``."""

    def __init__(self, base: Pattern[Any] | None, keys: dict[str, Pattern[Any]], events: int | None, name: str) -> None:
        self.base, self.keys, self.events, self.name = base, keys, events, name
        parts = [*keys.values(), *([base] if base is not None else [])]
        self.finite = events is not None or any(p.finite for p in parts)
        self.deterministic = all(p.deterministic for p in parts)

    @property
    def endless(self) -> bool:
        """True when the stream never ends: it needs ``events=``/``beats=`` or a loop."""
        return not self.finite

    @property
    def period(self) -> int | None:
        if self.finite:
            return None
        return _lcm(*(p.period for p in self.keys.values()), *([self.base.period] if self.base is not None else []))

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name else ""
        return f"NotePattern({label}{', '.join(self.keys) or 'mini'})"

    def _stream(self, rng: np.random.Generator | None) -> Iterator[Event]:
        runs = {k: p._stream(rng) for k, p in self.keys.items()}
        base = self.base._stream(rng) if self.base is not None else None
        who = f"notes({self.name!r})" if self.name else "notes()"
        onset = 0.0
        k = 0
        while self.events is None or k < self.events:
            values: dict[str, Any] = {}
            if base is not None:
                values = next(base, None)  # type: ignore[assignment]
                if values is None:
                    return
                values = dict(values)
            # A rest of the base (a "~" of mini text) stays a rest whatever pitch= says.
            rest = base is not None and values.get("pitch") is None
            for key, run in runs.items():
                value = next(run, _END)
                if value is _END:
                    return
                values[key] = value
            event = self._event(values, onset, rest, f"{who}, event {k}")
            yield event
            onset = _beats(onset + event.duration_beats)
            k += 1

    def _event(self, v: dict[str, Any], onset: float, rest: bool, where: str) -> Event:
        duration = v.get("duration", 1.0)
        if (
            isinstance(duration, bool)
            or not isinstance(duration, (int, float, np.integer, np.floating))
            or not (math.isfinite(duration) and duration > 0)
        ):
            raise PieceError(f"{where}: duration is a positive number of beats, got {duration!r}")
        duration = _beats(duration)
        s = v.get("scale")
        if s is not None and not isinstance(s, Scale):
            raise PieceError(f"{where}: scale is a scale (scale('D', 'dorian')), got {s!r}")
        pitch: int | tuple[int, ...] | None
        if rest:
            pitch = None
        elif "degree" in v:
            degree = _number(v["degree"])
            if degree is None:
                pitch = None
            elif isinstance(degree, bool) or not isinstance(degree, (int, np.integer)):
                raise PieceError(f"{where}: a degree is a whole number, got {degree!r}")
            else:
                assert s is not None  # notes() insists on scale= with degree=
                pitch = s.pitch(int(degree))
        else:
            pitch = _pitch_value(v.get("pitch"), where)
            if pitch is not None and s is not None:
                pitch = tuple(s.snap(p) for p in pitch) if isinstance(pitch, tuple) else s.snap(pitch)
        shift = v.get("transpose", 0)
        if isinstance(shift, bool) or not isinstance(shift, (int, np.integer)):
            raise PieceError(f"{where}: transpose is a whole number of semitones, got {shift!r}")
        if pitch is not None and shift:
            pitch = tuple(p + int(shift) for p in pitch) if isinstance(pitch, tuple) else pitch + int(shift)
        for p in () if pitch is None else pitch if isinstance(pitch, tuple) else (pitch,):
            if not 0 <= p <= 127:
                raise PieceError(f"{where}: pitch {p} is outside MIDI's 0..127")
        length = v.get("length")
        length = duration if length is None else _real(length, "length", where)
        if not length > 0:
            raise PieceError(f"{where}: length is a positive number of beats, got {v.get('length')!r}")
        velocity = _real(v.get("velocity", DEFAULT_VELOCITY), "velocity", where)
        channel = v.get("channel", 0)
        if isinstance(channel, bool) or not isinstance(channel, (int, np.integer)) or not 0 <= channel <= 15:
            raise PieceError(f"{where}: channel is 0..15, got {channel!r}")
        # Velocity patterns (a walk, arithmetic) may stray: kept within MIDI's range, as
        # Phrase.scale_velocity does, rather than silencing the event.
        return Event(pitch, onset, duration, _beats(length), int(min(127, max(1, round(velocity)))), int(channel))

    def phrase(
        self, rng: Rng = None, *, events: int | None = None, beats: float | None = None, name: str | None = None
    ) -> Phrase:
        """A ``Phrase`` of the first ``events`` events, or of the events that start within
        ``beats`` (the phrase then lasts ``beats``; notes are cut there), or of the whole
        stream when it ends by itself. :raises PieceError: an endless pattern and no bound."""
        n = _count(events, "events", "phrase")
        if beats is not None and (
            isinstance(beats, bool) or not isinstance(beats, (int, float)) or not (math.isfinite(beats) and beats > 0)
        ):
            raise PieceError(f"phrase: beats is a positive number, got {beats!r}")
        if n is None and beats is None and not self.finite:
            raise PieceError(
                f"{self.name or 'the pattern'} never ends: give it events=N (or phrase(beats=B)), or play it in a loop"
            )
        out: list[Note] = []
        end = 0.0
        for k, ev in enumerate(self.stream(rng)):
            if (n is not None and k >= n) or (beats is not None and ev.onset_beats >= beats - 1e-9):
                break
            for note in ev.notes():
                if beats is not None:
                    note = note._replace(duration_beats=min(note.end_beats, _beats(beats)) - note.onset_beats)
                out.append(note)
            end = max(end, _beats(ev.onset_beats + ev.duration_beats))
        length = _beats(beats) if beats is not None else max([end, *(x.end_beats for x in out)])
        return Phrase(out, length, self.name if name is None else name)

    def __call__(self, rng: Rng = None) -> Phrase:
        """``phrase(rng)``: how a cue plays the pattern (its ``events=``, or to its end)."""
        return self.phrase(rng)


def _key_pattern(key: str, value: Any) -> Pattern[Any]:
    if isinstance(value, Pattern):
        return value
    if key == "pitch" and isinstance(value, str) and len(value.split()) > 1:
        return mini(value).map(lambda e: e.pitch)  # the pitches; the rhythm is duration='s
    if isinstance(value, list):
        return seq(value)
    return _Constant(value)


def notes(
    base: Any = None,
    /,
    *,
    pitch: Any = None,
    degree: Any = None,
    scale: Any = None,
    transpose: Any = None,
    duration: Any = None,
    length: Any = None,
    velocity: Any = None,
    channel: Any = None,
    events: int | None = None,
    name: str = "",
) -> NotePattern:
    """Note events, one key per parameter, each a value or a pattern (a list is ``seq``);
    a key left out (None) takes the base's value, else its default:

    - ``pitch``: MIDI numbers, names (``"D4"``), chords (``chord("Dm7")``, tuples) or rests
      (None, ``"~"``); a text of several words is a sequence in ``mini`` notation;
    - ``degree``: instead of ``pitch``, degrees of ``scale`` (0 its tonic);
    - ``scale``: a ``Scale``; every ``pitch`` is snapped into it;
    - ``transpose``: semitones added last (0); ``duration``: beats to the next event (1);
      ``length``: beats the note sounds (its duration); ``velocity`` (80, kept in 1..127);
      ``channel`` (0..15, default 0);
    - ``events``: how many events (None: until a key's pattern ends); ``name`` for the log.

    ``base`` (positional) is another note pattern, or ``mini`` text, whose events the keys
    given here amend (``notes("d4 f4 a4", velocity=white(50, 90))``).
    """
    given = {
        "pitch": pitch,
        "degree": degree,
        "scale": scale,
        "transpose": transpose,
        "duration": duration,
        "length": length,
        "velocity": velocity,
        "channel": channel,
    }
    base_pattern: Pattern[Any] | None = None
    if isinstance(base, str):
        base = mini(base)
    if isinstance(base, NotePattern):
        base_pattern = base.map(_event_values)
    elif base is not None:
        raise PieceError(f"notes(): the first argument is a note pattern or mini text, got {base!r}")
    keys = {key: _key_pattern(key, value) for key, value in given.items() if value is not None}
    if base_pattern is None and "pitch" not in keys and "degree" not in keys:
        raise PieceError("notes(): give pitch= (or degree= with scale=), or a base pattern")
    if "pitch" in keys and "degree" in keys:
        raise PieceError("notes(): give pitch= or degree=, not both")
    if "degree" in keys and "scale" not in keys:
        raise PieceError("notes(): degree= needs scale= (which scale the degrees count in)")
    if not isinstance(name, str):
        raise PieceError(f"notes(): name is text, got {name!r}")
    return NotePattern(
        base_pattern,
        keys,
        _count(events, "events", "notes"),
        name or (base.name if isinstance(base, NotePattern) else ""),
    )


def _event_values(e: Event) -> dict[str, Any]:
    values = {"pitch": e.pitch, "duration": e.duration_beats, "velocity": e.velocity, "channel": e.channel}
    if e.length_beats != e.duration_beats:  # else the length follows a new duration=
        values["length"] = e.length_beats
    return values


# -- mini-notation ----------------------------------------------------------------------

_TOKEN = re.compile(
    r"\s*(\[|\]|<|>|\||\(|\)|,|!|@|\?|\*|~"  # brackets and operators
    r"|[A-Ga-g](?:##|bb|#|b|♯|♭)?-?\d+(?:\+[A-Ga-g](?:##|bb|#|b|♯|♭)?-?\d+)*"  # a pitch, or a chord of them
    r"|\d+(?:\.\d+)?)"  # a number
)


@dataclass
class _Node:
    kind: str  # "value", "seq" (subdivision), "alt" (<...> one per cycle), "choice" (a|b), "euclid"
    value: Any = None
    children: list[_Node] | None = None
    weight: float = 1.0
    drop: bool = False  # "?": silent half of the time
    euclid: tuple[int, int, int] | None = None


class _MiniParser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens: list[tuple[str, int]] = []
        pos = 0
        while pos < len(text):
            if text[pos:].strip() == "":
                break
            m = _TOKEN.match(text, pos)
            if not m:
                col = len(text) - len(text[pos:].lstrip()) + 1
                raise PieceError(f"mini({text!r}), column {col}: cannot read {text[pos:].split()[0]!r}")
            self.tokens.append((m.group(1), m.start(1) + 1))
            pos = m.end()
        self.i = 0

    def error(self, message: str) -> PieceError:
        col = self.tokens[self.i][1] if self.i < len(self.tokens) else len(self.text) + 1
        return PieceError(f"mini({self.text!r}), column {col}: {message}")

    def peek(self) -> str | None:
        return self.tokens[self.i][0] if self.i < len(self.tokens) else None

    def take(self) -> str:
        tok = self.peek()
        if tok is None:
            raise self.error("the text ends too soon")
        self.i += 1
        return tok

    def number(self, whole: bool = True) -> float:
        tok = self.take()
        if not re.fullmatch(r"\d+(\.\d+)?", tok) or (whole and "." in tok):
            raise self.error(f"expected a {'whole ' if whole else ''}number, got {tok!r}")
        return int(tok) if whole else float(tok)

    def parse(self) -> _Node:
        node = self.sequence(closing=None)
        if self.peek() is not None:
            raise self.error(f"unexpected {self.peek()!r}")
        if node.kind == "choice":
            raise PieceError(f"mini({self.text!r}): put alternatives in brackets, [a b | c d]")
        return node

    def sequence(self, closing: str | None) -> _Node:
        """Terms up to ``closing`` (or the end); ``|`` makes them alternatives."""
        options: list[_Node] = []
        terms: list[_Node] = []
        while self.peek() not in (closing, None):
            if self.peek() == "|":
                self.take()
                if not terms:
                    raise self.error("an alternative before | is empty")
                options.append(_Node("seq", children=terms))
                terms = []
                continue
            terms.extend(self.term())
        if not terms:
            raise self.error("nothing to play" + (f" before {closing!r}" if closing else ""))
        if options:
            options.append(_Node("seq", children=terms))
            return _Node("choice", children=options)
        return _Node("seq", children=terms)

    def term(self) -> list[_Node]:
        tok = self.take()
        if tok == "[":
            node = self.sequence("]")
            self.take()
        elif tok == "<":
            inner = self.sequence(">")
            self.take()
            if inner.kind == "choice":
                raise self.error("| inside <...> is not supported: use [a | b]")
            node = _Node("alt", children=inner.children)
        elif tok == "~":
            node = _Node("value", None)
        elif re.fullmatch(r"\d+(\.\d+)?", tok):
            node = _Node("value", int(tok) if "." not in tok else float(tok))
        elif tok[0].upper() in "ABCDEFG":
            parts = [parse_pitch(p) for p in tok.split("+")]
            node = _Node("value", parts[0] if len(parts) == 1 else tuple(parts))
        else:
            raise self.error(f"unexpected {tok!r}")
        copies = 1
        while self.peek() in ("!", "@", "?", "*", "("):
            mod = self.take()
            if mod == "!":
                copies = int(self.number())
                if copies < 1:
                    raise self.error("!n repeats at least once")
            elif mod == "@":
                node.weight = float(self.number(whole=False))
                if node.weight <= 0:
                    raise self.error("@n is a positive length")
            elif mod == "?":
                node.drop = True
            elif mod == "*":
                k = int(self.number())
                if k < 1:
                    raise self.error("*n plays at least once")
                node = _Node("seq", children=[_copy(node, weight=1.0) for _ in range(k)], weight=node.weight)
            else:
                k = int(self.number())
                if self.take() != ",":
                    raise self.error("expected (hits,steps) or (hits,steps,rotate)")
                n = int(self.number())
                r = 0
                if self.peek() == ",":
                    self.take()
                    r = int(self.number())
                if self.take() != ")":
                    raise self.error("expected ) after (hits,steps[,rotate])")
                if not 0 <= k <= n or n < 1:
                    raise self.error(f"need 0 ≤ hits ≤ steps in ({k},{n})")
                node = _Node("euclid", children=[_copy(node, weight=1.0)], weight=node.weight, euclid=(k, n, r))
        return [node] + [_copy(node) for _ in range(copies - 1)]


def _copy(node: _Node, weight: float | None = None) -> _Node:
    return _Node(
        node.kind, node.value, node.children, node.weight if weight is None else weight, node.drop, node.euclid
    )


def _alternations(node: _Node) -> int:
    """A number of cycles after which every ``<...>`` has come round (their product)."""
    inner = math.prod(_alternations(c) for c in node.children or ())
    return inner * (len(node.children or ()) if node.kind == "alt" else 1)


def _random(node: _Node) -> bool:
    return node.drop or node.kind == "choice" or any(_random(c) for c in node.children or ())


class _Mini(Pattern[dict[str, Any]]):
    def __init__(self, text: str, step: float, repeats: int | None) -> None:
        self.text, self.step, self.repeats = text, step, repeats
        self.tree = _MiniParser(text).parse()
        self.finite = repeats is not None
        self.cycles = _alternations(self.tree)
        self.deterministic = not _random(self.tree)

    def _render(
        self, node: _Node, beats: float, cycle: int, rng: np.random.Generator | None, out: list[tuple[Any, float]]
    ) -> None:
        if node.drop and _need(rng, f"mini({self.text!r}) with ?").random() < 0.5:
            out.append((None, beats))
            return
        kids = node.children or []
        if node.kind == "value":
            out.append((node.value, beats))
        elif node.kind == "seq":
            total = sum(c.weight for c in kids)
            for c in kids:
                self._render(c, beats * c.weight / total, cycle, rng, out)
        elif node.kind == "alt":
            # One child per cycle; a nested <...> counts its own turns (Tidal's rule).
            self._render(kids[cycle % len(kids)], beats, cycle // len(kids), rng, out)
        elif node.kind == "choice":
            g = _need(rng, f"mini({self.text!r}) with |")
            self._render(kids[int(g.integers(len(kids)))], beats, cycle, rng, out)
        else:
            assert node.euclid is not None
            for hit in euclidean(*node.euclid):
                if hit:
                    self._render(kids[0], beats / node.euclid[1], cycle, rng, out)
                else:
                    out.append((None, beats / node.euclid[1]))

    def _stream(self, rng: np.random.Generator | None) -> Iterator[dict[str, Any]]:
        width = self.step * sum(c.weight for c in self.tree.children or [])
        cycle = 0
        while self.repeats is None or cycle < self.repeats:
            out: list[tuple[Any, float]] = []
            self._render(self.tree, width, cycle, rng, out)
            for value, beats in out:
                yield {"pitch": value, "duration": beats}
            cycle += 1

    def _events_in(self, cycles: int) -> int:
        out: list[tuple[Any, float]] = []
        width = self.step * sum(c.weight for c in self.tree.children or [])
        for cycle in range(cycles):
            self._render(self.tree, width, cycle, None, out)
        return len(out)

    @property
    def period(self) -> int | None:
        if self.repeats is not None or not self.deterministic or self.cycles > 1024:
            return None
        return self._events_in(self.cycles)

    @property
    def length(self) -> int | None:
        if self.repeats is None or not self.deterministic:
            return None
        return self._events_in(self.cycles * (self.repeats // self.cycles)) + self._events_in(
            self.repeats % self.cycles
        )


def mini(text: str, *, step: float = 1.0, repeats: int | None = None, name: str = "") -> NotePattern:
    """Note events written as text, after TidalCycles' mini-notation: one *cycle* is the
    text's top-level steps, each ``step`` beats long, played ``repeats`` times (None: for ever).

    - ``d4 f#4 60``: pitches (names or MIDI numbers); ``~`` a rest; ``c4+e4+g4`` a chord;
    - ``[a b c]``: the three share one step; ``a@3``: ``a`` lasts three steps; ``a!3``: three
      steps of ``a``; ``a*3``: ``a`` three times within its step;
    - ``<a b c>``: one of them per cycle, in turn; ``[a | b]``: one at random per cycle;
      ``a?``: silent half of the time; ``a(3,8)``: E(3,8) within the step (``a(3,8,2)`` rotated).

    ``mini("c4 e4 ~ g4")`` is four one-beat events, the third a rest.
    """
    if not isinstance(text, str) or not text.strip():
        raise PieceError(f"mini() takes text like 'c4 e4 ~ g4', got {text!r}")
    step_beats = _real(step, "step", "mini")
    if step_beats <= 0:
        raise PieceError(f"mini: step is a positive number of beats, got {step!r}")
    source = _Mini(text, step_beats, _count(repeats, "repeats", "mini"))
    return NotePattern(source, {}, None, name)
