"""J. S. Bach, Cello Suite No. 1 in G major, BWV 1007, IV. Sarabande — the phrases that
*Liminal Space* draws on, transcribed into Kuatro's notation (the music is in the public
domain; the transcription ships with the piece so it runs from an installed wheel).

3/4, quarter = 60 in the reference rendering. ``BARS`` holds the 16 distinct bars (the
repeats of bars 1–8 and 17–24 are bars 9–16 and 25–32 of a performance with repeats
written out); ``PHRASES`` the labelled phrases, each with the bars it spans in ``SOURCE``::

    from kuatro.pieces._sarabande import PHRASES, sarabande
    opening = PHRASES["opening"]          # bars 1-4, the opening chords
    sarabande("final-cadence")            # the same, by name, with a clear error

Checked against ``bwv1007-sarabande.mid`` (tests/music/test_sarabande.py): pitches, onsets
and durations of every phrase equal the MIDI file's bars.
"""

from __future__ import annotations

from kuatro.errors import PieceError
from kuatro.music import Phrase, phrase

BEATS_PER_BAR = 3
BPM = 60
PROGRAM = 42  # GM cello (0-based)

# One notation string per bar; durations in beats (quarter notes): /4 a sixteenth, /12 a
# sixteenth triplet, *3/2 a dotted quarter. Chord members with their own durations are held
# voices (the chord moves on after its shortest member).
BARS: dict[int, str] = {
    1: "G2+D3+B3 C4*3/2+G2*2+E3*2 B3/2",
    2: "F#3/4 A3 B3 C4 G2+D3+B3*1 A3/2 G3",
    3: "D4/2 F3 E3*3/4 D3/12 C3 B2 C3/2 E3",
    4: "F#3/4 C4 B3 A3 F#3*1 E3/2 D3",
    5: "A3/4 F#3 D3 C3 B2*3/4 G2/4 B2 D3 G3 A3",
    6: "B3/4 G3 E3 D3 C#3*3/4 A2/8 B2 C#3/4 D3 E3 F#3",
    7: "G3/4 C#4 D4 C#4 D4 A3 G3 F#3 E3 G3 F#3 D3",
    8: "A2/4 D3 E3 C#3 D3*1 D2",
    17: "D2+A2+F#3/2 E3/4 D3 D2+A2+F#3+C4*3/2 B3/4 A3",
    18: "G2+D3+B3/4 F#3 G3 E3 A2+Eb3*3/4 E3/4 F#3 G3 A3 B3",
    19: "Eb3/4 A3 B3 C4 B3/2 A3/4 G3 F#3 E3 A3 F#3",
    20: "G3/4 E3 F#3 Eb3 E3*1 E2",
    21: "B2+D3*3/4 E3/8 F#3 C2+G2+E3*3/4 F#3/4 G3 A3 B3 C4",
    22: "G#2/4 D4 C4 B3 A2+E3+C4*3/4 B3/4 A3 G3 F#3 E3",
    23: "D3*5/4+r/4 B2/4 C3 A2 B2 E3 F#3 G3 A3 C4 B3 G3",
    24: "D3/4 G3 A3 F#3 G3*1 G2",
}

# label -> (first bar, last bar, first beat, last beat or None) in the Sarabande; beats
# within the span, for the fragments shorter than a bar.
SOURCE: dict[str, tuple[int, int, float, float | None]] = {
    "opening-chord": (1, 1, 0.0, 1.0),  # G2+D3+B3, the first sound of the piece
    "opening-chords": (1, 2, 0.0, None),  # the chords of bars 1-2
    "opening": (1, 4, 0.0, None),  # the opening chords and their answer, bars 1-4
    "answer": (3, 4, 0.0, None),  # the melodic answer with its triplet turn
    "triplet-turn": (3, 3, 1.0, 2.0),  # E3 and the D3-C3-B2 triplet
    "descent": (5, 5, 0.0, None),  # broken descent to G2 and back up
    "ascent": (6, 6, 0.0, None),  # the rise through C#3 towards D
    "turn": (7, 7, 0.0, None),  # sixteenths circling D4
    "half-cadence": (7, 8, 0.0, None),  # to D major, the end of the first strain
    "first-strain": (1, 8, 0.0, None),
    "d-major-chords": (17, 17, 0.0, None),  # the second strain opens on D7
    "chromatic": (18, 20, 0.0, None),  # E-flat against E, the darkest turn of the piece
    "sequence": (21, 22, 0.0, None),  # rising sixteenths over C and A minor chords
    "final-cadence": (23, 24, 0.0, None),  # the held D3 pedal and the close on G
    "second-strain": (17, 24, 0.0, None),
}


def bars(first: int, last: int, *, name: str = "") -> Phrase:
    """Bars ``first..last`` (inclusive) of the transcription, one after another."""
    missing = [b for b in range(first, last + 1) if b not in BARS]
    if missing or first > last:
        raise PieceError(f"the Sarabande transcription has no bars {missing or (first, last)} (it has {sorted(BARS)})")
    out = Phrase((), 0.0, name)
    for b in range(first, last + 1):
        out = out + phrase(BARS[b], name=f"bar {b}")
    return out.named(name or f"bars {first}-{last}")


def _build(label: str) -> Phrase:
    first, last, start, end = SOURCE[label]
    return bars(first, last).fragment(start, end).named(label)


PHRASES: dict[str, Phrase] = {label: _build(label) for label in SOURCE}
"""The labelled phrases, built once at import."""

MELODIC = ("answer", "descent", "ascent", "turn", "chromatic", "sequence")
"""The phrases without opening chords: material for the Markov generator."""


def sarabande(label: str) -> Phrase:
    """One labelled phrase. :raises PieceError: an unknown label, naming the known ones."""
    try:
        return PHRASES[label]
    except KeyError:
        raise PieceError(f"no Sarabande phrase {label!r} (known: {', '.join(PHRASES)})") from None
