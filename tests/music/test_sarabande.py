"""The Sarabande transcription shipped with Liminal Space, against the reference rendering."""

from __future__ import annotations

import pytest

from conftest import shared_data
from kuatro.errors import PieceError
from kuatro.music import Phrase
from kuatro.pieces._sarabande import BARS, BEATS_PER_BAR, MELODIC, PHRASES, SOURCE, bars, sarabande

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


def from_reference(label: str, repeat: int) -> Phrase:
    first, last, start, end = SOURCE[label]
    offset = 8 * repeat  # the reference writes every strain out twice: bars 1-8 = 9-16, 17-24 = 25-32
    return Phrase.from_midi(shared_data(REFERENCE), bars=(first + offset, last + offset)).fragment(start, end)


@pytest.mark.parametrize("label", sorted(SOURCE))
@pytest.mark.parametrize("repeat", [0, 1])
def test_each_phrase_matches_the_reference_midi_file(label, repeat):
    ours, theirs = PHRASES[label], from_reference(label, repeat)
    assert ours.pitches == theirs.pitches
    assert [n.onset_beats for n in ours] == [n.onset_beats for n in theirs]
    assert [n.duration_beats for n in ours] == [n.duration_beats for n in theirs]
    assert ours.length_beats == theirs.length_beats


def test_the_transcription_covers_every_note_of_the_piece():
    whole = Phrase.from_midi(shared_data(REFERENCE))
    assert len(whole) == 306
    ours = PHRASES["first-strain"].repeat(2) + PHRASES["second-strain"].repeat(2)
    assert ours.with_velocity(79) == whole
