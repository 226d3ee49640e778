"""A compact inline notation for phrases, readable by a composer.

    phrase("G2+D3+B3 C4*3/2+G2*2+E3*2 B3/2 | F#3/4 A3 B3 C4 p G2+D3+B3*1 A3/2 G3")

Tokens are separated by spaces or bar lines ``|`` (bar lines are for the reader only).

- **Pitch**: a letter ``A``–``G`` (either case), an accidental ``#``/``b`` (``##``, ``bb``,
  ``♯``, ``♭`` too) and an octave number: ``C4`` = 60 (middle C), ``A4`` = 69, ``C-1`` = 0.
- **Duration** in beats (quarter notes), after the pitch: nothing = the previous duration
  (durations carry on, as in LilyPond; the first note is 1 beat), ``*2`` = 2 beats, ``/2`` =
  half a beat, ``/4`` a sixteenth, ``/12`` a sixteenth triplet, ``*3/2`` or ``*1.5`` = 1.5
  beats. Dots multiply the written (or, alone, the 1-beat) value: ``C4.`` = 1.5 beats,
  ``C4/2.`` = 0.75, ``C4..`` = 1.75. The duration written last carries on to the next notes.
- **Rest**: ``r`` with a duration, e.g. ``r/2``, ``r*3``.
- **Chord**: pitches joined with ``+``. A duration written after the last pitch is the chord's,
  for every pitch without one of its own: ``G2+D3+B3/2`` is three eighths. Pitches may have
  their own durations (held voices, double stops): the chord moves on after its *shortest*
  member, the others keep sounding: ``C4*3/2+G2*2+E3*2 B3/2`` starts B3 at 1.5 while G2 and E3
  hold to 2. A rest inside a chord is a silent voice that sets how soon the next token
  starts: ``D3*5/4+r/4 B2/4`` holds D3 while B2 enters a sixteenth later.
- **Dynamics**: ``ppp pp p mp mf f ff fff`` (velocities 16 33 49 64 80 96 112 127) set the
  velocity of the notes that follow (default ``mf``); ``@NN`` after a pitch sets that note's
  velocity only (after a chord's last pitch: every pitch without its own).

A mistake raises ``PieceError`` naming the bad token and its line and column.

This module turns text into notes and notes into text; ``phrase(text)`` and
``Phrase.from_notation`` (``kuatro.music.phrase``) make the phrase.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from fractions import Fraction

from kuatro.errors import PieceError
from kuatro.music.note import BEAT_GRID, DEFAULT_VELOCITY, Note
from kuatro.music.pitch import parse_pitch, pitch_name

__all__ = ["DYNAMICS", "parse_notes", "to_notation", "parse_pitch", "pitch_name"]

DYNAMICS: dict[str, int] = {"ppp": 16, "pp": 33, "p": 49, "mp": 64, "mf": 80, "f": 96, "ff": 112, "fff": 127}

MAX_BEATS = 100_000  # longer than any performance; keeps times finite floats

_ELEMENT = re.compile(
    r"""(?P<name>r|[A-Ga-g](?:\#\#|bb|\#|b|♯|♭)?-?\d+)
        (?:\*(?P<mul>\d+(?:\.\d+)?))?
        (?:/(?P<div>\d+))?
        (?P<dots>\.{0,3})
        (?:@(?P<vel>\d+))?""",
    re.VERBOSE,
)
_TOKEN = re.compile(r"[^\s|]+")


def _where(text: str, pos: int) -> str:
    line = text.count("\n", 0, pos) + 1
    column = pos - (text.rfind("\n", 0, pos) + 1) + 1
    return f"line {line}, column {column}"


def parse_notes(
    text: str, *, name: str = "", channel: int = 0, velocity: int = DEFAULT_VELOCITY
) -> tuple[list[Note], float]:
    """Parse ``text`` (see the module docstring) into its notes on ``channel`` and its length in
    beats: what ``Phrase.from_notation`` / ``phrase(text)`` build a phrase from.

    :raises PieceError: ``notation 'opening': bad token 'H4' at line 1, column 9: ...``.
    """
    if not isinstance(text, str):
        raise PieceError(f"notation: expected text, got {type(text).__name__}")
    label = f"notation {name!r}" if name else "notation"
    cursor = Fraction(0)
    sticky = Fraction(1)
    dynamic = velocity
    notes: list[Note] = []
    end = Fraction(0)
    for m in _TOKEN.finditer(text):
        token, pos = m.group(), m.start()

        def bad(why: str, token: str = token, pos: int = pos) -> PieceError:
            return PieceError(f"{label}: bad token {token!r} at {_where(text, pos)}: {why}")

        if token in DYNAMICS:
            dynamic = DYNAMICS[token]
            continue
        parts = token.split("+")
        elements: list[tuple[int | None, Fraction | None, int | None]] = []
        for part in parts:
            e = _ELEMENT.fullmatch(part)
            if not e:
                if not part:
                    raise bad("empty chord member (a '+' with nothing on one side)")
                raise bad(f"{part!r} is not a pitch (C4, F#3, Bb2), a rest (r) or a dynamic ({' '.join(DYNAMICS)})")
            pitch: int | None = None
            if e["name"] != "r":
                try:
                    pitch = parse_pitch(e["name"])
                except PieceError as err:
                    raise bad(str(err)) from None
            elif e["vel"]:
                raise bad("a rest has no velocity")
            duration: Fraction | None = None
            if e["mul"] or e["div"] or e["dots"]:
                duration = Fraction(e["mul"]) if e["mul"] else Fraction(1)
                if e["div"]:
                    if int(e["div"]) == 0:
                        raise bad("division by zero in the duration")
                    duration /= int(e["div"])
                dot = duration
                for _ in e["dots"]:
                    dot /= 2
                    duration += dot
                if duration <= 0:
                    raise bad("a duration must be longer than zero")
                if duration < Fraction(1, BEAT_GRID) or duration > MAX_BEATS:
                    raise bad(f"a duration must lie between 1/{BEAT_GRID} and {MAX_BEATS} beats")
            vel: int | None = None
            if e["vel"]:
                vel = int(e["vel"])
                if not 1 <= vel <= 127:
                    raise bad(f"velocity {vel} is outside 1..127")
            elements.append((pitch, duration, vel))
        chord_duration = elements[-1][1]
        chord_velocity = elements[-1][2]
        default = chord_duration if chord_duration is not None else sticky
        step: Fraction | None = None
        for pitch, duration, vel in elements:
            d = duration if duration is not None else default
            step = d if step is None else min(step, d)
            if pitch is not None:
                v = vel if vel is not None else chord_velocity if chord_velocity is not None else dynamic
                notes.append(Note(pitch, float(cursor), float(d), v, channel))
                end = max(end, cursor + d)
        written = [d for _, d, _ in elements if d is not None]
        if written:
            sticky = written[-1]
        assert step is not None
        cursor += step
    return notes, float(max(cursor, end))


def _exact(x: float) -> Fraction:
    """A phrase time as the exact fraction of the grid it lies on."""
    return Fraction(round(x * BEAT_GRID), BEAT_GRID)


def _duration_text(d: Fraction) -> str:
    """Beats as the notation writes them: ``*2``, ``/4``, ``*3/2``."""
    if d.denominator == 1:
        return f"*{d.numerator}"
    if d.numerator == 1:
        return f"/{d.denominator}"
    return f"*{d.numerator}/{d.denominator}"


def to_notation(notes: Iterable[Note], length_beats: float) -> str:
    """Write notes lasting ``length_beats`` in the notation (``Phrase.to_notation``): one token
    per onset, a rest token for each silence, durations and ``@velocity`` written where they
    differ from what would carry on, no bar lines. Channels are not written
    (``phrase(..., channel=c)``). ``phrase(p.to_notation()) == p`` for a one-channel phrase."""
    groups: dict[float, list[Note]] = {}
    for n in notes:
        groups.setdefault(n.onset_beats, []).append(n)
    onsets = sorted(groups)
    out: list[str] = []
    cursor = Fraction(0)
    sticky = Fraction(1)

    def rest(beats: Fraction) -> None:
        nonlocal sticky
        out.append("r" + ("" if beats == sticky else _duration_text(beats)))
        sticky = beats

    for i, onset in enumerate(onsets):
        start = _exact(onset)
        if start > cursor:
            rest(start - cursor)
        members = sorted(groups[onset], key=lambda n: (n.pitch, n.duration_beats, n.velocity))
        # (name, duration, velocity); velocity None for the silent voice of a rest member.
        elements: list[tuple[str, Fraction, int | None]] = [
            (pitch_name(n.pitch), _exact(n.duration_beats), n.velocity) for n in members
        ]
        step = min(d for _, d, _ in elements)
        if i + 1 < len(onsets) and _exact(onsets[i + 1]) - start < step:
            step = _exact(onsets[i + 1]) - start
            elements.append(("r", step, None))
        uniform_d = len({d for _, d, _ in elements}) == 1
        note_velocities = {v for _, _, v in elements if v is not None}
        last_is_note = elements[-1][2] is not None
        parts = []
        for k, (label, d, v) in enumerate(elements):
            last = k == len(elements) - 1
            text = label
            # A duration (or velocity) on the last member also applies to members without
            # one, so either write it once at the end or on every member.
            if (not uniform_d) or (last and d != sticky):
                text += _duration_text(d)
            if v is not None:
                if not last_is_note:
                    text += f"@{v}" if v != DEFAULT_VELOCITY else ""
                elif len(note_velocities) == 1:
                    text += f"@{v}" if last and v != DEFAULT_VELOCITY else ""
                else:
                    text += f"@{v}"
            parts.append(text)
        out.append("+".join(parts))
        sticky = elements[-1][1]
        cursor = start + step
    length = _exact(length_beats)
    if length > cursor:
        rest(length - cursor)
    return " ".join(out)
