"""Pitch names in scientific pitch notation: ``"C4"`` ↔ 60. A leaf of ``kuatro.music``."""

from __future__ import annotations

import re

from kuatro.errors import PieceError

_STEPS = {"C": 0, "D": 2, "E": 4, "F": 5, "G": 7, "A": 9, "B": 11}
_ALTER = {"": 0, "#": 1, "##": 2, "b": -1, "bb": -2, "♯": 1, "♭": -1}
_NAMES = ("C", "C#", "D", "Eb", "E", "F", "F#", "G", "G#", "A", "Bb", "B")

_PITCH = re.compile(r"([A-Ga-g])(##|bb|#|b|♯|♭)?(-?\d+)")


def parse_pitch(name: str) -> int:
    """``"C4"`` → 60, ``"F#3"`` → 54, ``"Bb-1"`` → 10. :raises PieceError: not a pitch in 0..127."""
    m = _PITCH.fullmatch(name.strip())
    if not m:
        raise PieceError(f"not a pitch name: {name!r} (expected e.g. C4, F#3, Bb2)")
    letter, accidental, octave = m.groups()
    pitch = 12 * (int(octave) + 1) + _STEPS[letter.upper()] + _ALTER[accidental or ""]
    if not 0 <= pitch <= 127:
        raise PieceError(f"pitch {name!r} is outside MIDI's 0..127 (C-1..G9)")
    return pitch


def pitch_name(pitch: int) -> str:
    """60 → ``"C4"``; sharps except E♭ and B♭."""
    return f"{_NAMES[pitch % 12]}{pitch // 12 - 1}"
