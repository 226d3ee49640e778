"""Scales, modes and chords by name; diatonic transposition, inversion and snapping.

    d_dorian = scale("D", "dorian")            # D E F G A B C, degree 0 = D4
    d_dorian.pitch(4)                          # 69: A4, the fifth degree
    d_dorian.snap(parse_pitch("F#4"))          # 65: F4, the nearest note of the mode
    d_dorian.transpose(phrase("D4 F4 A4"), 1)  # E4 G4 B4: a step up *within* the mode
    d_dorian.invert(phrase("D4 F4 A4"), "D4")  # D4 B3 G3: mirrored degree for degree
    chord("Cmaj7/E").pitches                   # (52, 60, 64, 67, 71): E3 under C4 E4 G4 B4

A ``Scale`` is a tonic (a MIDI pitch: degree 0) and the semitones of its degrees within an
octave; it repeats at every octave, so degree ``len(scale)`` is the tonic an octave up and
degree −1 the note below the tonic. Diatonic operations work on degrees, so they keep a melody
inside the mode (a chromatic ``Phrase.transpose(2)`` of D dorian material leaves it). Pitches
outside the scale are refused by ``degree``/``transpose``/``invert`` (``snap`` them first), so
that "transpose by k, then by −k" is always the identity.

A leaf of ``kuatro.music`` beside ``pitch``: it imports ``pitch``, ``note`` and ``phrase``.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import overload

from kuatro.errors import PieceError
from kuatro.music.note import DEFAULT_VELOCITY, Note
from kuatro.music.phrase import Phrase
from kuatro.music.pitch import _ALTER, _NAMES, _STEPS, parse_pitch, pitch_name

__all__ = ["CHORDS", "SCALES", "Chord", "Scale", "chord", "scale"]

# Semitones above the tonic of each degree, in one octave. Names as composers write them;
# ``scale()`` ignores case, spaces, hyphens and underscores.
SCALES: dict[str, tuple[int, ...]] = {
    "major": (0, 2, 4, 5, 7, 9, 11),
    "ionian": (0, 2, 4, 5, 7, 9, 11),
    "dorian": (0, 2, 3, 5, 7, 9, 10),
    "phrygian": (0, 1, 3, 5, 7, 8, 10),
    "lydian": (0, 2, 4, 6, 7, 9, 11),
    "mixolydian": (0, 2, 4, 5, 7, 9, 10),
    "minor": (0, 2, 3, 5, 7, 8, 10),
    "aeolian": (0, 2, 3, 5, 7, 8, 10),
    "natural minor": (0, 2, 3, 5, 7, 8, 10),
    "locrian": (0, 1, 3, 5, 6, 8, 10),
    "harmonic minor": (0, 2, 3, 5, 7, 8, 11),
    "melodic minor": (0, 2, 3, 5, 7, 9, 11),
    "pentatonic": (0, 2, 4, 7, 9),
    "major pentatonic": (0, 2, 4, 7, 9),
    "minor pentatonic": (0, 3, 5, 7, 10),
    "blues": (0, 3, 5, 6, 7, 10),
    "whole tone": (0, 2, 4, 6, 8, 10),
    "octatonic": (0, 2, 3, 5, 6, 8, 9, 11),  # whole step first
    "diminished": (0, 2, 3, 5, 6, 8, 9, 11),
    "half-whole": (0, 1, 3, 4, 6, 7, 9, 10),
    "chromatic": tuple(range(12)),
}

# Chord qualities: the suffix of a chord symbol → semitones above the root. The first
# spelling of each set of intervals is the one ``Scale.chord`` writes in its symbols.
CHORDS: dict[str, tuple[int, ...]] = {
    "": (0, 4, 7),
    "maj": (0, 4, 7),
    "M": (0, 4, 7),
    "m": (0, 3, 7),
    "min": (0, 3, 7),
    "-": (0, 3, 7),
    "dim": (0, 3, 6),
    "°": (0, 3, 6),
    "o": (0, 3, 6),
    "aug": (0, 4, 8),
    "+": (0, 4, 8),
    "sus2": (0, 2, 7),
    "sus4": (0, 5, 7),
    "sus": (0, 5, 7),
    "5": (0, 7),
    "6": (0, 4, 7, 9),
    "m6": (0, 3, 7, 9),
    "7": (0, 4, 7, 10),
    "maj7": (0, 4, 7, 11),
    "M7": (0, 4, 7, 11),
    "Δ7": (0, 4, 7, 11),
    "Δ": (0, 4, 7, 11),
    "m7": (0, 3, 7, 10),
    "min7": (0, 3, 7, 10),
    "-7": (0, 3, 7, 10),
    "m7b5": (0, 3, 6, 10),
    "ø": (0, 3, 6, 10),
    "ø7": (0, 3, 6, 10),
    "dim7": (0, 3, 6, 9),
    "°7": (0, 3, 6, 9),
    "o7": (0, 3, 6, 9),
    "mmaj7": (0, 3, 7, 11),
    "mMaj7": (0, 3, 7, 11),
    "m(maj7)": (0, 3, 7, 11),
    "aug7": (0, 4, 8, 10),
    "+7": (0, 4, 8, 10),
    "7#5": (0, 4, 8, 10),
    "7sus4": (0, 5, 7, 10),
    "add9": (0, 4, 7, 14),
    "madd9": (0, 3, 7, 14),
    "9": (0, 4, 7, 10, 14),
    "maj9": (0, 4, 7, 11, 14),
    "m9": (0, 3, 7, 10, 14),
    "7b9": (0, 4, 7, 10, 13),
    "7#9": (0, 4, 7, 10, 15),
    "11": (0, 4, 7, 10, 14, 17),
    "m11": (0, 3, 7, 10, 14, 17),
    "13": (0, 4, 7, 10, 14, 21),
}
_QUALITY_OF: dict[tuple[int, ...], str] = {}
for _suffix, _intervals in CHORDS.items():
    _QUALITY_OF.setdefault(_intervals, _suffix)

_NOTE_NAME = re.compile(r"([A-Ga-g])(##|bb|#|b|♯|♭)?")
_CHORD = re.compile(r"([A-G])(##|bb|#|b|♯|♭)?([^/]*)(?:/([A-G])(##|bb|#|b|♯|♭)?)?")


def _key(name: str) -> str:
    return re.sub(r"[\s_-]+", " ", name.strip().lower())


_SCALE_KEYS = {_key(n): n for n in SCALES}


def _tonic(tonic: int | str) -> int:
    """A tonic as a MIDI pitch: 62, ``"D4"``, or ``"D"`` (octave 4)."""
    if isinstance(tonic, bool):
        raise PieceError(f"a tonic is a pitch name (D, F#3) or a MIDI number, got {tonic!r}")
    if isinstance(tonic, int):
        if not 0 <= tonic <= 127:
            raise PieceError(f"tonic {tonic} is outside MIDI's 0..127")
        return tonic
    if isinstance(tonic, str):
        m = _NOTE_NAME.fullmatch(tonic.strip())
        if m:  # no octave: the one of middle C
            return 60 + _STEPS[m.group(1).upper()] + _ALTER[m.group(2) or ""]
        return parse_pitch(tonic)
    raise PieceError(f"a tonic is a pitch name (D, F#3) or a MIDI number, got {tonic!r}")


def _pitch_of(value: int | str, who: str) -> int:
    if isinstance(value, str):
        return parse_pitch(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise PieceError(f"{who}: a pitch is a MIDI number or a name like D4, got {value!r}")
    return value


@dataclass(frozen=True)
class Scale:
    """A scale or mode: ``tonic`` (the MIDI pitch of degree 0) and ``steps`` (semitones above
    the tonic of each degree within the octave, from 0, rising, below 12). Made by ``scale()``.
    """

    tonic: int
    steps: tuple[int, ...]
    name: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        s = self.steps
        if not s or s[0] != 0 or any(b <= a for a, b in zip(s, s[1:])) or s[-1] >= 12:
            raise PieceError(f"a scale's steps rise from 0 within an octave, got {s!r}")

    def __len__(self) -> int:
        return len(self.steps)

    def __repr__(self) -> str:
        return f"Scale({self.name or self.steps!r}, tonic={pitch_name(self.tonic)})"

    @property
    def pitch_classes(self) -> frozenset[int]:
        """The pitch classes (0 = C … 11 = B) of the scale's notes."""
        return frozenset((self.tonic + s) % 12 for s in self.steps)

    @property
    def names(self) -> tuple[str, ...]:
        """The notes of one octave from the tonic, by name without octave (``D E F G A B C``)."""
        return tuple(_NAMES[(self.tonic + s) % 12] for s in self.steps)

    def __contains__(self, pitch: object) -> bool:
        if isinstance(pitch, str):
            pitch = parse_pitch(pitch)
        return isinstance(pitch, int) and not isinstance(pitch, bool) and pitch % 12 in self.pitch_classes

    def pitch(self, degree: int) -> int:
        """The MIDI pitch of ``degree`` (0 the tonic, ``len(self)`` the tonic an octave up,
        negative below it). :raises PieceError: outside 0..127."""
        octave, k = divmod(int(degree), len(self.steps))
        p = self.tonic + 12 * octave + self.steps[k]
        if not 0 <= p <= 127:
            raise PieceError(f"degree {degree} of {self.name or 'the scale'} is pitch {p}, outside MIDI's 0..127")
        return p

    def degree(self, pitch: int | str) -> int:
        """The degree of a pitch of the scale (``pitch(degree(p)) == p``).

        :raises PieceError: the pitch is not in the scale.
        """
        p = _pitch_of(pitch, "degree")
        octave, rest = divmod(p - self.tonic, 12)
        if rest not in self.steps:
            raise PieceError(
                f"{pitch_name(p)} is not in {self.name or 'the scale'} ({' '.join(self.names)}): snap it first"
            )
        return octave * len(self.steps) + self.steps.index(rest)

    def snap(self, pitch: int | str, direction: str = "nearest") -> int:
        """The scale's note nearest ``pitch`` (``"nearest"``, a tie goes down), or the nearest
        at or above it (``"up"``) or at or below it (``"down"``). A note of the scale is kept."""
        p = _pitch_of(pitch, "snap")
        if direction not in ("nearest", "up", "down"):
            raise PieceError(f"snap: direction is 'nearest', 'up' or 'down', got {direction!r}")
        down = next(q for q in range(p, p - 13, -1) if q % 12 in self.pitch_classes)
        up = next(q for q in range(p, p + 13) if q % 12 in self.pitch_classes)
        if direction == "down" or (direction == "nearest" and p - down <= up - p):
            return down if down >= 0 else up
        return up if up <= 127 else down

    def notes_between(self, low: int | str, high: int | str) -> tuple[int, ...]:
        """Every pitch of the scale from ``low`` to ``high`` (both included), rising."""
        lo, hi = _pitch_of(low, "notes_between"), _pitch_of(high, "notes_between")
        return tuple(p for p in range(max(0, lo), min(127, hi) + 1) if p % 12 in self.pitch_classes)

    @overload
    def transpose(self, music: int, steps: int) -> int: ...
    @overload
    def transpose(self, music: Phrase, steps: int) -> Phrase: ...
    def transpose(self, music: int | Phrase, steps: int) -> int | Phrase:
        """``music`` (a pitch or a ``Phrase``) moved by ``steps`` degrees of the scale: in C
        major, ``transpose(E4, 2) == G4`` and ``transpose(B4, 1) == C5``.

        :raises PieceError: a pitch is not in the scale, or leaves 0..127."""
        if isinstance(steps, bool) or not isinstance(steps, int):
            raise PieceError(f"transpose: steps is a whole number of scale degrees, got {steps!r}")
        return self._map(music, lambda d: d + steps, "transpose")

    @overload
    def invert(self, music: int, axis: int | str) -> int: ...
    @overload
    def invert(self, music: Phrase, axis: int | str | None = None) -> Phrase: ...
    def invert(self, music: int | Phrase, axis: int | str | None = None) -> int | Phrase:
        """Diatonic inversion: each pitch mirrored degree for degree around ``axis`` (a pitch
        of the scale): in C major round C4, E4 (two degrees up) becomes A3 (two degrees down),
        where a chromatic inversion gives G♯3. The default axis (a phrase only) is the middle
        of its range in degrees, so the inversion keeps its register. Twice is the identity.

        :raises PieceError: a pitch (or the axis) is not in the scale, or leaves 0..127."""
        if axis is None:
            if not isinstance(music, Phrase):
                raise PieceError("invert: a single pitch needs an axis")
            if not music.notes:
                return music
            degrees = [self.degree(n.pitch) for n in music.notes]
            mirror = min(degrees) + max(degrees)
        else:
            mirror = 2 * self.degree(axis)
        return self._map(music, lambda d: mirror - d, "invert")

    def _map(self, music: int | Phrase, move: Callable[[int], int], who: str) -> int | Phrase:
        if isinstance(music, Phrase):
            return music._with(n._replace(pitch=self.pitch(move(self.degree(n.pitch)))) for n in music.notes)
        if isinstance(music, (int, str)) and not isinstance(music, bool):
            return self.pitch(move(self.degree(music)))
        raise PieceError(f"{who}: takes a pitch or a phrase, got {music!r}")

    def chord(self, degree: int, notes: int = 3) -> Chord:
        """The chord built in thirds of the scale on ``degree``: in C major, ``chord(1)`` is
        D4 F4 A4 (Dm), ``chord(4, notes=4)`` G4 B4 D5 F5 (G7)."""
        if isinstance(notes, bool) or not isinstance(notes, int) or not 1 <= notes <= 7:
            raise PieceError(f"Scale.chord: notes is 1..7, got {notes!r}")
        pitches = tuple(self.pitch(degree + 2 * k) for k in range(notes))
        intervals = tuple(p - pitches[0] for p in pitches)
        quality = _QUALITY_OF.get(intervals)
        root = _NAMES[pitches[0] % 12]
        symbol = root + quality if quality is not None else f"{root}({','.join(map(str, intervals))})"
        return Chord(pitches, symbol)


