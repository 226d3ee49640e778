"""Music material for pieces: phrases, their notation and transformations, chance, musical time.

    from kuatro.music import phrase, Phrase, MusicalClock, Choice, PhraseMarkov
    opening = phrase("G2+D3+B3 C4*3/2+G2*2+E3*2 B3/2", name="opening")
    events = MusicalClock(bpm=60, beats_per_bar=3).schedule(opening.transpose(2), at_s=now)

Modules: ``note`` (``Note``, the time grid), ``pitch`` (pitch names), ``notation`` (the inline
notation), ``midifile`` (reading scores by bars, writing performances), ``phrase`` (``Phrase``
and its transformations, built on the four before it), ``clock`` (``MusicalClock``,
``velocity_from_speed``), ``stochastic`` (``Choice``, ``MarkovChain``, ``PhraseMarkov``),
``scales`` (``scale``, ``chord``: modes, chords, diatonic transposition and inversion),
``patterns`` (``notes``, ``mini``, ``seq``, ``euclid``…: streams of values and note events),
``render`` (``render_wav`` through FluidSynth).
"""

from __future__ import annotations

from kuatro.music.clock import MusicalClock, velocity_from_speed
from kuatro.music.notation import DYNAMICS
from kuatro.music.note import BEAT_GRID, Note
from kuatro.music.patterns import NotePattern, Pattern, mini, notes
from kuatro.music.phrase import Phrase, phrase
from kuatro.music.pitch import parse_pitch, pitch_name
from kuatro.music.render import render_wav
from kuatro.music.scales import Chord, Scale, chord, scale
from kuatro.music.stochastic import Choice, MarkovChain, PhraseMarkov, humanize

__all__ = [
    "BEAT_GRID",
    "DYNAMICS",
    "Choice",
    "Chord",
    "MarkovChain",
    "MusicalClock",
    "Note",
    "NotePattern",
    "Pattern",
    "Phrase",
    "PhraseMarkov",
    "Scale",
    "chord",
    "humanize",
    "mini",
    "notes",
    "parse_pitch",
    "phrase",
    "pitch_name",
    "render_wav",
    "scale",
    "velocity_from_speed",
]
