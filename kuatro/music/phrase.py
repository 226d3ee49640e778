"""Phrases: immutable sequences of notes in beats, and the transformations of a score.

A ``Note`` is ``(pitch, onset_beats, duration_beats, velocity, channel)``; a beat is a quarter
note (as in MIDI files). A ``Phrase`` holds its notes in a canonical order (onset, pitch, ...),
so two phrases with the same notes are equal, and a ``length_beats`` that may extend past its
last note (a bar that ends in a rest). Every transformation returns a new phrase::

    from kuatro.music import phrase
    motif = phrase("G2+D3+B3 C4*3/2+G2*2+E3*2 B3/2", name="opening")
    motif.transpose(5).retrograde().augment(2)
    motif.invert("D3")                     # mirror around D3
    motif.fragment(1, 3)                   # beats 1 up to 3, re-based to 0
    motif.fragment(notes=(0, 4))           # the first four notes (0-based, end excluded)
    motif.scale_velocity(0.6) + motif      # quieter, then as written

Times are kept on a grid of 1/887040 beat (``BEAT_GRID``) so that transformations compose
exactly: ``p.retrograde().retrograde() == p``, ``p.augment(3).diminish(3) == p`` (factors ≥ 1).

Layering: ``note`` (``Note``, the grid) and ``pitch`` are leaves; ``notation`` (text ↔ notes)
and ``midifile`` (files ↔ notes and events) build on them; this module builds the ``Phrase``
on all four, and none of them imports it back.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from kuatro.errors import PieceError
from kuatro.music.midifile import read_score
from kuatro.music.notation import parse_notes, to_notation
from kuatro.music.note import BEAT_GRID, DEFAULT_VELOCITY, Note, _beats
from kuatro.music.pitch import parse_pitch

if TYPE_CHECKING:
    import os

__all__ = ["BEAT_GRID", "DEFAULT_VELOCITY", "Note", "Phrase", "phrase"]


def _whole(value: object, label: str, where: str) -> int:
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if not isinstance(value, bool):
        try:
            return operator.index(value)  # int, numpy integers
        except TypeError:
            pass
    raise PieceError(f"{where}: {label} must be a whole number, got {value!r}")


def _check_note(raw: Iterable[object], where: str) -> Note:
    try:
        n = Note(*raw)  # type: ignore[arg-type]
    except TypeError as e:
        raise PieceError(f"{where}: a note is (pitch, onset_beats, duration_beats[, velocity, channel]): {e}") from e
    pitch, onset, duration, velocity, channel = n
    pitch, velocity, channel = (
        _whole(v, label, where) for label, v in (("pitch", pitch), ("velocity", velocity), ("channel", channel))
    )
    if not 0 <= pitch <= 127:
        raise PieceError(f"{where}: pitch {pitch} is outside MIDI's 0..127")
    if not 1 <= velocity <= 127:
        raise PieceError(f"{where}: velocity {velocity} is outside 1..127")
    if not 0 <= channel <= 15:
        raise PieceError(f"{where}: channel {channel} is outside 0..15")
    try:
        onset, duration = float(onset), float(duration)
    except (TypeError, ValueError) as e:
        raise PieceError(f"{where}: onset and duration must be numbers of beats: {e}") from e
    if not (math.isfinite(onset) and math.isfinite(duration)):
        raise PieceError(f"{where}: onset and duration must be finite, got {onset!r}, {duration!r}")
    onset, duration = _beats(onset), _beats(duration)
    if onset < 0:
        raise PieceError(f"{where}: onset {onset} beats is before the phrase starts")
    if duration <= 0:
        raise PieceError(f"{where}: duration {duration} beats must be positive")
    return Note(pitch, onset, duration, velocity, channel)


@dataclass(frozen=True, init=False)
class Phrase:
    """An immutable sequence of notes (possibly overlapping: chords, held voices).

    :param notes: ``Note``s or plain tuples ``(pitch, onset_beats, duration_beats[, velocity,
        channel])``; kept sorted by onset, then pitch.
    :param length_beats: how long the phrase lasts (where the next one may follow); at least
        the end of its last note, which is also the default.
    :param name: a label for logs and events (``"opening"``); not part of equality.
    :raises PieceError: a note out of MIDI range, a negative onset, a non-positive duration, or
        a length shorter than the notes.
    """

    notes: tuple[Note, ...]
    length_beats: float
    name: str = field(default="", compare=False)

    def __init__(
        self, notes: Iterable[Iterable[object]] = (), length_beats: float | None = None, name: str = ""
    ) -> None:
        where = f"phrase {name!r}" if name else "phrase"
        checked = [_check_note(n, f"{where}, note {i}") for i, n in enumerate(notes)]
        checked.sort(key=lambda n: (n.onset_beats, n.pitch, n.duration_beats, n.velocity, n.channel))
        end = max((n.end_beats for n in checked), default=0.0)
        if length_beats is None:
            length = end
        else:
            length = _beats(length_beats)
            if not math.isfinite(length) or length < end:
                raise PieceError(f"{where}: length_beats {length_beats} is shorter than its notes ({end} beats)")
        object.__setattr__(self, "notes", tuple(checked))
        object.__setattr__(self, "length_beats", length)
        object.__setattr__(self, "name", str(name))

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def from_notation(cls, text: str, *, name: str = "", channel: int = 0) -> Phrase:
        """Parse the inline notation of ``kuatro.music.notation`` (same as ``phrase(text)``)."""
        return phrase(text, name=name, channel=channel)

    @classmethod
    def from_midi(
        cls,
        path: str | os.PathLike[str],
        bars: tuple[int, int] | None = None,
        track: int | str | None = None,
        *,
        name: str = "",
    ) -> Phrase:
        """Notes of a Standard MIDI File, optionally only ``bars=(first, last)`` (1-based,
        both included, counted from the file's time signatures); onsets re-based to the first
        bar, notes cut at the last bar's end. ``track``: index or name (``None``: all tracks).

        :raises PieceError: the file is unreadable, the track or the bars do not exist.
        """
        path = Path(path)
        score = read_score(path, track)
        if bars is None:
            return cls(score.notes, score.end_beats, name or path.stem)
        first, last = bars
        start, end = score.bar_span(first, last, path)
        whole = cls(score.notes, score.end_beats)
        return whole.fragment(start, end).named(name or f"{path.stem} bars {first}-{last}")

    def to_notation(self) -> str:
        """This phrase in the inline notation; ``phrase(p.to_notation()) == p`` for one channel."""
        return to_notation(self.notes, self.length_beats)

    # -- reading --------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.notes)

    def __iter__(self) -> Iterator[Note]:
        return iter(self.notes)

    def __getitem__(self, index: int) -> Note:
        return self.notes[index]

    def __repr__(self) -> str:
        text = (
            self.to_notation()
            if len(self.notes) <= 24 and len({n.channel for n in self.notes}) <= 1
            else f"{len(self.notes)} notes"
        )
        label = f"{self.name!r}, " if self.name else ""
        return f"Phrase({label}{text!r}, length_beats={self.length_beats:g})"

    @property
    def pitches(self) -> tuple[int, ...]:
        """The pitches in canonical order (onset, then low to high)."""
        return tuple(n.pitch for n in self.notes)

    @property
    def onsets(self) -> tuple[float, ...]:
        return tuple(sorted({n.onset_beats for n in self.notes}))

    @property
    def end_beats(self) -> float:
        """Where the last note ends (≤ ``length_beats``)."""
        return max((n.end_beats for n in self.notes), default=0.0)

    def _with(
        self, notes: Iterable[Iterable[object]], length_beats: float | None = None, name: str | None = None
    ) -> Phrase:
        return Phrase(
            notes, self.length_beats if length_beats is None else length_beats, self.name if name is None else name
        )

    # -- transformations (each returns a new phrase; the name is kept) --------------------

    def named(self, name: str) -> Phrase:
        return self._with(self.notes, name=name)

    def transpose(self, semitones: int) -> Phrase:
        """Every pitch moved by ``semitones``. :raises PieceError: a pitch leaves 0..127."""
        return self._with(n._replace(pitch=n.pitch + int(semitones)) for n in self.notes)

    def invert(self, axis: float | str | None = None) -> Phrase:
        """Melodic inversion: each pitch mirrored around ``axis`` (a MIDI number, possibly
        half-way like 61.5, or a name like ``"D3"``): ``p → 2·axis − p``. The default axis is
        the middle of the phrase's range, so the inversion stays in the same register. Twice
        is the identity. :raises PieceError: a pitch leaves 0..127."""
        if not self.notes:
            return self
        if axis is None:
            mirror = min(self.pitches) + max(self.pitches)
        else:
            if isinstance(axis, str):
                axis = parse_pitch(axis)
            doubled = 2 * float(axis)
            if not doubled.is_integer():
                raise PieceError(f"invert({axis!r}): the axis must be a whole or half semitone")
            mirror = int(doubled)
        return self._with(n._replace(pitch=mirror - n.pitch) for n in self.notes)

    def retrograde(self) -> Phrase:
        """The phrase backwards in time within its length: a note ending at ``e`` starts at
        ``length − e``. Twice is the identity."""
        L = self.length_beats
        return self._with(n._replace(onset_beats=L - n.end_beats) for n in self.notes)

    def augment(self, factor: float = 2.0) -> Phrase:
        """All times (onsets, durations, length) multiplied by ``factor`` > 0."""
        factor = float(factor)
        if not (math.isfinite(factor) and factor > 0):
            raise PieceError(f"augment/diminish: the factor must be a positive number, got {factor!r}")
        return self._with(
            (
                n._replace(onset_beats=n.onset_beats * factor, duration_beats=n.duration_beats * factor)
                for n in self.notes
            ),
            length_beats=self.length_beats * factor,
        )

    def diminish(self, factor: float = 2.0) -> Phrase:
        """All times divided by ``factor`` > 0 (``augment(1 / factor)``)."""
        factor = float(factor)
        if not (math.isfinite(factor) and factor > 0):
            raise PieceError(f"diminish: the factor must be a positive number, got {factor!r}")
        return self.augment(1.0 / factor)

    def fragment(
        self,
        start_beat: float = 0.0,
        end_beat: float | None = None,
        *,
        notes: tuple[int, int] | None = None,
    ) -> Phrase:
        """A part of the phrase, re-based to start at 0.

        By beats: the notes whose onset lies in ``[start_beat, end_beat)``, cut at
        ``end_beat`` (default: the phrase's length); the fragment lasts ``end − start`` beats.
        By notes: ``notes=(i, j)`` keeps notes ``i`` to ``j − 1`` in canonical order (Python
        slice rules) and starts at the first kept onset.
        """
        if notes is not None:
            i, j = notes
            kept = self.notes[i:j]
            if not kept:
                return Phrase((), 0.0, self.name)
            t0 = kept[0].onset_beats
            return self._with(
                (n._replace(onset_beats=n.onset_beats - t0) for n in kept),
                length_beats=max(n.end_beats for n in kept) - t0,
            )
        start = _beats(start_beat)
        end = self.length_beats if end_beat is None else _beats(end_beat)
        if not (0 <= start <= end):
            raise PieceError(f"fragment({start_beat}, {end_beat}): need 0 ≤ start ≤ end")
        kept_notes = [
            n._replace(onset_beats=n.onset_beats - start, duration_beats=min(n.end_beats, end) - n.onset_beats)
            for n in self.notes
            if start <= n.onset_beats < end
        ]
        return self._with(kept_notes, length_beats=end - start)

    def with_velocity(self, velocity: int) -> Phrase:
        """Every note at ``velocity`` (1..127)."""
        return self._with(n._replace(velocity=int(velocity)) for n in self.notes)

    def scale_velocity(self, factor: float) -> Phrase:
        """Velocities multiplied by ``factor``, rounded and kept within 1..127."""
        return self._with(n._replace(velocity=min(127, max(1, round(n.velocity * float(factor))))) for n in self.notes)

    def with_channel(self, channel: int) -> Phrase:
        return self._with(n._replace(channel=int(channel)) for n in self.notes)

    def shift(self, beats: float) -> Phrase:
        """Notes moved later by ``beats`` ≥ 0 (the length grows by as much)."""
        return self._with(
            (n._replace(onset_beats=n.onset_beats + beats) for n in self.notes), length_beats=self.length_beats + beats
        )

    def then(self, other: Phrase, gap_beats: float = 0.0) -> Phrase:
        """This phrase, ``gap_beats`` of silence, then ``other`` (also ``self + other``)."""
        offset = self.length_beats + gap_beats
        moved = (n._replace(onset_beats=n.onset_beats + offset) for n in other.notes)
        return Phrase((*self.notes, *moved), offset + other.length_beats, self.name)

    def __add__(self, other: Phrase) -> Phrase:
        if not isinstance(other, Phrase):
            return NotImplemented
        return self.then(other)

    def repeat(self, times: int) -> Phrase:
        """The phrase ``times`` ≥ 1 times in a row."""
        if times < 1:
            raise PieceError(f"repeat({times}): need at least 1")
        out = self
        for _ in range(times - 1):
            out = out.then(self)
        return out

    def overlay(self, other: Phrase) -> Phrase:
        """Both phrases at once, from the same start (a second voice)."""
        return Phrase((*self.notes, *other.notes), max(self.length_beats, other.length_beats), self.name)


def phrase(text: str, *, name: str = "", channel: int = 0, velocity: int = DEFAULT_VELOCITY) -> Phrase:
    """A ``Phrase`` from the inline notation of ``kuatro.music.notation`` (the composer's
    shorthand). :raises PieceError: naming the bad token, its line and column."""
    notes, length = parse_notes(text, name=name, channel=channel, velocity=velocity)
    return Phrase(notes, length, name)