def scale(tonic: int | str, mode: str = "major") -> Scale:
    """A scale by name: ``scale("D", "dorian")``, ``scale("F#3", "minor pentatonic")``, or in
    one string ``scale("D dorian")``. ``tonic``: a note name (octave 4 when none is written,
    so ``"D"`` is D4), a pitch name or a MIDI number; it is degree 0. ``mode``: a name of
    ``SCALES`` (case, spaces and hyphens do not matter).

    :raises PieceError: an unknown scale (with a did-you-mean) or tonic.
    """
    if isinstance(tonic, str) and mode == "major" and " " in tonic.strip():
        tonic, mode = tonic.strip().split(None, 1)
    key = _key(str(mode))
    if key not in _SCALE_KEYS:
        close = difflib.get_close_matches(key, list(_SCALE_KEYS), n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise PieceError(f"unknown scale {mode!r}{hint} (known: {', '.join(SCALES)})")
    root = _tonic(tonic)
    return Scale(root, SCALES[_SCALE_KEYS[key]], f"{_NAMES[root % 12]} {_SCALE_KEYS[key]}")


@dataclass(frozen=True)
class Chord:
    """A chord: its ``pitches`` (MIDI numbers, rising) and the ``symbol`` it was written as.
    Iterates over its pitches, so it is a chord value in a pattern. Made by ``chord()``."""

    pitches: tuple[int, ...]
    symbol: str = field(default="", compare=False)

    def __iter__(self) -> Iterator[int]:
        return iter(self.pitches)

    def __len__(self) -> int:
        return len(self.pitches)

    def __repr__(self) -> str:
        return f"Chord({self.symbol!r}, {' '.join(pitch_name(p) for p in self.pitches)})"

    @property
    def pitch_classes(self) -> frozenset[int]:
        return frozenset(p % 12 for p in self.pitches)

    def transpose(self, semitones: int) -> Chord:
        """Every pitch moved by ``semitones``. :raises PieceError: a pitch leaves 0..127."""
        moved = tuple(p + int(semitones) for p in self.pitches)
        if not all(0 <= p <= 127 for p in moved):
            raise PieceError(f"{self.symbol or 'chord'} transposed by {semitones} leaves MIDI's 0..127")
        return Chord(moved, self.symbol)

    def phrase(
        self, beats: float = 1.0, *, velocity: int = DEFAULT_VELOCITY, channel: int = 0, name: str = ""
    ) -> Phrase:
        """The chord as a phrase: every pitch at once, ``beats`` long."""
        return Phrase([Note(p, 0.0, beats, velocity, channel) for p in self.pitches], name=name or self.symbol)


def _pc(letter: str, accidental: str | None) -> int:
    return (_STEPS[letter] + _ALTER[accidental or ""]) % 12


def chord(symbol: str, *, octave: int = 4) -> Chord:
    """A chord by symbol: ``"D"``, ``"Dm7"``, ``"G7"``, ``"Cmaj7/E"``, ``"F#dim7"``, ``"Bbsus4"``
    (the suffixes of ``CHORDS``). The root is in ``octave`` (4: ``"C"`` is C4 E4 G4); a slash
    bass sounds below the root, in the octave under it.

    :raises PieceError: a symbol that is not a chord (naming the unknown quality).
    """
    if not isinstance(symbol, str):
        raise PieceError(f"a chord symbol is text like 'Dm7', got {symbol!r}")
    m = _CHORD.fullmatch(symbol.strip())
    if not m:
        raise PieceError(f"not a chord symbol: {symbol!r} (expected e.g. Dm7, G7, Cmaj7/E)")
    letter, accidental, quality, bass_letter, bass_accidental = m.groups()
    if quality not in CHORDS:
        close = difflib.get_close_matches(quality, list(CHORDS), n=1, cutoff=0.5)
        hint = f" (did you mean {letter + (accidental or '') + close[0]!r}?)" if close else ""
        raise PieceError(f"chord {symbol!r}: unknown quality {quality!r}{hint}")
    root = 12 * (octave + 1) + _STEPS[letter] + _ALTER[accidental or ""]
    pitches = [root + i for i in CHORDS[quality]]
    if bass_letter is not None:
        bass = root - ((root - _pc(bass_letter, bass_accidental)) % 12 or 12)
        pitches.insert(0, bass)
    if not all(0 <= p <= 127 for p in pitches):
        raise PieceError(f"chord {symbol!r} in octave {octave} leaves MIDI's 0..127")
    return Chord(tuple(pitches), symbol.strip())
