"""The inline notation: what a composer writes, what it means, and its errors."""

from __future__ import annotations

from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.errors import PieceError
from kuatro.music import DYNAMICS, Note, Phrase, parse_pitch, phrase, pitch_name
from kuatro.music.phrase import BEAT_GRID


def test_pitch_names_follow_scientific_pitch_notation():
    assert parse_pitch("C4") == 60
    assert parse_pitch("A4") == 69
    assert parse_pitch("G2") == 43
    assert parse_pitch("F#3") == parse_pitch("Gb3") == 54
    assert parse_pitch("c-1") == 0 and parse_pitch("G9") == 127
    assert parse_pitch("B#3") == 60 and parse_pitch("Cb4") == 59
    assert parse_pitch("E♭3") == 51
    assert [pitch_name(p) for p in (43, 51, 54, 60, 70)] == ["G2", "Eb3", "F#3", "C4", "Bb4"]


def test_the_opening_of_the_sarabande():
    p = phrase("G2+D3+B3 C4*3/2+G2*2+E3*2 B3/2", name="bar 1")
    assert p.notes == (
        Note(43, 0, 1),
        Note(50, 0, 1),
        Note(59, 0, 1),
        Note(43, 1, 2),
        Note(52, 1, 2),
        Note(60, 1, 1.5),
        Note(59, 2.5, 0.5),
    )
    assert p.length_beats == 3
    assert p.name == "bar 1"


def test_durations_carry_on_until_written_again():
    p = phrase("F#3/4 A3 B3 C4 G3 A3/2 B3")
    assert [n.duration_beats for n in p] == [0.25] * 5 + [0.5, 0.5]
    assert [n.onset_beats for n in p] == [0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.75]


def test_dots_triplets_decimals_and_rests():
    p = phrase("C4. D4/2. E4.. r*2 F4*1.5 G4/12 A4 B4 r/2")
    durations = [n.duration_beats for n in p]
    assert durations[:3] == [1.5, 0.75, 1.75]
    assert durations[3] == 1.5
    assert durations[4:] == pytest.approx([1 / 12] * 3)
    assert p.notes[3].onset_beats == 1.5 + 0.75 + 1.75 + 2
    assert p.length_beats == pytest.approx(1.5 + 0.75 + 1.75 + 2 + 1.5 + 0.25 + 0.5)


def test_a_chord_duration_applies_to_pitches_without_their_own():
    p = phrase("G2+D3+B3/2 A3")
    assert {n.duration_beats for n in p.notes[:3]} == {0.5}
    assert p.notes[3].onset_beats == 0.5 and p.notes[3].duration_beats == 0.5


def test_a_rest_in_a_chord_is_a_silent_voice_that_sets_the_step():
    p = phrase("D3*5/4+r/4 B2/4 C3")
    assert p.notes == (Note(50, 0, 1.25), Note(47, 0.25, 0.25), Note(48, 0.5, 0.25))
    assert p.length_beats == 1.25


def test_dynamics_and_velocities():
    p = phrase("C4 p D4 E4@100 ff F4+A4 mf G4+B4@30")
    assert [n.velocity for n in p] == [80, 49, 100, 112, 112, 30, 30]
    assert DYNAMICS["pp"] < DYNAMICS["mp"] < DYNAMICS["f"]
    assert phrase("C4", velocity=64, channel=3).notes == (Note(60, 0, 1, 64, 3),)


def test_bar_lines_and_newlines_are_for_the_reader():
    assert phrase("C4 D4 | E4\n| F4") == phrase("C4 D4 E4 F4")


@pytest.mark.parametrize(
    ("text", "token", "where"),
    [
        ("C4 H4 D4", "'H4'", "line 1, column 4"),
        ("C4 D4\n  E4 X", "'X'", "line 2, column 6"),
        ("C4+ D4", "'C4+'", "column 1"),
        ("C4/0", "'C4/0'", "column 1"),
        ("C4*0", "'C4*0'", "column 1"),
        ("G10", "'G10'", "column 1"),
        ("C4@0", "'C4@0'", "column 1"),
        ("r@40", "'r@40'", "column 1"),
    ],
)
def test_errors_name_the_token_and_where_it_is(text, token, where):
    with pytest.raises(PieceError) as e:
        phrase(text, name="motif")
    message = str(e.value)
    assert token in message and where in message and "'motif'" in message


def test_an_empty_text_is_an_empty_phrase():
    assert phrase("") == Phrase()
    assert phrase("r*3").length_beats == 3 and len(phrase("r*3")) == 0


# -- round trips and robustness ---------------------------------------------------------------

grid_beats = st.fractions(min_value=0, max_value=8, max_denominator=24).map(float)
durations = st.sampled_from(
    [
        Fraction(1, 12),
        Fraction(1, 8),
        Fraction(1, 4),
        Fraction(1, 3),
        Fraction(1, 2),
        Fraction(3, 4),
        1,
        Fraction(3, 2),
        2,
        Fraction(5, 4),
        3,
    ]
)
notes = st.builds(
    lambda pitch, onset, duration, velocity: Note(pitch, onset, float(duration), velocity),
    st.integers(0, 127),
    grid_beats,
    durations,
    st.one_of(st.just(80), st.integers(1, 127)),
)


@st.composite
def phrases(draw: st.DrawFn) -> Phrase:
    ns = draw(st.lists(notes, max_size=12))
    p = Phrase(ns)
    extra = draw(st.sampled_from([0, 0, 0.5, 1, 7 / 3]))
    return Phrase(p.notes, p.length_beats + extra)


@settings(max_examples=300, deadline=None)
@given(phrases())
def test_any_one_channel_phrase_survives_the_round_trip(p):
    text = p.to_notation()
    assert phrase(text) == p, text


@settings(max_examples=100, deadline=None)
@given(phrases(), st.integers(-3, 3))
def test_transformed_phrases_round_trip_too(p, semitones):
    try:
        q = p.transpose(semitones).retrograde().augment(3)
    except PieceError:
        return  # transposed out of MIDI's range
    assert phrase(q.to_notation()) == q


alphabet = st.sampled_from(list("ABCDEFGabcdefgr#b♯♭+*/.@|-0123456789 \nmpf"))


@settings(max_examples=500, deadline=None)
@given(st.text(alphabet, max_size=40) | st.text(max_size=20))
def test_any_text_gives_a_phrase_or_a_piece_error(text):
    try:
        p = phrase(text)
    except PieceError as e:
        assert "bad token" in str(e) or "notation" in str(e)
    else:
        assert isinstance(p, Phrase)
        assert phrase(p.to_notation()) == p


def test_times_lie_on_the_beat_grid():
    p = phrase("C4/7 D4 E4 F4/5 G4/3 A4/12")
    for n in p:
        assert (n.onset_beats * BEAT_GRID).is_integer()
        assert (n.duration_beats * BEAT_GRID).is_integer()
