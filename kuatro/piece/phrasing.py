"""From a cue's phrase to timed ``NoteEvent``s: resolving stochastic material with the
performance's generator, placing the phrase on the musical grid, and giving each note the
loudness of the movement and the place of the gesture."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import PieceError
from ..music.phrase import DEFAULT_VELOCITY, Phrase
from ..sound import NoteEvent


def realise(source: Any, rng: np.random.Generator) -> Phrase:
    """The phrase to play now: ``source`` itself when it is a ``Phrase``; for stochastic
    material (anything with ``choose(rng)`` or ``generate(rng)``, e.g. ``kuatro.music``'s
    choices and Markov chains), one draw from ``rng``."""
    if isinstance(source, Phrase):
        return source
    for method in ("choose", "generate", "realise", "realize"):
        fn = getattr(source, method, None)
        if callable(fn):
            out = fn(rng)
            if isinstance(out, Phrase):
                return out
            return realise(out, rng)
    if callable(source):
        return realise(source(rng), rng)
    raise PieceError(f"cannot play {source!r}: not a phrase")


def quantised_start(at_s: float, tempo: float, quantise_beats: float) -> float:
    """The first point of the grid of ``quantise_beats`` (at ``tempo``, from performance time
    0) at or after ``at_s``; ``at_s`` itself when ``quantise_beats`` is 0."""
    if quantise_beats <= 0:
        return at_s
    step = quantise_beats * 60.0 / tempo
    k = math.ceil(round(at_s / step, 9))
    return k * step


def schedule_phrase(
    phrase: Phrase,
    *,
    at_s: float,
    tempo: float,
    quantise_beats: float = 0.0,
    velocity: int = DEFAULT_VELOCITY,
    channel: int | None = None,
    transpose: int = 0,
    position: tuple[float, float, float] | None = None,
    source: str = "",
) -> list[NoteEvent]:
    """``NoteEvent``s for ``phrase`` started at ``at_s`` (performance seconds; quantised).

    The movement's ``velocity`` scales the phrase's written dynamics (a note written at the
    default velocity sounds at ``velocity``; accents stay accents). ``channel`` overrides the
    notes' own channel when given.
    """
    start = quantised_start(at_s, tempo, quantise_beats)
    spb = 60.0 / tempo
    scale = velocity / DEFAULT_VELOCITY
    out = []
    for n in phrase.notes:
        pitch = n.pitch + transpose
        if not 0 <= pitch <= 127:
            continue  # transposed out of MIDI's range: silent rather than wrong
        out.append(
            NoteEvent(
                t=start + n.onset_beats * spb, pitch=pitch, velocity=min(127, max(1, round(n.velocity * scale))),
                duration_s=n.duration_beats * spb, channel=n.channel if channel is None else channel,
                position=position, source=source,
            )  # fmt: skip
        )
    return out
