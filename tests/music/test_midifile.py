"""MIDI files: scores read by bars, performances written with exact ticks."""

from __future__ import annotations

import io

import mido
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.errors import PieceError
from kuatro.music import MusicalClock, Phrase, phrase
from kuatro.music.midifile import TICKS_PER_SECOND, performance_midi, read_score, seconds_to_tick, write_performance
from kuatro.sound import ControlEvent, NoteEvent


def absolute(data: bytes) -> list[tuple[int, mido.Message]]:
    mid = mido.MidiFile(file=io.BytesIO(data))
    assert mid.ticks_per_beat == 480
    tick, out = 0, []
    for msg in mido.merge_tracks(mid.tracks):
        tick += msg.time
        out.append((tick, msg))
    return out


def notes_of(data: bytes) -> list[tuple[int, int, int, int]]:
    """(on tick, off tick, channel, pitch) of every note in the file."""
    on: dict[tuple[int, int], int] = {}
    out = []
    for tick, msg in absolute(data):
        if msg.type == "note_on" and msg.velocity > 0:
            assert (msg.channel, msg.note) not in on, "note-on while the key is down"
            on[(msg.channel, msg.note)] = tick
        elif msg.type in ("note_off", "note_on"):
            out.append((on.pop((msg.channel, msg.note)), tick, msg.channel, msg.note))
    assert not on, f"notes without note-off: {on}"
    return sorted(out)


def test_seconds_map_exactly_onto_ticks():
    assert TICKS_PER_SECOND == 960
    data = performance_midi([NoteEvent(1.5, 60, 90, 0.25), NoteEvent(0.001, 62, 90, 2.0, channel=1)])
    assert notes_of(data) == [(1, 1921, 1, 62), (1440, 1680, 0, 60)]
    mid = mido.MidiFile(file=io.BytesIO(data))
    tempo = [m.tempo for m in mid.tracks[0] if m.type == "set_tempo"]
    assert tempo == [500_000]
    # mido's own seconds agree with the events' times
    assert mid.length == pytest.approx(2.001, abs=1 / 960)


def test_programs_and_all_notes_off_per_channel():
    data = performance_midi(
        [NoteEvent(0, 60, 90, 1), NoteEvent(0, 36, 90, 1, channel=9), NoteEvent(0, 48, 90, 1, channel=2)],
        programs={2: 32},
    )
    msgs = [m for _, m in absolute(data)]
    programs = {m.channel: m.program for m in msgs if m.type == "program_change"}
    assert programs == {0: 42, 2: 32}  # none on the drum channel
    assert {m.channel for m in msgs if m.type == "control_change" and m.control == 123} == {0, 2, 9}


def test_control_events_are_written_at_their_time():
    data = performance_midi([ControlEvent(0.5, 64, control=7), ControlEvent(1.0, 40), NoteEvent(1.0, 60, 90, 1)])
    found = [(t, m.type) for t, m in absolute(data) if m.type in ("control_change", "program_change", "note_on")]
    assert (480, "control_change") in found
    assert found.index((960, "program_change")) < found.index((960, "note_on"))


def test_a_restruck_key_ends_the_sounding_note_first():
    events = [NoteEvent(0.0, 60, 90, 2.0), NoteEvent(1.0, 60, 90, 2.0), NoteEvent(2.0, 60, 90, 0.5)]
    assert notes_of(performance_midi(events)) == [(0, 960, 0, 60), (960, 1920, 0, 60), (1920, 2400, 0, 60)]


def test_a_unison_sounds_once_as_long_as_the_longer():
    events = [NoteEvent(0.0, 60, 90, 1.0), NoteEvent(0.0, 60, 90, 2.0)]
    assert notes_of(performance_midi(events)) == [(0, 1920, 0, 60)]


def test_back_to_back_notes_end_before_the_next_starts():
    events = [NoteEvent(0.0, 60, 90, 1.0), NoteEvent(1.0, 60, 90, 1.0)]
    msgs = [(t, m.type, m.velocity) for t, m in absolute(performance_midi(events)) if m.type.startswith("note")]
    assert msgs[1:3] == [(960, "note_off", 0), (960, "note_on", 90)]


event_strategy = st.builds(
    NoteEvent,
    st.floats(0, 30, allow_nan=False),
    st.integers(40, 50),
    st.integers(1, 127),
    st.floats(0, 4, allow_nan=False),
    st.integers(0, 2),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(event_strategy, max_size=40), st.randoms(use_true_random=False))
