"""Patterns: sequences, weighted choices, walks, ranges, Euclidean rhythms, mini-notation and the
note events they make, deterministic under a seed."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.errors import PieceError
from kuatro.music import Phrase, phrase
from kuatro.music.patterns import (
    Event,
    Pattern,
    choose,
    euclid,
    euclidean,
    mini,
    notes,
    seq,
    series,
    shuffle,
    snap,
    stutter,
    walk,
    white,
)
from kuatro.music.scales import SCALES, chord, scale
from kuatro.piece.material import realise


def text(rhythm: tuple[bool, ...]) -> str:
    return "".join("x" if hit else "." for hit in rhythm)


def test_euclidean_rhythms_by_hand():
    assert text(euclidean(3, 8)) == "x..x..x."  # the tresillo
    assert text(euclidean(5, 8)) == "x.xx.xx."  # the cinquillo
    assert text(euclidean(2, 5)) == "x.x.."
    assert text(euclidean(4, 12)) == "x..x..x..x.."
    assert text(euclidean(0, 4)) == "...." and text(euclidean(4, 4)) == "xxxx"
    assert text(euclidean(3, 8, rotate=1)) == "..x..x.x"
    assert euclid(3, 8).take(8) == [1, None, None, 1, None, None, 1, None]
    with pytest.raises(PieceError, match=r"E\(9,8\)"):
        euclidean(9, 8)


def test_euclid_draws_its_hits_from_a_pattern():
    ostinato = euclid(3, 8, on=seq(["D3", "A3"]), off="~")
    assert ostinato.take(16) == ["D3", "~", "~", "A3", "~", "~", "D3", "~", "A3", "~", "~", "D3", "~", "~", "A3", "~"]
    assert ostinato.period == 16


def test_sequences_repeat_and_nest():
    assert seq([1, 2, 3]).take(7) == [1, 2, 3, 1, 2, 3, 1]
    assert list(seq([1, 2], repeats=2).stream()) == [1, 2, 1, 2]
    # A finite pattern inside plays through at each turn; an endless one gives one value a turn.
    assert seq([60, seq([1, 2], repeats=2)]).take(10) == [60, 1, 2, 1, 2, 60, 1, 2, 1, 2]
    assert seq([60, seq([1, 2])]).take(6) == [60, 1, 60, 2, 60, 1]
    assert seq([seq([1, 2], repeats=1), seq([7, 8, 9], repeats=1)], repeats=2).take(20) == [1, 2, 7, 8, 9] * 2
    with pytest.raises(PieceError, match="empty"):
        seq([])
    with pytest.raises(PieceError, match="repeats"):
        seq([1], repeats=0)


def test_ranges_stutters_and_arithmetic():
    assert series(60, 67, 2).take(5) == [60, 62, 64, 66, 60]
    assert series(0, 1, 0.25, repeats=1).take(9) == [0.0, 0.25, 0.5, 0.75]
    assert series(5, 0, -2, repeats=1).take(9) == [5, 3, 1]
    with pytest.raises(PieceError, match="empty"):
        series(0, 5, -1)
    assert stutter(seq([1, 2]), 3).take(7) == [1, 1, 1, 2, 2, 2, 1]
    assert (seq([0, 4, 7]) + 60).take(3) == [60, 64, 67]
    assert (seq(["D4", None, chord("Dm")]) + 12).take(3) == [74, None, (74, 77, 81)]
    assert (2 * seq([1, 2]) - 1).take(2) == [1, 3]


def test_weighted_choice_follows_its_weights_and_the_seed():
    draws = choose({"a": 3, "b": 1}).take(4000, 1)
    count = Counter(draws)
    assert 0.72 < count["a"] / 4000 < 0.78
    assert choose({"a": 3, "b": 1}).take(50, 7) == choose({"a": 3, "b": 1}).take(50, np.random.default_rng(7))
    no_repeats = choose(["x", "y", "z"], repeat=False).take(200, 3)
    assert all(a != b for a, b in zip(no_repeats, no_repeats[1:]))
    assert choose([1, 2], events=5).take(10, 0).__len__() == 5
    with pytest.raises(PieceError, match="weight"):
        choose({"a": -1})
    with pytest.raises(PieceError, match="draws at random"):
        choose([1, 2]).take(3)  # no generator, no seed: no hidden randomness


def test_shuffle_plays_each_item_once_per_turn():
    values = shuffle([1, 2, 3, 4]).take(40, 5)
    for turn in range(10):
        assert sorted(values[4 * turn : 4 * turn + 4]) == [1, 2, 3, 4]


def test_walks_stay_within_their_bounds_and_move_by_their_steps():
    values = walk("D4", step=2, low="A3", high="D5").take(500, 11)
    assert values[0] == 62
    assert all(57 <= v <= 74 for v in values)
    assert all(abs(b - a) <= 2 for a, b in zip(values, values[1:]))
    assert len(set(values)) > 10
    steps = walk(0, step=[-3, 5], low=-20, high=20).take(100, 2)
    assert all(-20 <= v <= 20 for v in steps)
    assert all(isinstance(v, float) for v in walk(0.5, step=0.1).take(10, 1))
    with pytest.raises(PieceError, match="outside low..high"):
        walk(90, low=0, high=10)


def test_white_noise_whole_or_real():
    whole = white(1, 3).take(300, 4)
    assert set(whole) == {1, 2, 3}
    real = white(0.0, 0.5).take(300, 4)
    assert all(0.0 <= v < 0.5 for v in real) and len(set(real)) == 300
    assert set(white("C4", "D4").take(100, 1)) == {60, 61, 62}


def test_mini_notation_by_hand():
    assert mini("c4 e4 ~ g4").phrase(events=4) == phrase("C4 E4 r G4")
    assert mini("c4 [d4 e4] f4@2", repeats=1).phrase() == phrase("C4 D4/2 E4/2 F4*2")
    assert mini("c4!3 ~", step=0.5, repeats=1).phrase() == phrase("C4/2 C4 C4 r")
    assert mini("c4*2 g4", repeats=1).phrase() == phrase("C4/2 C4 G4*1")
    assert mini("c4+e4+g4 ~", repeats=1).phrase() == phrase("C4+E4+G4 r")
    assert mini("<c4 e4> g4", repeats=4).phrase() == phrase("C4 G4 E4 G4 C4 G4 E4 G4")
    assert mini("<c4 <e4 g4>>", repeats=4).phrase() == phrase("C4 E4 C4 G4")  # Tidal's nested turns
    assert mini("c4(3,8)", step=2, repeats=1).phrase() == phrase("C4/4 r*1/2 C4/4 r*1/2 C4/4 r/4")
    assert mini("60 62 ~", repeats=1).phrase() == phrase("C4 D4 r")
    assert mini("c4 e4 ~ g4").period == 4
    assert mini("c4 <e4 g4 b4>").period == 6


def test_mini_notation_chance_is_drawn_from_the_seed():
    m = mini("c4 [e4 | g4] b4?", repeats=30)
    a, b = m.phrase(5), m.phrase(5)
    assert a == b
    assert {p for p in a.pitches} == {60, 64, 67, 71}
    assert m.period is None
    with pytest.raises(PieceError, match="at random"):
        m.phrase()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("c4 [e4 g4", "ends too soon"),
        ("c4 h4", "column 4: cannot read 'h4'"),
        ("c4 ] e4", "unexpected"),
        ("c4(3)", r"\(hits,steps\)"),
        ("c4 | e4", "brackets"),
        ("[ ]", "nothing to play"),
    ],
)
def test_mini_notation_errors_name_the_place(text, message):
    with pytest.raises(PieceError, match=message):
        mini(text)


def test_notes_bind_one_pattern_per_key():
    line = notes(pitch=seq(["D4", "F4", "A4"]), duration=seq([1, 0.5]), velocity=seq([100, 60]), channel=2, events=4)
    events = list(line.stream())
    assert [e.pitch for e in events] == [62, 65, 69, 62]
    assert [e.onset_beats for e in events] == [0.0, 1.0, 1.5, 2.5]
    assert line.phrase() == phrase("D4@100 F4/2@60 A4*1@100 D4/2@60", channel=2)
    assert isinstance(events[0], Event) and events[0].notes()[0].channel == 2
    # The shortest key ends the stream; a list is a sequence.
    assert len(list(notes(pitch=seq([60, 62], repeats=1), duration=[1, 2, 3]).stream())) == 2


def test_notes_play_chords_rests_degrees_and_lengths():
    chords = notes(pitch=[chord("Dm7"), chord("G7"), chord("Cmaj7/E"), "~"], duration=2, length=1.5, events=4).phrase()
    assert chords.pitches == (62, 65, 69, 72, 67, 71, 74, 77, 52, 60, 64, 67, 71)
    assert chords.length_beats == 8 and {n.duration_beats for n in chords} == {1.5}
    d = scale("D", "dorian")
    degrees = notes(degree=seq([0, 2, 4, -1]), scale=d, duration=0.5, events=4).phrase()
    assert degrees == phrase("D4/2 F4 A4 C4")
    up = notes(degree=seq([0]), scale=d, transpose=12, events=1).phrase()
    assert up.pitches == (74,)
    with pytest.raises(PieceError, match="needs scale="):
        notes(degree=[0, 1])
    with pytest.raises(PieceError, match="not both"):
        notes(pitch=60, degree=0, scale=d)


def test_notes_amend_a_base_and_its_rests_stay_rests():
    amended = notes("d4 f4 ~ a4", velocity=seq([100, 50]), duration=0.5).phrase(events=4)
    assert amended == phrase("D4/2@100 F4@50 r A4@50")
    pitched = notes(mini("c4 ~ c4 c4"), pitch=seq([67, 69, 71, 72]), events=4).phrase()
    assert pitched == phrase("G4 r B4 C5")  # the rest is kept; pitch= moves on every event


def test_an_endless_pattern_needs_a_bound_to_become_a_phrase():
    endless = notes(pitch=walk(60, low=48, high=72), name="drift")
    assert endless.endless
    with pytest.raises(PieceError, match="drift never ends: give it events=N"):
        endless(np.random.default_rng(1))
    assert len(endless.phrase(1, events=8).notes) == 8
    cut = notes(pitch=60, duration=1.5).phrase(beats=4)
    assert cut == Phrase([(60, 0, 1.5), (60, 1.5, 1.5), (60, 3, 1)], 4)


def test_bad_event_values_are_named():
    with pytest.raises(PieceError, match="event 1: duration is a positive number"):
        notes(pitch=60, duration=seq([1, 0]), events=3).phrase()
    with pytest.raises(PieceError, match="event 0: pitch 130 is outside"):
        notes(pitch=120, transpose=10, events=1).phrase()
    with pytest.raises(PieceError, match="'X9' is not a pitch name"):
        notes(pitch="X9", events=1).phrase()
    with pytest.raises(PieceError, match=r"'Dm7' is not a pitch name: the chord is chord\('Dm7'\)"):
        notes(pitch="Dm7", events=1).phrase()
    with pytest.raises(PieceError, match="channel is 0..15"):
        notes(pitch=60, channel=16, events=1).phrase()
    # A velocity pattern that strays is kept within MIDI's range.
    assert [n.velocity for n in notes(pitch=60, velocity=seq([0, 200]), events=2).phrase()] == [1, 127]


def test_a_note_pattern_is_material_a_cue_can_play():
    ostinato = notes(
        pitch=euclid(3, 8, on=seq(["D3", "A3", "F3"])),
        duration=0.5,
        scale=scale("D dorian"),
        events=16,
        name="ostinato",
    )
    p = realise(ostinato, np.random.default_rng(0), lambda name: phrase("C4"))
    assert p.name == "ostinato" and p.length_beats == 8
    assert p.pitches == (50, 57, 53, 50, 57, 53)


def test_the_same_seed_gives_the_same_music():
    def melody(seed):
        s = scale("E", "phrygian")
        return notes(
            pitch=snap(walk("E4", step=3, low="B3", high="E5"), s),
            duration=choose({0.5: 3, 1.0: 1}),
            velocity=white(50, 100),
            events=32,
        ).phrase(seed)

    assert melody(3) == melody(3)
    assert melody(3) != melody(4)
    assert melody(np.random.default_rng(3)) == melody(3)


# -- laws ------------------------------------------------------------------------------


values = st.one_of(st.integers(40, 80), st.none())
leaves = st.one_of(
    st.lists(values, min_size=1, max_size=5).map(seq),
    st.tuples(st.integers(1, 8), st.integers(1, 8)).map(lambda hk: euclid(min(hk), max(hk), on=seq([60, 62, 64]))),
    st.integers(40, 80).map(lambda v: series(v, v + 7, 2)),
    st.lists(
        st.sampled_from(["c4", "e4", "~", "[d4 f4]", "<g4 a4 b4>", "b4!2", "c5@2", "e4(3,8)", "c4+g4"]),
        min_size=1,
        max_size=5,
    )
    .map(" ".join)
    .map(lambda t: mini(t).map(lambda e: (e.pitch, e.duration_beats))),
)


def _combine(children):
    return st.one_of(
        st.lists(st.one_of(children, values), min_size=1, max_size=4).map(seq),
        st.tuples(children, st.integers(1, 3)).map(lambda ct: stutter(ct[0], ct[1])),
        st.tuples(children, children).map(lambda ab: seq([ab[0], ab[1]]).map(lambda v: v)),
        st.tuples(children, st.integers(-12, 12)).map(lambda ct: ct[0].map(lambda v: (v, ct[1]))),
    )


periodic = st.recursive(leaves, _combine, max_leaves=6)


@settings(max_examples=200, deadline=None)
@given(periodic)
def test_a_pattern_of_period_n_repeats_after_n_events(p: Pattern):
    n = p.period
    assert n is not None and n >= 1
    out = p.take(3 * n + 5)
    assert all(out[i] == out[i + n] for i in range(len(out) - n))


@settings(max_examples=150, deadline=None)
@given(
    st.sampled_from(sorted(SCALES)),
    st.integers(0, 11),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["walk", "white", "choose", "chords"]),
)
def test_every_note_of_a_scale_snapped_pattern_is_in_the_scale(mode, tonic, seed, kind):
    s = scale(60 + tonic, mode)
    source = {
        "walk": walk(60, step=5, low=30, high=100),
        "white": white(20, 110),
        "choose": choose([61, 66, "Bb3", None]),
        "chords": choose([chord("Dm7"), chord("F#7"), chord("Ebmaj7/G")]),
    }[kind]
    for p in (
        notes(pitch=source, scale=s, events=40).phrase(seed),
        notes(pitch=snap(source, s), events=40).phrase(seed),
    ):
        assert all(x in s for x in p.pitches)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_random_patterns_are_deterministic_under_a_seed(seed):
    p = seq([walk(60, low=50, high=70), choose({1: 2, 2: 1}), shuffle([5, 6, 7], repeats=1), white(0.0, 1.0)])
    assert p.take(60, seed) == p.take(60, np.random.default_rng(seed))
    m = mini("c4 [e4 | g4]? <a4 b4>", step=0.5)
    assert m.phrase(seed, events=30) == m.phrase(seed, events=30)


numeric = st.one_of(
    st.lists(st.integers(0, 20), min_size=1, max_size=6).map(seq),
    st.tuples(st.integers(1, 7), st.integers(1, 7)).map(lambda hk: euclid(min(hk), max(hk), off=0)),
    st.integers(0, 10).map(lambda v: series(v, v + 9, 3)),
)


@settings(max_examples=150, deadline=None)
@given(numeric, numeric, st.sampled_from(["+", "-", "*"]))
def test_arithmetic_of_periodic_patterns_repeats_after_the_lcm(a, b, op):
    p = {"+": a + b, "-": a - b, "*": a * b}[op]
    assert p.period == math.lcm(a.period, b.period)
    out = p.take(3 * p.period + 3)
    assert all(out[i] == out[i + p.period] for i in range(len(out) - p.period))
