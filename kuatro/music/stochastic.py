"""Chance, made repeatable: every draw takes an injected ``np.random.Generator``.

    rng = np.random.default_rng(seed)
    pick = Choice({opening: 3, descent: 2, cadence: 1})        # weighted, never twice running
    pick.choose(rng)                                           # → one of the phrases

    chain = MarkovChain.train([[opening, descent, cadence], ...])   # over any states
    chain.choose(rng)                                          # a walk, one state per call
    chain.generate(rng, 8)                                     # or 8 states at once

    melody = PhraseMarkov([descent, ascent, turn], notes=16)   # trained on melodic steps
    melody.generate(rng, start_pitch=50)                       # a new phrase of 16 notes

``choose(rng)`` / ``generate(rng)`` is what a piece's performance calls on stochastic
material, with its own seeded generator (``kuatro.piece``); a generator given at construction
is used when none is passed. The same seed gives the same draws: items are kept in the order
they were given, never in a set's or hash's order.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterable, Mapping, Sequence
from typing import Generic, TypeVar

import numpy as np

from kuatro.errors import PieceError
from kuatro.music.note import DEFAULT_VELOCITY, Note, _beats
from kuatro.music.phrase import Phrase
from kuatro.music.scales import Scale

T = TypeVar("T", bound=Hashable)


def _rng(given: np.random.Generator | None, own: np.random.Generator | None, who: str) -> np.random.Generator:
    if given is not None:
        return given
    if own is None:
        raise PieceError(f"{who}: no random generator (pass one: np.random.default_rng(seed))")
    return own


def _draw(rng: np.random.Generator, weights: Sequence[float]) -> int:
    """Index drawn with probability proportional to ``weights`` (one uniform draw)."""
    total = math.fsum(weights)
    u = rng.random() * total
    acc = 0.0
    for i, w in enumerate(weights):
        acc += w
        if u < acc:
            return i
    return max(i for i, w in enumerate(weights) if w > 0)  # u == total after rounding


class Choice(Generic[T]):
    """Weighted choice without immediate repeats.

    :param weights: ``{item: weight}`` (weights ≥ 0, at least one > 0), or a sequence of items
        with equal weights. Items are phrases, names, anything hashable.
    :param rng: the generator to draw from when ``choose`` gets none.
    :param repeat: allow the same item twice in a row (default False).

    With repeats forbidden, each draw leaves out the previous item and renormalises; when the
    previous item is the only one with weight, it is drawn again (nothing else is possible).
    """

    def __init__(
        self, weights: Mapping[T, float] | Iterable[T], rng: np.random.Generator | None = None, *, repeat: bool = False
    ) -> None:
        table = dict(weights) if isinstance(weights, Mapping) else {item: 1.0 for item in weights}
        if not table:
            raise PieceError("Choice: nothing to choose from")
        for item, w in table.items():
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w < 0:
                raise PieceError(f"Choice: the weight of {item!r} must be a number ≥ 0, got {w!r}")
        if not any(w > 0 for w in table.values()):
            raise PieceError("Choice: every weight is 0")
        self.items: tuple[T, ...] = tuple(table)
        self.weights: tuple[float, ...] = tuple(float(w) for w in table.values())
        self.rng = rng
        self.repeat = repeat
        self.last: T | None = None

    def choose(self, rng: np.random.Generator | None = None) -> T:
        """Draw the next item from ``rng`` (or the generator given at construction)."""
        rng = _rng(rng, self.rng, "Choice")
        weights = list(self.weights)
        if not self.repeat and self.last is not None:
            i = self.items.index(self.last)
            if any(w > 0 for k, w in enumerate(weights) if k != i):
                weights[i] = 0.0
        item = self.items[_draw(rng, weights)]
        self.last = item
        return item

    __call__ = choose

    def take(self, n: int, rng: np.random.Generator | None = None) -> list[T]:
        """``n`` successive draws."""
        return [self.choose(rng) for _ in range(n)]


S = TypeVar("S", bound=Hashable)


class MarkovChain(Generic[S]):
    """A Markov chain of order ``order`` over hashable states, counted from sequences.

    Generation starts from a context that began a training sequence (drawn by how often), then
    draws each state by how often it followed the previous ``order`` states. At a dead end (a
    context only ever seen at the end of a sequence) it starts afresh from a beginning, so
    ``generate(n)`` always returns ``n`` states.
    """

    def __init__(self, order: int = 1, rng: np.random.Generator | None = None) -> None:
        if order < 1:
            raise PieceError(f"MarkovChain: order must be at least 1, got {order}")
        self.order = order
        self.rng = rng
        self.transitions: dict[tuple[S, ...], dict[S, int]] = {}
        self.starts: dict[tuple[S, ...], int] = {}
        self._walk: list[S] = []  # the states of the walk ``choose`` is on
        self._served = 0

    @classmethod
    def train(
        cls, sequences: Iterable[Sequence[S]], order: int = 1, rng: np.random.Generator | None = None
    ) -> MarkovChain[S]:
        """A chain counted from ``sequences``. :raises PieceError: none is long enough."""
        chain: MarkovChain[S] = cls(order, rng)
        for sequence in sequences:
            chain.add(sequence)
        if not chain.starts:
            raise PieceError(f"MarkovChain: no training sequence has {order} state(s) or more")
        return chain

    def add(self, sequence: Sequence[S]) -> None:
        """Count one more training sequence (shorter than ``order`` ones are ignored)."""
        seq = list(sequence)
        k = self.order
        if len(seq) < k:
            return
        start = tuple(seq[:k])
        self.starts[start] = self.starts.get(start, 0) + 1
        for i in range(len(seq) - k):
            successors = self.transitions.setdefault(tuple(seq[i : i + k]), {})
            successors[seq[i + k]] = successors.get(seq[i + k], 0) + 1

    def successors(self, context: Sequence[S]) -> dict[S, int]:
        """How often each state followed ``context`` (its last ``order`` states)."""
        return dict(self.transitions.get(tuple(context[-self.order :]), {}))

    def _start(self, rng: np.random.Generator) -> tuple[S, ...]:
        keys = list(self.starts)
        return keys[_draw(rng, [self.starts[k] for k in keys])]

    def _next(self, out: list[S], rng: np.random.Generator) -> None:
        successors = self.transitions.get(tuple(out[-self.order :]))
        if not successors:
            out.extend(self._start(rng))
            return
        states = list(successors)
        out.append(states[_draw(rng, [successors[s] for s in states])])

    def choose(self, rng: np.random.Generator | None = None) -> S:
        """The next state of an ongoing walk (the first call draws a beginning)."""
        rng = _rng(rng, self.rng, "MarkovChain")
        if not self.starts:
            raise PieceError("MarkovChain: not trained")
        if not self._walk:
            self._walk = list(self._start(rng))
            self._served = 0
        elif self._served >= len(self._walk):
            self._next(self._walk, rng)
        state = self._walk[self._served]
        self._served += 1
        if len(self._walk) > 4 * self.order:  # keep only the context
            drop = len(self._walk) - self.order
            self._walk = self._walk[drop:]
            self._served -= drop
        return state

    def generate(self, rng: np.random.Generator | None = None, n: int = 8, start: Sequence[S] | None = None) -> list[S]:
        """``n`` states of a fresh walk; ``start`` (``order`` states) fixes the beginning."""
        rng = _rng(rng, self.rng, "MarkovChain")
        if not self.starts:
            raise PieceError("MarkovChain: not trained")
        out: list[S] = list(start) if start is not None else list(self._start(rng))
        if start is not None and len(out) < self.order:
            raise PieceError(f"MarkovChain: start needs {self.order} state(s), got {len(out)}")
        while len(out) < n:
            self._next(out, rng)
        return out[:n]


# A melodic step: (interval of the top note from the previous top note, or None at a
# phrase's start / the absolute top pitch in pitch mode; the other notes of the chord as
# offsets below the top; beats to the next onset; durations of the notes, top first).
Step = tuple[int | None, tuple[int, ...], float, tuple[float, ...]]


def phrase_steps(p: Phrase, *, intervals: bool = True, scale: Scale | None = None) -> list[Step]:
    """``p`` as a list of steps, one per onset (see ``PhraseMarkov``). With a ``scale`` the
    pitches count in its degrees (a note outside it as the nearest note of it)."""
    key = (lambda pitch: pitch) if scale is None else (lambda pitch: scale.degree(scale.snap(pitch)))
    groups: dict[float, list[Note]] = {}
    for n in p.notes:
        groups.setdefault(n.onset_beats, []).append(n)
    onsets = sorted(groups)
    steps: list[Step] = []
    previous_top: int | None = None
    for i, onset in enumerate(onsets):
        notes = sorted(groups[onset], key=lambda n: -n.pitch)
        top = key(notes[0].pitch)
        nxt = onsets[i + 1] if i + 1 < len(onsets) else p.length_beats
        move: int | None = top if not intervals else (None if previous_top is None else top - previous_top)
        steps.append(
            (
                move,
                tuple(key(n.pitch) - top for n in notes[1:]),
                _beats(nxt - onset),
                tuple(n.duration_beats for n in notes),
            )
        )
        previous_top = top
    return steps


class PhraseMarkov:
    """A Markov chain over the melodic steps of a set of phrases: new phrases in their idiom.

    Each onset of a training phrase becomes one step: the interval its top note moves by
    (``intervals=True``, transposable; or the absolute pitch), the shape of the chord below it,
    the time to the next onset and the durations. ``generate`` walks the chain, keeping the
    top notes within ``low..high`` by octave folding. The keyword arguments of the constructor
    are the defaults of ``generate``.

    :param notes: onsets (single notes or chords) per generated phrase.
    :param start_pitch: the first top note in interval mode (default: the first top note of
        the first training phrase).
    :param low: lowest top note (inclusive); ``high`` the highest; they must span an octave.
    :param scale: a ``Scale`` to keep to: the chain then learns and walks in its degrees (a
        step of a third stays a third of the mode), so every note it makes is in the scale.
    """

    def __init__(
        self,
        phrases: Iterable[Phrase],
        *,
        order: int = 1,
        intervals: bool = True,
        notes: int = 16,
        start_pitch: int | None = None,
        low: int = 36,
        high: int = 84,
        velocity: int = DEFAULT_VELOCITY,
        channel: int = 0,
        name: str = "markov",
        rng: np.random.Generator | None = None,
        scale: Scale | None = None,
    ) -> None:
        phrases = [p for p in phrases if p.notes]
        if not phrases:
            raise PieceError("PhraseMarkov: no phrase with notes to learn from")
        if high - low < 11:
            raise PieceError(f"PhraseMarkov: low..high must span an octave, got {low}..{high}")
        if scale is not None and not isinstance(scale, Scale):
            raise PieceError(f"PhraseMarkov: scale is a Scale (scale('D', 'minor')), got {scale!r}")
        self.intervals = intervals
        self.scale = scale
        steps = [phrase_steps(p, intervals=intervals, scale=scale) for p in phrases]
        self.chain: MarkovChain[Step] = MarkovChain.train(steps, order=order)
        first = phrases[0]
        self.defaults = {
            "n": notes,
            "start_pitch": start_pitch
            if start_pitch is not None
            else max(n.pitch for n in first.notes if n.onset_beats == first.notes[0].onset_beats),
            "low": low,
            "high": high,
            "velocity": velocity,
            "channel": channel,
            "name": name,
        }
        self.rng = rng

    def generate(
        self,
        rng: np.random.Generator | None = None,
        n: int | None = None,
        *,
        start_pitch: int | None = None,
        low: int | None = None,
        high: int | None = None,
        velocity: int | None = None,
        channel: int | None = None,
        name: str | None = None,
    ) -> Phrase:
        """A new phrase of ``n`` onsets; arguments left out take the constructor's values."""
        rng = _rng(rng, self.rng, "PhraseMarkov")
        d = self.defaults
        n = d["n"] if n is None else n
        top: int = d["start_pitch"] if start_pitch is None else start_pitch
        low = d["low"] if low is None else low
        high = d["high"] if high is None else high
        velocity = d["velocity"] if velocity is None else velocity
        channel = d["channel"] if channel is None else channel
        if high - low < 11:
            raise PieceError(f"PhraseMarkov.generate: low..high must span an octave, got {low}..{high}")
        s = self.scale
        octave = 12
        if s is not None:
            # Everything in degrees of the scale; an octave is len(scale) degrees.
            octave = len(s)
            top, low, high = s.degree(s.snap(top)), s.degree(s.snap(low, "up")), s.degree(s.snap(high, "down"))
        onset = 0.0
        out: list[Note] = []
        for move, shape, step, durations in self.chain.generate(rng, n):
            if self.intervals:
                top = top + (move or 0)
            elif move is not None:
                top = move
            while top > high:
                top -= octave
            while top < low:
                top += octave
            for offset, duration in zip((0, *shape), durations):
                pitch = top + offset if s is None else _degree_pitch(s, top + offset)
                if pitch is not None and 0 <= pitch <= 127:
                    out.append(Note(pitch, onset, duration, velocity, channel))
            onset = _beats(onset + step)
        end = max([onset, *(x.onset_beats + x.duration_beats for x in out)])
        return Phrase(out, end, d["name"] if name is None else name)


def _degree_pitch(s: Scale, degree: int) -> int | None:
    """The pitch of a degree, None when it falls outside MIDI (the note is left out)."""
    try:
        return s.pitch(degree)
    except PieceError:
        return None


def humanize(p: Phrase, rng: np.random.Generator, *, timing_beats: float = 0.02, velocity: float = 6.0) -> Phrase:
    """Small random deviations: onsets by a normal of ``timing_beats`` (never before 0),
    velocities by a normal of ``velocity`` (kept in 1..127). Durations unchanged."""
    k = len(p.notes)
    dt = rng.normal(0.0, timing_beats, k) if timing_beats > 0 else np.zeros(k)
    dv = rng.normal(0.0, velocity, k) if velocity > 0 else np.zeros(k)
    notes = [
        n._replace(
            onset_beats=max(0.0, n.onset_beats + float(a)), velocity=int(min(127, max(1, round(n.velocity + float(b)))))
        )
        for n, a, b in zip(p.notes, dt, dv)
    ]
    end = max([p.length_beats, *(n.onset_beats + n.duration_beats for n in notes)])
    return Phrase(notes, end, p.name)