def test_every_note_on_has_its_note_off_and_order_does_not_matter(events, random):
    data = performance_midi(events)
    notes = notes_of(data)
    # one note per key and start tick (unisons merge)
    assert len(notes) == len({(seconds_to_tick(e.t), e.channel, e.pitch) for e in events})
    assert all(off > on for on, off, _, _ in notes)
    shuffled = list(events)
    random.shuffle(shuffled)
    assert performance_midi(shuffled) == data  # byte-identical


def test_a_scheduled_phrase_is_exact_in_the_file(tmp_path):
    clock = MusicalClock(bpm=60, beats_per_bar=3)
    events = clock.schedule(phrase("G2+D3+B3 C4*3/2+G2*2+E3*2 B3/2"), at_s=0.25)
    path = write_performance(tmp_path / "p.mid", events)
    assert [(on, off, pitch) for on, off, _, pitch in notes_of(path.read_bytes())] == [
        (240, 1200, 43),
        (240, 1200, 50),
        (240, 1200, 59),
        (1200, 2640, 60),
        (1200, 3120, 43),
        (1200, 3120, 52),
        (2640, 3120, 59),
    ]
    assert seconds_to_tick(-1.0) == 0


# -- reading by bars ------------------------------------------------------------------------


def write_score(path, tpq: int = 96, meters=((0, 3, 4),), notes=()) -> None:
    """A small type-1 file: meters in track 0 (tick, num, den), notes (pitch, on, off) in 1."""
    mid = mido.MidiFile(type=1, ticks_per_beat=tpq)
    meta = mido.MidiTrack()
    now = 0
    for tick, num, den in meters:
        meta.append(mido.MetaMessage("time_signature", numerator=num, denominator=den, time=tick - now))
        now = tick
    events = []
    for pitch, on, off in notes:
        events += [
            (on, 1, mido.Message("note_on", note=pitch, velocity=70)),
            (off, 0, mido.Message("note_off", note=pitch)),
        ]
    track = mido.MidiTrack([mido.MetaMessage("track_name", name="cello")])
    now = 0
    for tick, _, msg in sorted(events, key=lambda e: (e[0], e[1])):
        track.append(msg.copy(time=tick - now))
        now = tick
    mid.tracks += [meta, track]
    mid.save(path)


def test_bars_follow_the_time_signatures(tmp_path):
    path = tmp_path / "s.mid"
    # 3/4 for two bars, then 6/8 (3 quarters too) and 2/4: bars start at 0, 3, 6, 9, 11
    write_score(
        path,
        meters=((0, 3, 4), (6 * 96, 6, 8), (9 * 96, 2, 4)),
        notes=[(60, 0, 96), (62, 3 * 96, 4 * 96), (64, 9 * 96, 10 * 96), (65, 11 * 96, 12 * 96)],
    )
    score = read_score(path)
    assert score.bar_starts()[:5] == [0, 3, 6, 9, 11]
    assert Phrase.from_midi(path, bars=(2, 2)).notes[0][:3] == (62, 0, 1)
    bar4 = Phrase.from_midi(path, bars=(4, 4))
    assert bar4.pitches == (64,) and bar4.length_beats == 2
    assert Phrase.from_midi(path, track="cello").pitches == (60, 62, 64, 65)
    assert Phrase.from_midi(path, track=0).pitches == ()


def test_reading_errors_are_piece_errors(tmp_path):
    path = tmp_path / "s.mid"
    write_score(path, notes=[(60, 0, 96)])
    with pytest.raises(PieceError, match="bars 2..3 do not exist"):
        Phrase.from_midi(path, bars=(2, 3))
    with pytest.raises(PieceError, match="no track 5"):
        Phrase.from_midi(path, track=5)
    with pytest.raises(PieceError, match="no track named 'viola'"):
        Phrase.from_midi(path, track="viola")
    junk = tmp_path / "junk.mid"
    junk.write_bytes(b"not midi at all")
    with pytest.raises(PieceError, match="not a readable MIDI file"):
        Phrase.from_midi(junk)
    with pytest.raises(PieceError, match="not a readable MIDI file"):
        Phrase.from_midi(tmp_path / "missing.mid")


def test_a_note_held_past_the_end_of_the_bars_is_cut(tmp_path):
    path = tmp_path / "s.mid"
    write_score(path, meters=((0, 2, 4),), notes=[(60, 0, 4 * 96), (62, 2 * 96, 3 * 96)])
    first = Phrase.from_midi(path, bars=(1, 1))
    assert first.notes[0][:3] == (60, 0, 2)
    assert np.isclose(first.length_beats, 2)
