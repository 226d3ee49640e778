"""Phrases and their transformations: algebraic properties and musical examples."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from kuatro.errors import PieceError
from kuatro.music import Note, Phrase, phrase

motif = phrase("G2+D3+B3 C4*3/2+G2*2+E3*2 B3/2 | F#3/4 A3 B3 C4 D4/12 C4 B3 r/4", name="motif")

notes = st.builds(
    Note,
    st.integers(30, 90),
    st.fractions(0, 6, max_denominator=12).map(float),
    st.sampled_from([1 / 12, 0.25, 0.5, 1.0, 1.5, 2.0]),
    st.integers(1, 127),
    st.integers(0, 3),
)
phrases = st.builds(
    lambda ns, extra: Phrase(ns, Phrase(ns).length_beats + extra),
    st.lists(notes, max_size=10),
    st.sampled_from([0, 0.5, 1]),
)


@settings(max_examples=200, deadline=None)
@given(phrases)
def test_retrograde_twice_is_the_identity(p):
    assert p.retrograde().retrograde() == p


@settings(max_examples=200, deadline=None)
@given(phrases, st.sampled_from([None, 60, 61.5, "D3"]))
def test_invert_twice_is_the_identity(p, axis):
    assert p.invert(axis).invert(axis) == p


@settings(max_examples=200, deadline=None)
@given(phrases, st.integers(-12, 12), st.integers(-12, 12))
def test_transpositions_add_up(p, a, b):
    assert p.transpose(a).transpose(b) == p.transpose(a + b)
    assert p.transpose(a).transpose(-a) == p
    assert p.transpose(0) == p


@settings(max_examples=200, deadline=None)
@given(phrases, st.sampled_from([1, 1.5, 2, 3, 4]))
@example(Phrase([Note(30, 1 / 11, 1 / 12, 1, 0)]), 1.5)  # an 11-tuplet onset: on the grid since 11 is a factor of it
def test_augment_then_diminish_is_the_identity(p, factor):
    assert p.augment(factor).diminish(factor) == p
    assert p.augment(factor).length_beats == pytest.approx(p.length_beats * factor)


@settings(max_examples=200, deadline=None)
@given(phrases, st.integers(-5, 5))
def test_transformations_commute_where_music_says_so(p, k):
    assert p.retrograde().transpose(k) == p.transpose(k).retrograde()
    assert p.invert(60).transpose(k) == p.transpose(-k).invert(60)
    assert p.augment(2).retrograde() == p.retrograde().augment(2)


def test_invert_mirrors_around_the_axis():
    p = phrase("D3 F#3 A3").invert("D3")
    assert p.pitches == (50, 46, 43)  # D3 B♭2 G2: D major becomes G minor, downwards
    assert phrase("C4 E4").invert().pitches == (64, 60)  # default: the middle of the range


def test_retrograde_keeps_held_voices_in_place():
    r = phrase("C4*2+G3/2 A3").retrograde()
    assert sorted((n.pitch, n.onset_beats, n.duration_beats) for n in r) == [
        (55, 1.5, 0.5),
        (57, 1.0, 0.5),
        (60, 0.0, 2.0),
    ]


def test_fragment_by_beats_and_by_notes():
    f = motif.fragment(1, 3)
    assert f.length_beats == 2
    assert [(n.pitch, n.onset_beats, n.duration_beats) for n in f] == [
        (43, 0, 2),
        (52, 0, 2),
        (60, 0, 1.5),
        (59, 1.5, 0.5),
    ]
    silent = motif.fragment(2, 2.5)  # G2 and E3 hold through it, but start before
    assert len(silent) == 0 and silent.length_beats == 0.5
    cut = motif.fragment(1, 2)
    assert [(n.pitch, n.duration_beats) for n in cut] == [(43, 1), (52, 1), (60, 1)]
    head = motif.fragment(notes=(0, 3))
    assert head.pitches == (43, 50, 59) and head.length_beats == 1
    run = motif.fragment(notes=(7, 11))
    assert run.pitches == (54, 57, 59, 60) and run.notes[0].onset_beats == 0
    with pytest.raises(PieceError):
        motif.fragment(3, 1)


def test_a_fragment_cuts_notes_at_its_end():
    f = phrase("C4*4").fragment(0, 1)
    assert f.notes == (Note(60, 0, 1),)


def test_velocities_and_channels():
    p = motif.scale_velocity(0.5)
    assert {n.velocity for n in p} == {40}
    assert {n.velocity for n in motif.scale_velocity(10)} == {127}
    assert {n.velocity for n in motif.scale_velocity(0)} == {1}
    assert {n.channel for n in motif.with_channel(3)} == {3}
    assert {n.velocity for n in motif.with_velocity(33)} == {33}


def test_sequencing():
    a, b = phrase("C4 D4"), phrase("E4/2")
    ab = a + b
    assert ab.pitches == (60, 62, 64) and ab.length_beats == 2.5
    assert a.then(b, gap_beats=1).notes[-1].onset_beats == 3
    assert a.repeat(3).length_beats == 6 and len(a.repeat(3)) == 6
    assert a.overlay(b).pitches == (60, 64, 62)
    assert a.shift(1).notes[0].onset_beats == 1


def test_names_are_labels_not_identity():
    a = phrase("C4", name="a")
    assert a == phrase("C4", name="b")
    assert a.transpose(2).name == "a" and a.named("x").name == "x"
    assert len({a, phrase("C4")}) == 1


def test_invalid_notes_are_piece_errors():
    for bad in [
        (128, 0, 1),
        (60, -1, 1),
        (60, 0, 0),
        (60, 0, 1, 0),
        (60, 0, 1, 80, 16),
        (60.5, 0, 1),
        (60, float("nan"), 1),
        ("C4", 0, 1),
    ]:
        with pytest.raises(PieceError):
            Phrase([bad])
    with pytest.raises(PieceError, match="shorter than its notes"):
        Phrase([(60, 0, 2)], length_beats=1)
    with pytest.raises(PieceError, match="outside MIDI"):
        phrase("G9").transpose(1)
    with pytest.raises(PieceError):
        motif.augment(0)


def test_numpy_numbers_are_accepted():
    p = Phrase([(np.int64(60), np.float64(0.5), np.float32(1.0))])
    assert p.notes == (Note(60, 0.5, 1.0),)
    assert type(p.notes[0].pitch) is int


def test_notes_are_kept_in_canonical_order():
    assert Phrase([(64, 1, 1), (60, 0, 1), (55, 0, 2)]) == Phrase([(55, 0, 2), (60, 0, 1), (64, 1, 1)])
    assert Phrase([(64, 1, 1), (60, 0, 1)]).pitches == (60, 64)
