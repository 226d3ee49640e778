"""Chance, made repeatable: every draw takes an injected ``np.random.Generator``.

    rng = np.random.default_rng(seed)
    pick = Choice({opening: 3, descent: 2, cadence: 1}, rng)   # weighted, never twice running
    pick()                                                     # → one of the phrases

    chain = MarkovChain.train([["opening", "descent", "cadence"], ...])   # over any states
    chain.generate(8, rng)

    melody = PhraseMarkov([descent, ascent, turn])             # trained on melodic steps
    melody.generate(16, rng, start_pitch=50)                   # a new phrase of 16 notes

The same seed gives the same draws: items are kept in the order they were given, never in a
set's or hash's order.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterable, Mapping, Sequence
from typing import Generic, TypeVar

import numpy as np

from ..errors import PieceError
from .phrase import DEFAULT_VELOCITY, Note, Phrase, _beats

T = TypeVar("T", bound=Hashable)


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
    :param rng: the generator to draw from.
    :param repeat: allow the same item twice in a row (default False).

    With repeats forbidden, each draw leaves out the previous item and renormalises; when the
    previous item is the only one with weight, it is drawn again (nothing else is possible).
    """

    def __init__(self, weights: Mapping[T, float] | Iterable[T], rng: np.random.Generator, *, repeat: bool = False) -> None:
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

    def __call__(self) -> T:
        """Draw the next item."""
        weights = list(self.weights)
        if not self.repeat and self.last is not None:
            i = self.items.index(self.last)
            if any(w > 0 for k, w in enumerate(weights) if k != i):
                weights[i] = 0.0
        item = self.items[_draw(self.rng, weights)]
        self.last = item
        return item

    next = __call__

    def take(self, n: int) -> list[T]:
        """``n`` successive draws."""
        return [self() for _ in range(n)]


S = TypeVar("S", bound=Hashable)


class MarkovChain(Generic[S]):
    """A Markov chain of order ``order`` over hashable states, counted from sequences.

    Generation starts from a context that began a training sequence (drawn by how often), then
    draws each state by how often it followed the previous ``order`` states. At a dead end (a
    context only ever seen at the end of a sequence) it starts afresh from a beginning, so
    ``generate(n)`` always returns ``n`` states.
    """

    def __init__(self, order: int = 1) -> None:
        if order < 1:
            raise PieceError(f"MarkovChain: order must be at least 1, got {order}")
        self.order = order
        self.transitions: dict[tuple[S, ...], dict[S, int]] = {}
        self.starts: dict[tuple[S, ...], int] = {}

    @classmethod
    def train(cls, sequences: Iterable[Sequence[S]], order: int = 1) -> MarkovChain[S]:
        chain: MarkovChain[S] = cls(order)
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

    def generate(self, n: int, rng: np.random.Generator, start: Sequence[S] | None = None) -> list[S]:
        """``n`` states; ``start`` (``order`` states) fixes the beginning."""
        if not self.starts:
            raise PieceError("MarkovChain: not trained")
        out: list[S] = list(start) if start is not None else list(self._start(rng))
        if start is not None and len(out) < self.order:
            raise PieceError(f"MarkovChain: start needs {self.order} state(s), got {len(out)}")
        while len(out) < n:
            successors = self.transitions.get(tuple(out[-self.order :]))
            if not successors:
                out.extend(self._start(rng))
                continue
            states = list(successors)
            out.append(states[_draw(rng, [successors[s] for s in states])])
        return out[:n]


# A melodic step: (interval of the top note from the previous top note, or None at a
# phrase's start / the absolute top pitch in pitch mode; the other notes of the chord as
# offsets below the top; beats to the next onset; durations of the notes, top first).
Step = tuple[int | None, tuple[int, ...], float, tuple[float, ...]]


def phrase_steps(p: Phrase, *, intervals: bool = True) -> list[Step]:
    """``p`` as a list of steps, one per onset (see ``PhraseMarkov``)."""
    groups: dict[float, list[Note]] = {}
    for n in p.notes:
        groups.setdefault(n.onset_beats, []).append(n)
    onsets = sorted(groups)
    steps: list[Step] = []
    previous_top: int | None = None
    for i, onset in enumerate(onsets):
        notes = sorted(groups[onset], key=lambda n: -n.pitch)
        top = notes[0].pitch
        nxt = onsets[i + 1] if i + 1 < len(onsets) else p.length_beats
        move: int | None = top if not intervals else (None if previous_top is None else top - previous_top)
        steps.append((move, tuple(n.pitch - top for n in notes[1:]), _beats(nxt - onset), tuple(n.duration_beats for n in notes)))
        previous_top = top
    return steps


class PhraseMarkov:
    """A Markov chain over the melodic steps of a set of phrases: new phrases in their idiom.

    Each onset of a training phrase becomes one step: the interval its top note moves by
    (``intervals=True``, transposable; or the absolute pitch), the shape of the chord below it,
    the time to the next onset and the durations. ``generate`` walks the chain, keeping the
    melody within ``low..high`` by octave folding.
    """

    def __init__(self, phrases: Iterable[Phrase], *, order: int = 1, intervals: bool = True) -> None:
        self.intervals = intervals
        phrases = list(phrases)
        sequences = [phrase_steps(p, intervals=intervals) for p in phrases]
        self.chain: MarkovChain[Step] = MarkovChain.train([s for s in sequences if s], order=order)

    def generate(
        self,
        n: int,
        rng: np.random.Generator,
        *,
        start_pitch: int | None = None,
        low: int = 36,
        high: int = 84,
        velocity: int = DEFAULT_VELOCITY,
        channel: int = 0,
        name: str = "markov",
    ) -> Phrase:
        """A phrase of ``n`` onsets (single notes or chords).

        :param start_pitch: the first top note in interval mode (default: the middle of
            ``low..high``).
        :param low: lowest top note (inclusive); ``high`` the highest; ``high - low ≥ 11``.
        """
        if high - low < 11:
            raise PieceError(f"PhraseMarkov.generate: low..high must span an octave, got {low}..{high}")
        steps = self.chain.generate(n, rng)
        top = start_pitch if start_pitch is not None else (low + high) // 2
        onset = 0.0
        notes: list[Note] = []
        for move, shape, step, durations in steps:
            if self.intervals:
                top = top + (move or 0)
            else:
                top = int(move) if move is not None else top
            while top > high:
                top -= 12
            while top < low:
                top += 12
            for offset, duration in zip((0, *shape), durations):
                pitch = top + offset
                if 0 <= pitch <= 127:
                    notes.append(Note(pitch, onset, duration, velocity, channel))
            onset = _beats(onset + step)
        end = max([onset, *(x.onset_beats + x.duration_beats for x in notes)])
        return Phrase(notes, end, name)


def humanize(p: Phrase, rng: np.random.Generator, *, timing_beats: float = 0.02, velocity: float = 6.0) -> Phrase:
    """Small random deviations: onsets by a normal of ``timing_beats`` (never before 0),
    velocities by a normal of ``velocity`` (kept in 1..127). Durations unchanged."""
    k = len(p.notes)
    dt = rng.normal(0.0, timing_beats, k) if timing_beats > 0 else np.zeros(k)
    dv = rng.normal(0.0, velocity, k) if velocity > 0 else np.zeros(k)
    notes = [
        n._replace(onset_beats=max(0.0, n.onset_beats + float(a)), velocity=int(min(127, max(1, round(n.velocity + float(b))))))
        for n, a, b in zip(p.notes, dt, dv)
    ]
    end = max([p.length_beats, *(n.onset_beats + n.duration_beats for n in notes)])
    return Phrase(notes, end, p.name)
