"""The Sarabande transcription shipped with Liminal Space, against the reference rendering."""

from __future__ import annotations

from pathlib import Path

import mido
import pytest

from conftest import shared_data
from kuatro.errors import PieceError
from kuatro.music import Phrase, phrase
from kuatro.pieces._sarabande import BARS, BEATS_PER_BAR, MELODIC, PHRASES, PROGRAM, SOURCE, bars, sarabande

REFERENCE = "music/bwv1007-sarabande.mid"


def test_every_bar_is_a_full_three_four_bar():
    for number in BARS:
        p = bars(number, number)
        assert p.length_beats == BEATS_PER_BAR, f"bar {number}"


def test_at_least_eight_labelled_phrases():
    assert len(PHRASES) >= 8
    assert {"opening", "opening-chord", "final-cadence", "half-cadence"} <= set(PHRASES)
    assert all(p.name == label for label, p in PHRASES.items())
    assert set(MELODIC) <= set(PHRASES)
    assert sarabande("opening") is PHRASES["opening"]
    with pytest.raises(PieceError, match="known: "):
        sarabande("gigue")


def test_the_opening_chord():
    assert PHRASES["opening-chord"].pitches == (43, 50, 59)  # G2 D3 B3


TICKS_PER_QUARTER = 384  # as the reference rendering
PERFORMED_BARS = [*range(1, 9), *range(1, 9), *range(17, 25), *range(17, 25)]  # repeats written out


@pytest.fixture(scope="module")
def rendering(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A Standard MIDI File laid out as the reference rendering is (384 ticks per quarter, 3/4,
    quarter = 60, cello, every strain written out twice: 32 bars), written here with mido note
    by note from the transcription's bars, so the reading by bars runs without ../shared."""
    events: list[tuple[int, int, mido.Message]] = []  # (tick, note-offs first, message)
    for k, number in enumerate(PERFORMED_BARS):
        for note in phrase(BARS[number]):
            on = round((k * BEATS_PER_BAR + note.onset_beats) * TICKS_PER_QUARTER)
            off = on + round(note.duration_beats * TICKS_PER_QUARTER)
            events.append((on, 1, mido.Message("note_on", note=note.pitch, velocity=79)))
            events.append((off, 0, mido.Message("note_off", note=note.pitch, velocity=0)))
    track = mido.MidiTrack(
        [
            mido.MetaMessage("track_name", name="Sarabande"),
            mido.MetaMessage("time_signature", numerator=3, denominator=4),
            mido.MetaMessage("set_tempo", tempo=1_000_000),
            mido.Message("program_change", program=PROGRAM),
        ]
    )
    tick = 0
    for at, _, msg in sorted(events, key=lambda e: (e[0], e[1], e[2].note)):
        track.append(msg.copy(time=at - tick))
        tick = at
    track.append(mido.MetaMessage("end_of_track", time=len(PERFORMED_BARS) * BEATS_PER_BAR * TICKS_PER_QUARTER - tick))
    path = tmp_path_factory.mktemp("sarabande") / "sarabande.mid"
    mido.MidiFile(ticks_per_beat=TICKS_PER_QUARTER, tracks=[track]).save(path)
    return path


@pytest.fixture(params=["written-here", "reference"])
def midi_file(request: pytest.FixtureRequest) -> Path:
    """The file written here (runs everywhere), and the reference rendering of ../shared/data
    as the cross-check of the transcription (skipped where it is absent)."""
    if request.param == "reference":
        return shared_data(REFERENCE)
    return request.getfixturevalue("rendering")


def from_file(path: Path, label: str, repeat: int) -> Phrase:
    first, last, start, end = SOURCE[label]
    offset = 8 * repeat  # the reference writes every strain out twice: bars 1-8 = 9-16, 17-24 = 25-32
    return Phrase.from_midi(path, bars=(first + offset, last + offset)).fragment(start, end)


@pytest.mark.parametrize("label", sorted(SOURCE))
@pytest.mark.parametrize("repeat", [0, 1])
def test_each_phrase_matches_the_reference_midi_file(midi_file, label, repeat):
    ours, theirs = PHRASES[label], from_file(midi_file, label, repeat)
    assert ours.pitches == theirs.pitches
    assert [n.onset_beats for n in ours] == [n.onset_beats for n in theirs]
    assert [n.duration_beats for n in ours] == [n.duration_beats for n in theirs]
    assert ours.length_beats == theirs.length_beats


def test_the_transcription_covers_every_note_of_the_piece(midi_file):
    whole = Phrase.from_midi(midi_file)
    assert len(whole) == 306
    ours = PHRASES["first-strain"].repeat(2) + PHRASES["second-strain"].repeat(2)
    assert ours.with_velocity(79) == whole
