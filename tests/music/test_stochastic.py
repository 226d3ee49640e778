"""Chance that repeats itself for a seed: weighted choice, Markov chains, generated phrases."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.errors import PieceError
from kuatro.music import Choice, MarkovChain, Phrase, PhraseMarkov, humanize, phrase
from kuatro.music.stochastic import phrase_steps

descent = phrase("A3/4 F#3 D3 C3 B2*3/4 G2/4 B2 D3 G3 A3", name="descent")
turn = phrase("G3/4 C#4 D4 C#4 D4 A3 G3 F#3 E3 G3 F#3 D3", name="turn")
cadence = phrase("D3/4 G3 A3 F#3 G3*1 G2", name="cadence")


def test_choice_is_the_same_for_the_same_seed():
    weights = {descent: 3, turn: 2, cadence: 1}
    a = Choice(weights).take(50, np.random.default_rng(7))
    b = Choice(weights, np.random.default_rng(7)).take(50)
    assert a == b
    assert a != Choice(weights).take(50, np.random.default_rng(8))


@settings(max_examples=100, deadline=None)
@given(st.dictionaries(st.sampled_from("abcdef"), st.floats(0.01, 10), min_size=2), st.integers(0, 2**32 - 1))
def test_choice_never_repeats_immediately(weights, seed):
    draws = Choice(weights).take(60, np.random.default_rng(seed))
    assert all(x != y for x, y in zip(draws, draws[1:]))
    assert set(draws) <= set(weights)


def test_choice_follows_the_weights_among_the_others():
    draws = Choice({"a": 8, "b": 1, "c": 1}).take(6000, np.random.default_rng(1))
    count = Counter(draws)
    # Without repeats "a" can come at most every other draw, and comes nearly that often.
    assert 0.40 < count["a"] / len(draws) <= 0.5
    assert abs(count["b"] - count["c"]) < 0.1 * count["b"]


def test_choice_edge_cases():
    assert Choice({"only": 1}).take(3, np.random.default_rng(0)) == ["only"] * 3
    assert Choice({"a": 1, "b": 0}).take(3, np.random.default_rng(0)) == ["a"] * 3
    assert Choice({"a": 1, "b": 1}, repeat=True).take(200, np.random.default_rng(0)).count("a") > 60
    assert set(Choice(["x", "y"]).take(10, np.random.default_rng(0))) == {"x", "y"}
    for bad in ({}, {"a": 0}, {"a": -1}, {"a": float("nan")}):
        with pytest.raises(PieceError):
            Choice(bad)
    with pytest.raises(PieceError, match="no random generator"):
        Choice({"a": 1}).choose()


def test_markov_chain_follows_only_seen_transitions():
    chain = MarkovChain.train([list("abcabd"), list("bca")])
    seen = {("a", "b"), ("b", "c"), ("c", "a"), ("b", "d")}
    states = chain.generate(np.random.default_rng(3), 200)
    assert len(states) == 200
    steps = set(zip(states, states[1:]))
    restarts = {(x, y) for x, y in steps if (x, y) not in seen}
    assert all(x == "d" for x, _ in restarts)  # only after the dead end "d"
    assert chain.generate(np.random.default_rng(3), 50) == chain.generate(np.random.default_rng(3), 50)
    assert chain.successors(["b"]) == {"c": 2, "d": 1}


def test_markov_walk_one_state_at_a_time():
    chain = MarkovChain.train([[descent, turn, cadence], [turn, descent]])
    rng = np.random.default_rng(5)
    walk = [chain.choose(rng) for _ in range(30)]
    again = MarkovChain.train([[descent, turn, cadence], [turn, descent]], rng=np.random.default_rng(5))
    assert [again.choose() for _ in range(30)] == walk
    assert set(walk) <= {descent, turn, cadence}


def test_markov_of_higher_order():
    chain = MarkovChain.train([list("abcabd")], order=2)
    states = chain.generate(np.random.default_rng(0), 30)
    assert "".join(states).startswith("ab")
    with pytest.raises(PieceError):
        MarkovChain.train([["a"]], order=2)


def test_phrase_markov_generates_phrases_in_the_idiom():
    melody = PhraseMarkov([descent, turn, cadence], notes=24, low=40, high=64)
    a = melody.generate(np.random.default_rng(11))
    assert a == melody.generate(np.random.default_rng(11))
    assert a != melody.generate(np.random.default_rng(12))
    assert isinstance(a, Phrase) and len(a) == 24
    assert all(40 <= n.pitch <= 64 for n in a)
    # Every interval between successive notes is one the sources contain (or a restart/fold).
    source_intervals = {s[0] for p in (descent, turn, cadence) for s in phrase_steps(p)} - {None}
    moves = [b.pitch - x.pitch for x, b in zip(a.notes, a.notes[1:])]
    assert sum(m in source_intervals for m in moves) >= 0.7 * len(moves)
    # The rhythm comes from the sources: every inter-onset time is one of theirs.
    source_steps = {s[2] for p in (descent, turn, cadence) for s in phrase_steps(p)}
    onsets = a.onsets
    assert {round(y - x, 6) for x, y in zip(onsets, onsets[1:])} <= {round(s, 6) for s in source_steps}


def test_phrase_markov_in_pitch_mode_keeps_the_pitches():
    melody = PhraseMarkov([descent, turn], intervals=False, notes=30)
    p = melody.generate(np.random.default_rng(2))
    assert set(p.pitches) <= set(descent.pitches) | set(turn.pitches)


def test_phrase_markov_with_chords():
    chords = phrase("G2+D3+B3 C4*3/2+G2*2+E3*2 B3/2 D2+A2+F#3/2 E3/4 D3")
    p = PhraseMarkov([chords], notes=10).generate(np.random.default_rng(4), start_pitch=59)
    assert any(len([n for n in p if n.onset_beats == t]) > 1 for t in p.onsets)


def test_humanize_is_small_and_seeded():
    h = humanize(turn, np.random.default_rng(1), timing_beats=0.01, velocity=4)
    assert h == humanize(turn, np.random.default_rng(1), timing_beats=0.01, velocity=4)
    assert h != turn
    assert sorted(h.pitches) == sorted(turn.pitches)
    # Jitter of 0.01 beat cannot reorder sixteenths: notes pair up in order.
    assert max(abs(a.onset_beats - b.onset_beats) for a, b in zip(h, turn)) < 0.06
    assert max(abs(a.velocity - b.velocity) for a, b in zip(h, turn)) < 20
