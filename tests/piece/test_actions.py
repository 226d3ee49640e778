"""Cue logic beyond ``play`` (issue 22): held notes, loops, stop and fade, mappings switched on
and off, counters, the composer's own function, and ``any_of`` reporting the part that fired."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import mido
import numpy as np
import pytest

from kuatro.clock import VirtualClock
from kuatro.errors import PieceError
from kuatro.piece.api import (
    Piece,
    Section,
    Transition,
    above,
    any_of,
    call,
    control,
    disable,
    enable,
    every,
    fade,
    height,
    hold,
    loop,
    nth,
    phrase,
    play,
    stop,
    when,
)
from kuatro.piece.performance import Performance
from kuatro.plugins.views.midi import MidiView
from kuatro.scene import SceneFrame
from kuatro.sound import ControlEvent, NoteEvent

from .conftest import body, frame
from .test_performance import Recorder

HZ = 30.0
UP = (-0.3, 1.95, 2.0)  # the left hand above the head
RIGHT_UP = (0.3, 1.95, 2.0)


def frames(
    seconds: float, left: list[tuple[float, float]] = (), right: list[tuple[float, float]] = ()
) -> Iterator[SceneFrame]:
    """Person 0 standing; the left/right hand up during each (start, end) span."""
    for k in range(1, int(seconds * HZ) + 1):
        t = k / HZ
        moved = {}
        if any(a <= t < b for a, b in left):
            moved["HandLeft"] = UP
        if any(a <= t < b for a, b in right):
            moved["HandRight"] = RIGHT_UP
        yield frame(t, {0: body(**moved)}, new=(0,) if k == 1 else ())


def run(piece: Piece, fr: Iterator[SceneFrame], views=None) -> tuple[list, Performance]:
    events: list = []
    perf = Performance(piece, views=views or [], strict=True)
    perf.subscribe(lambda t, e, f: events.append((t, e, f)))
    perf.run(fr, VirtualClock(0.0))
    return events, perf


def left_up(name: str = "left-up", **kw) -> object:
    return above("HandLeft", "Head", name=name, refractory_s=0.2, **kw)


def test_a_held_gesture_of_2_5_s_gives_a_note_of_2_5_s_in_the_midi_file(tmp_path: Path) -> None:
    piece = Piece(
        title="Drone",
        tempo=60,
        phrases={"drone": phrase("D2+A2")},
        sections=[Section("one", when(left_up(), hold("drone")))],
    )
    path = tmp_path / "drone.mid"
    events, perf = run(piece, frames(5.0, left=[(1.0, 3.5)]), views=[MidiView(options={"file": str(path)})])
    mid = mido.MidiFile(path)
    t, on, lengths = 0.0, {}, []
    for msg in mido.merge_tracks(mid.tracks):
        t += mido.tick2second(msg.time, mid.ticks_per_beat, 1_000_000)  # 60 bpm throughout
        if msg.type == "note_on" and msg.velocity > 0:
            on[msg.note] = t
        elif msg.type in ("note_on", "note_off") and msg.note in on:
            lengths.append(t - on.pop(msg.note))
    assert len(lengths) == 2
    for length in lengths:
        assert abs(length - 2.5) <= 1.0 / HZ + 1e-3
    notes = [f for _, e, f in events if e == "note"]
    releases = [(t, f) for t, e, f in events if e == "release"]
    assert all(n["held"] and n["duration"] is None for n in notes) and len(releases) == 2
    assert abs(releases[0][0] - 3.5) <= 1.0 / HZ + 1e-9


def test_a_loop_runs_through_its_section_end_to_end_and_stops_with_it() -> None:
    piece = Piece(
        title="Loop",
        tempo=120,
        phrases={"ost": phrase("D3 A3")},  # one second a turn
        sections=[Section("one", loop("ost"), until=Transition(timeout_s=4.0)), Section("two")],
    )
    rec = Recorder()
    run(piece, frames(6.0), views=[rec])
    notes = [e for e in rec.played if isinstance(e, NoteEvent)]
    t0 = 1 / HZ  # the section begins with the first frame
    assert [round(n.t - t0, 3) for n in notes] == [round(0.5 * k, 3) for k in range(8)]  # 4 turns, end to end
    assert [n.pitch for n in notes] == [50, 57] * 4


def test_a_loop_until_a_gesture_and_one_stopped_by_name() -> None:
    piece = Piece(
        title="Loops",
        tempo=120,
        phrases={"ost": phrase("D3 A3"), "bass": phrase("D2*2")},
        sections=[
            Section(
                "one", loop("ost", until=left_up()), when(left_up(name="stopper", by=0.1), stop("bass")), loop("bass")
            )
        ],
    )
    rec = Recorder()
    run(piece, frames(5.0, left=[(2.2, 2.6)]), views=[rec])
    notes = [e for e in rec.played if isinstance(e, NoteEvent)]
    ost = [n.t for n in notes if n.pitch in (50, 57)]
    bass = [n for n in notes if n.pitch == 38]
    assert max(ost) < 3.0  # the turn under way when the hand rose (2.0..3.0 s) ends, no other
    assert [round(n.t - 1 / HZ, 3) for n in bass] == [0.0, 1.0, 2.0]
    released = [e for e in rec.played if isinstance(e, ControlEvent) and e.kind == "release"]
    assert len(released) == 1 and released[0].value == 38 and 2.2 <= released[0].t <= 2.3  # cut short at once


def test_fade_lowers_the_velocities_then_stops() -> None:
    piece = Piece(
        title="Fade",
        tempo=240,
        phrases={"pulse": phrase("D4 D4 D4 D4", velocity=100)},
        sections=[Section("one", loop("pulse", dynamics=1.0), when(left_up(), fade("pulse", 2.0)))],
    )
    rec = Recorder()
    run(piece, frames(6.0, left=[(1.0, 1.3)]), views=[rec])
    notes = [e for e in rec.played if isinstance(e, NoteEvent)]
    before = [n.velocity for n in notes if n.t < 1.0]
    during = [(n.t, n.velocity) for n in notes if n.t >= 1.0]
    assert set(before) == {100}
    assert during and all(t < 3.05 for t, _ in during)  # nothing after the fade's two seconds
    velocities = [v for _, v in during]
    assert velocities == sorted(velocities, reverse=True) and velocities[-1] < 20


def test_a_mapping_switched_off_and_on_sends_nothing_meanwhile() -> None:
    cc = control(cc=74, source=height("HandRight"), range=(0.8, 2.0), smooth_s=0.0, name="bright")
    piece = Piece(
        title="Switch",
        phrases={"a": phrase("G3")},
        controls=[cc],
        sections=[
            Section(
                "one",
                when(left_up(), disable("bright")),
                when(above("HandLeft", 0.5, name="low", refractory_s=0) & ~left_up(), "a"),
            ),
        ],
    )

    def fr() -> Iterator[SceneFrame]:
        for k in range(1, 121):
            t = k / HZ
            moved = {"HandRight": (0.3, 0.9 + 0.25 * t, 2.0)}  # the right hand rises steadily
            if 1.0 <= t < 1.3:
                moved["HandLeft"] = UP
            yield frame(t, {0: body(**moved)}, new=(0,) if k == 1 else ())

    rec = Recorder()
    run(piece, fr(), views=[rec])
    sent = [e.t for e in rec.played if isinstance(e, ControlEvent) and e.kind == "midi" and e.control == 74]
    assert sent and max(sent) < 1.05  # off from the raise on
    piece2 = Piece(
        title="Switch",
        phrases={"a": phrase("G3")},
        controls=[cc],
        sections=[
            Section("one", when(left_up(), disable(cc)), when(left_up(name="again", hold_s=1.0), enable("bright"))),
        ],
    )
    with pytest.raises(PieceError, match="no mapping is called 'brite'"):
        Piece(title="x", controls=[cc], sections=[Section("one", when(left_up(), disable("brite")))])
    assert piece2.sections[0].cues[1].actions[0].on


def test_every_and_nth_count_the_cue_s_firings() -> None:
    piece = Piece(
        title="Count",
        phrases={"a": phrase("G3"), "b": phrase("B3"), "c": phrase("D4")},
        sections=[Section("one", when(left_up(), "a", every(2, play("b")), nth(3, play("c"))))],
    )
    rec = Recorder()
    run(piece, frames(8.0, left=[(k + 0.5, k + 0.8) for k in range(6)]), views=[rec])
    pitches = [e.pitch for e in rec.played if isinstance(e, NoteEvent)]
    assert pitches.count(55) == 6 and pitches.count(59) == 3 and pitches.count(62) == 1


def test_the_composers_function_gets_the_moment_and_may_return_an_action() -> None:
    seen = []

    def decide(moment):
        seen.append((moment.section, moment.person, moment.count, moment.gesture))
        moment.vars["n"] = moment.vars.get("n", 0) + 1
        return play("high") if moment.vars["n"] == 2 else None

    piece = Piece(
        title="Call",
        phrases={"high": phrase("G5")},
        sections=[Section("one", when(left_up(), decide, call(lambda: seen.append("no argument"))))],
    )
    rec = Recorder()
    run(piece, frames(4.0, left=[(0.5, 0.8), (1.5, 1.8), (2.5, 2.8)]), views=[rec])
    assert seen[0] == ("one", 0, 1, "left-up") and seen[1] == "no argument" and seen[4] == ("one", 0, 3, "left-up")
    assert [e.pitch for e in rec.played if isinstance(e, NoteEvent)] == [79]

    def two(a, b):
        return None

    with pytest.raises(PieceError, match=r"call\(two\): the function must take one argument"):
        when(left_up(), two)


def test_stop_names_are_checked_when_the_piece_is_made() -> None:
    with pytest.raises(PieceError, match="no loop, hold or play is called 'ostinat' \\(did you mean 'ostinato'"):
        Piece(
            title="x",
            phrases={"ostinato": phrase("D3")},
            sections=[Section("one", loop("ostinato"), when(left_up(), stop("ostinat")))],
        )


def test_any_of_reports_the_part_that_fired_and_a_two_hand_raise_fires_once() -> None:
    either = any_of(above("HandLeft", "Head", name="left"), above("HandRight", "Head", name="right"), name="either")
    piece = Piece(
        title="Either", phrases={"a": phrase("G3")}, sections=[Section("one", when(either, play("a", quantise=None)))]
    )
    events, _ = run(piece, frames(4.0, right=[(0.5, 1.0), (2.0, 2.5)], left=[(2.0, 2.5)]))
    triggers = [f for _, e, f in events if e == "trigger"]
    assert len(triggers) == 2  # the right hand alone, then both hands at once: once
    assert triggers[0]["part"] == "right" and triggers[0]["position"][0] > 0.2  # where the right hand is


def test_a_loop_plays_an_endless_pattern_on_a_bar_a_turn_without_restarting() -> None:
    from kuatro.piece.api import notes, walk

    drift = notes(pitch=walk(60, step=1, low=48, high=72), duration=1.0, name="drift")  # endless: one note a beat
    piece = Piece(
        title="Drift",
        tempo=120,
        beats_per_bar=4,
        phrases={"drift": drift},
        sections=[Section("one", loop("drift", dynamics=1.0), until=Transition(timeout_s=6.0)), Section("two")],
    )
    rec = Recorder()
    events, _ = run(piece, frames(8.0), views=[rec])
    played = [e for e in rec.played if isinstance(e, NoteEvent)]
    t0 = 1 / HZ
    assert [round(n.t - t0, 3) for n in played] == [
        round(0.5 * k, 3) for k in range(12)
    ]  # 3 bars of 4 beats, end to end
    # One walk, not restarted at each bar: the stream's first twelve events under the seed (0).
    stream = drift.stream(np.random.default_rng(0))
    assert [n.pitch for n in played] == [next(stream).pitch for _ in range(12)]
    assert [f["phrase"] for _, e, f in events if e == "trigger"] == ["drift"]


def test_a_release_reaches_osc_as_its_own_message_and_ends_the_note_in_a_file() -> None:
    from kuatro.plugins.views.osc.events import sound_message
    from kuatro.sound import release_of, released

    note = NoteEvent(1.0, 62, 90, 600.0, channel=2, source="one/up/drone")
    message = sound_message(release_of(note, 3.5))
    assert message is not None and message.startswith(b"/kuatro/release\x00")
    (shortened,) = released([note, release_of(note, 3.5)])
    assert isinstance(shortened, NoteEvent) and shortened.duration_s == 2.5 and shortened.pitch == 62
