"""Stochastic material for cues, drawn from the performance's own generator.

A piece script is loaded before anyone knows the seed, so its chance operations are
descriptions: ``one_of(...)``, ``markov(...)``, ``humanized(...)``. At each trigger the
performance realises them with its ``np.random.Generator`` (seeded by ``--seed``): the same
seed gives the same draws, another seed another performance.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from kuatro.music.phrase import Phrase
from kuatro.music.scales import Scale
from kuatro.music.scales import scale as make_scale
from kuatro.music.stochastic import Choice, PhraseMarkov, humanize
from kuatro.piece.play import endless
from kuatro.piece.where import Where, caller

Lookup = Callable[[str], Phrase]
_ENDLESS = (
    "{verb}(): a note pattern in it never ends, and what it chooses plays to its end: give it events=N "
    "(notes(..., events=16))"
)


class Material:
    """Something a cue can play that becomes a ``Phrase`` only when it is played."""

    name: str = ""
    where: Where

    def realise(self, rng: np.random.Generator, lookup: Lookup) -> Phrase:
        raise NotImplementedError

    def names(self) -> list[str]:
        """The phrase names it refers to (checked when the piece loads)."""
        return []

    def reset(self) -> None:
        """Forget what was drawn before (a new performance begins)."""


def realise(source: Any, rng: np.random.Generator, lookup: Lookup) -> Phrase:
    """The phrase to play now from ``source``: a ``Phrase``, a phrase name, ``Material``, or a
    callable ``f(rng) -> phrase``."""
    if isinstance(source, Phrase):
        return source
    if isinstance(source, str):
        return lookup(source)
    if isinstance(source, Material):
        return source.realise(rng, lookup)
    if callable(source):
        return realise(source(rng), rng, lookup)
    raise TypeError(f"cannot play {source!r}: not a phrase")


class OneOf(Material):
    """A weighted choice among phrases (or phrase names, or other material), never the same
    twice running unless ``repeat`` (``kuatro.music.Choice``)."""

    def __init__(
        self,
        items: Mapping[Any, float] | Iterable[Any],
        *,
        repeat: bool = False,
        name: str = "",
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        table = dict(items) if isinstance(items, Mapping) else {item: 1.0 for item in items}
        if not table:
            raise self.where.error("one_of() needs something to choose from")
        for item in table:
            if endless(item):
                raise self.where.error(_ENDLESS.format(verb="one_of"))
        try:
            self._choice: Choice[Any] = Choice(table, repeat=repeat)  # validates the weights now
        except Exception as e:
            raise self.where.error(str(e)) from None
        self.table = table
        self.repeat = repeat
        self.name = name

    def realise(self, rng: np.random.Generator, lookup: Lookup) -> Phrase:
        return realise(self._choice.choose(rng), rng, lookup)

    def reset(self) -> None:
        self._choice.last = None
        for item in self.table:
            if isinstance(item, Material):
                item.reset()

    def names(self) -> list[str]:
        out: list[str] = []
        for item in self.table:
            if isinstance(item, str):
                out.append(item)
            elif isinstance(item, Material):
                out.extend(item.names())
        return out


class Markov(Material):
    """A new phrase of exactly ``notes`` notes in the idiom of ``phrases``
    (``kuatro.music.PhraseMarkov`` over their melodic steps) at each trigger; with ``scale``
    (a ``Scale`` or its name, ``"D minor"``) learnt and walked in the scale's degrees, so that
    every note is in it."""

    def __init__(
        self,
        phrases: Iterable[Phrase],
        *,
        notes: int = 8,
        start_pitch: int | None = None,
        low: int = 36,
        high: int = 84,
        order: int = 1,
        scale: Scale | str | None = None,
        name: str = "markov",
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        phrases = list(phrases)
        if not phrases or not all(isinstance(p, Phrase) for p in phrases):
            raise self.where.error("markov() learns from a list of phrases")
        if not (isinstance(notes, int) and notes > 0):
            raise self.where.error(f"markov(): notes is a positive whole number, got {notes!r}")
        if high - low < 11:
            raise self.where.error(f"markov(): low..high must span an octave, got {low}..{high}")
        try:
            if isinstance(scale, str):
                scale = make_scale(scale)
            self.model = PhraseMarkov(
                phrases, order=order, notes=notes, start_pitch=start_pitch, low=low, high=high, name=name, scale=scale
            )
        except Exception as e:
            raise self.where.error(f"markov(): {e}") from None
        self.scale = scale
        self.notes, self.start_pitch, self.low, self.high, self.name = notes, start_pitch, low, high, name

    def realise(self, rng: np.random.Generator, lookup: Lookup) -> Phrase:
        # ``notes`` counts notes, as a composer does: the chain's onsets can be chords, so the
        # phrase keeps its first ``notes`` notes in time order (a chord that would overflow keeps
        # its top notes).
        p = self.model.generate(rng=rng)
        if len(p.notes) <= self.notes:
            return p
        kept = sorted(p.notes, key=lambda n: (n.onset_beats, -n.pitch))[: self.notes]
        end = max(n.onset_beats + n.duration_beats for n in kept)
        return Phrase(sorted(kept, key=lambda n: (n.onset_beats, n.pitch)), end, p.name)


class Humanized(Material):
    """``material`` with small random deviations of timing and loudness each time it plays."""

    def __init__(
        self, material: Any, *, timing_beats: float = 0.02, velocity: float = 6.0, where: Where | None = None
    ) -> None:
        self.where = where or caller()
        if endless(material):
            raise self.where.error(_ENDLESS.format(verb="humanized"))
        self.material, self.timing_beats, self.velocity = material, timing_beats, velocity
        self.name = material if isinstance(material, str) else getattr(material, "name", "")

    def realise(self, rng: np.random.Generator, lookup: Lookup) -> Phrase:
        p = realise(self.material, rng, lookup)
        return humanize(p, rng, timing_beats=self.timing_beats, velocity=self.velocity)

    def reset(self) -> None:
        if isinstance(self.material, Material):
            self.material.reset()

    def names(self) -> list[str]:
        if isinstance(self.material, str):
            return [self.material]
        return self.material.names() if isinstance(self.material, Material) else []
