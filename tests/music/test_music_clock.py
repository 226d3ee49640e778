"""The musical clock: beats and seconds under tempo changes, quantisation, scheduling."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.errors import PieceError
from kuatro.music import MusicalClock, phrase, velocity_from_speed
from kuatro.sound import NoteEvent


def test_beats_and_seconds_at_one_tempo():
    clock = MusicalClock(bpm=60, start_s=10.0, beats_per_bar=3)
    assert clock.beats_at(10.0) == 0
    assert clock.beats_at(13.5) == 3.5
    assert clock.seconds_at(6) == 16.0
    assert clock.bar_at(13.5) == (2, 0.5)
    assert clock.beats_at(9.0) == -1  # before the start, at the first tempo


def test_tempo_changes_apply_from_their_time_on():
    clock = MusicalClock(bpm=60)
    clock.set_tempo(120, at_s=4.0)  # beat 4 at 4 s, then two beats a second
    assert clock.beats_at(5.0) == 6.0
    assert clock.seconds_at(8) == 6.0
    assert clock.tempo_at(3.9) == 60 and clock.tempo_at(4.0) == 120
    clock.set_tempo(30, at_s=6.0)
    assert clock.seconds_at(9) == 8.0
    with pytest.raises(PieceError, match="before the last tempo change"):
        clock.set_tempo(90, at_s=5.0)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.1, 20), st.floats(20, 240)), max_size=5),
    st.floats(-5, 100),
)
def test_seconds_at_inverts_beats_at(changes, t):
    clock = MusicalClock(bpm=72)
    at = 0.0
    for gap, bpm in changes:
        at += gap
        clock.set_tempo(bpm, at_s=at)
    assert clock.seconds_at(clock.beats_at(t)) == pytest.approx(t, abs=1e-9)


def test_quantise_to_the_next_beat_or_bar():
    clock = MusicalClock(bpm=120, beats_per_bar=3)  # a beat every 0.5 s, a bar every 1.5 s
    assert clock.quantise(0.6, "beat") == 1.0
    assert clock.quantise(1.0, "beat") == 1.0  # on the grid already
    assert clock.quantise(1.0 + 1e-12, "beat") == 1.0  # float noise is not lateness
    assert clock.quantise(0.1, "bar") == 1.5
    assert clock.quantise(0.3, 0.5) == 0.5  # half beats: every 0.25 s
    assert clock.quantise(0.3, None) == 0.3
    with pytest.raises(PieceError):
        clock.quantise(0.3, "semiquaver")


def test_schedule_places_notes_in_performance_seconds():
    clock = MusicalClock(bpm=120, beats_per_bar=3)
    p = phrase("G2+D3 A3/2@100 B3")
    events = clock.schedule(
        p, at_s=2.2, velocity_scale=0.5, channel=2, position=(1.0, 0.0, 2.0), source="intro/rise/x", quantise="beat"
    )
    assert events == [
        NoteEvent(2.5, 43, 40, 0.5, 2, (1.0, 0.0, 2.0), "intro/rise/x"),
        NoteEvent(2.5, 50, 40, 0.5, 2, (1.0, 0.0, 2.0), "intro/rise/x"),
        NoteEvent(3.0, 57, 50, 0.25, 2, (1.0, 0.0, 2.0), "intro/rise/x"),
        NoteEvent(3.25, 59, 40, 0.25, 2, (1.0, 0.0, 2.0), "intro/rise/x"),
    ]
    assert clock.duration_s(p, 2.5) == 1.0


def test_schedule_follows_tempo_changes_inside_the_phrase():
    clock = MusicalClock(bpm=60)
    clock.set_tempo(120, at_s=1.0)
    events = clock.schedule(phrase("C4 D4 E4"), at_s=0.0)
    assert [e.t for e in events] == [0.0, 1.0, 1.5]
    assert [e.duration_s for e in events] == [1.0, 0.5, 0.5]


def test_the_clock_default_grid_and_overriding_it():
    clock = MusicalClock(bpm=60, beats_per_bar=3, quantise="bar")
    assert clock.schedule(phrase("C4"), at_s=0.5)[0].t == 3.0
    assert clock.schedule(phrase("C4"), at_s=0.5, quantise=None)[0].t == 0.5
    with pytest.raises(PieceError):
        MusicalClock(quantise=-1)


def test_velocities_stay_midi_velocities():
    clock = MusicalClock()
    assert clock.schedule(phrase("C4@100"), 0, velocity_scale=3.0)[0].velocity == 127
    assert clock.schedule(phrase("C4@100"), 0, velocity_scale=0.0)[0].velocity == 1
    with pytest.raises(PieceError):
        clock.schedule(phrase("C4"), 0, velocity_scale=float("nan"))


def test_velocity_from_speed():
    assert velocity_from_speed(0.0) == pytest.approx(0.35)
    assert velocity_from_speed(10.0) == pytest.approx(1.3)
    speeds = np.array([0.0, 0.2, 0.5, 1.0, 2.0, 2.5, np.nan])
    scales = velocity_from_speed(speeds)
    assert scales.shape == (7,)
    assert np.all(np.diff(scales[:6]) >= 0) and scales[1] < scales[3] < scales[5]
    assert scales[-1] == pytest.approx(0.35)  # an untracked joint is still
    assert isinstance(velocity_from_speed(1.0), float)
