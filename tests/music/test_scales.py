"""Scales, modes and chords by name; diatonic transposition and inversion; markov kept in a mode."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from kuatro.errors import PieceError
from kuatro.music import phrase, pitch_name
from kuatro.music.scales import SCALES, chord, scale
from kuatro.music.stochastic import PhraseMarkov
from kuatro.piece.material import Markov


def test_d_dorian_is_d_e_f_g_a_b_c():
    d = scale("D", "dorian")
    assert d.names == ("D", "E", "F", "G", "A", "B", "C")
    assert [d.pitch(k) for k in range(8)] == [62, 64, 65, 67, 69, 71, 72, 74]
    assert d.pitch(-1) == 60 and d.degree("C4") == -1
    assert d == scale("D dorian") == scale("d4", "Dorian") == scale(62, "dorian")
    assert "B3" in d and "Bb3" not in d


def test_scale_names_ignore_case_spaces_and_hyphens_and_a_typo_is_named():
    assert scale("A", "Harmonic-Minor").names == ("A", "B", "C", "D", "E", "F", "G#")
    assert scale("C", "minor_pentatonic").names == ("C", "Eb", "F", "G", "Bb")
    with pytest.raises(PieceError, match=r"unknown scale 'dorain' \(did you mean 'dorian'\?\)"):
        scale("D", "dorain")
    with pytest.raises(PieceError, match="not a pitch name"):
        scale("H", "major")


def test_snap_to_the_nearest_note_of_the_mode():
    d = scale("D", "dorian")
    assert d.snap("F#4") == 65  # F4 and G4 are as near: a tie goes down
    assert d.snap("F#4", "up") == 67
    assert d.snap("G4") == 67  # a note of the mode stays
    assert d.snap(61) == 60 and d.snap(61, "up") == 62
    with pytest.raises(PieceError, match="direction"):
        d.snap(60, "sideways")


def test_diatonic_transposition_moves_by_degrees_of_the_scale():
    c = scale("C", "major")
    assert c.transpose("E4", 2) == 67  # E → G, a third of the mode
    assert c.transpose("B4", 1) == 72  # B → C, a half step
    d = scale("D", "dorian")
    assert d.transpose(phrase("D4 F4 A4"), 1) == phrase("E4 G4 B4")
    assert d.transpose(phrase("D4 F4 A4"), -7) == phrase("D3 F3 A3")
    with pytest.raises(PieceError, match="F#4 is not in D dorian"):
        d.transpose(phrase("D4 F#4"), 1)


def test_a_diatonic_inversion_by_hand():
    c = scale("C", "major")
    # Round C4: E4 (two degrees up) → A3 (two degrees down), G4 → F3. A chromatic inversion
    # gives G#3 and F3.
    assert c.invert(phrase("C4 E4 G4"), "C4") == phrase("C4 A3 F3")
    assert phrase("C4 E4 G4").invert("C4") == phrase("C4 G#3 F3")
    # The default axis is the middle of the phrase's degrees: it keeps its register.
    assert c.invert(phrase("C4 D4 G4")) == phrase("G4 F4 C4")
    assert c.invert("E4", "C4") == 57
    with pytest.raises(PieceError, match="needs an axis"):
        c.invert(64)


def test_chords_by_symbol():
    assert chord("Dm7").pitches == (62, 65, 69, 72)  # D4 F4 A4 C5
    assert chord("G7").pitches == (67, 71, 74, 77)
    assert chord("Cmaj7/E").pitches == (52, 60, 64, 67, 71)  # E3 under C4 E4 G4 B4
    assert chord("C").pitches == (60, 64, 67)
    assert chord("F#dim7").pitches == (66, 69, 72, 75)
    assert chord("Bbsus4", octave=3).pitches == (58, 63, 65)
    assert chord("C/C").pitches == (48, 60, 64, 67)
    assert [pitch_name(p) for p in chord("Am", octave=3)] == ["A3", "C4", "E4"]
    assert chord("Dm7").phrase(4) == phrase("D4+F4+A4+C5*4")
    with pytest.raises(PieceError, match=r"unknown quality 'mj7' \(did you mean 'Dmaj7'\?\)"):
        chord("Dmj7")
    with pytest.raises(PieceError, match="not a chord symbol"):
        chord("H7")


def test_chords_built_in_a_scale_are_named():
    c = scale("C", "major")
    assert c.chord(1).symbol == "Dm" and c.chord(1).pitches == (62, 65, 69)
    assert c.chord(4, notes=4).symbol == "G7"
    assert c.chord(6).symbol == "Bdim"
    assert c.chord(0, notes=4).symbol == "Cmaj7"


scales = st.builds(lambda t, m: scale(t, m), st.integers(36, 84), st.sampled_from(sorted(SCALES)))


@settings(max_examples=200, deadline=None)
@given(scales, st.integers(0, 127), st.integers(-14, 14))
def test_transposing_back_is_the_identity_within_a_scale(s, raw, k):
    p = s.snap(raw)
    try:
        there = s.transpose(p, k)
    except PieceError:
        assume(False)  # left MIDI's range
    assert there in s
    assert s.transpose(there, -k) == p
    assert there - p == s.pitch(s.degree(p) + k) - p


@settings(max_examples=200, deadline=None)
@given(scales, st.lists(st.integers(24, 100), min_size=1, max_size=8))
def test_inverting_twice_is_the_identity_and_stays_in_the_scale(s, raws):
    p = phrase(" ".join(pitch_name(s.snap(r)) for r in raws))
    try:
        once = s.invert(p)
    except PieceError:
        assume(False)
    assert all(x in s for x in once.pitches)
    assert s.invert(once) == p


@settings(max_examples=200, deadline=None)
@given(scales, st.integers(0, 127))
def test_snap_gives_the_nearest_note_of_the_scale(s, p):
    q = s.snap(p)
    assert q in s
    assert abs(q - p) == min(abs(r - p) for r in s.notes_between(0, 127))


# The D-minor material: the chain learnt chromatic intervals and wandered out of the mode.
D_MINOR_MATERIAL = [
    phrase("D4 E4 F4 G4 A4*2 Bb4 A4 G4 F4 E4 D4*2"),
    phrase("A4 F4 D4 C#4 D4 E4 F4 D4"),
    phrase("D4 F4 A4 D5 C5 Bb4 A4*2"),
]


def test_markov_without_a_scale_leaves_the_mode_and_with_one_keeps_to_it():
    d_minor = scale("D", "minor")
    loose = PhraseMarkov(D_MINOR_MATERIAL, notes=16)
    kept = PhraseMarkov(D_MINOR_MATERIAL, notes=16, scale=d_minor)
    outside = [p for seed in range(20) for p in loose.generate(np.random.default_rng(seed)).pitches if p not in d_minor]
    assert outside  # the C#5, F#4 ... (a tonal step learnt as semitones)
    for seed in range(40):
        melody = kept.generate(np.random.default_rng(seed))
        assert len(melody.notes) == 16
        assert all(p in d_minor for p in melody.pitches)
        assert all(36 <= p <= 84 for p in melody.pitches)
    # The chain walks degrees: the first melody's steps are the mode's steps of the material.
    a = kept.generate(np.random.default_rng(5))
    assert a == kept.generate(np.random.default_rng(5))


def test_the_piece_markov_takes_a_scale_or_its_name():
    m = Markov(D_MINOR_MATERIAL, notes=12, scale="D minor", low=50, high=74)
    d_minor = scale("D minor")
    for seed in range(20):
        p = m.realise(np.random.default_rng(seed), lambda name: phrase("C4"))
        assert all(x in d_minor for x in p.pitches) and len(p.notes) == 12
    with pytest.raises(PieceError, match="unknown scale"):
        Markov(D_MINOR_MATERIAL, scale="D minr")
