"""The ``osc`` view's ``events=1``: a piece's sections, triggers, notes and controls as OSC
(SPEC.md §7), with the type tags a SuperCollider or Max patch is written for."""

from __future__ import annotations

import shutil
import socket
import time

import numpy as np
import pytest
from pythonosc.osc_message import OscMessage
from pythonosc.parsing import osc_types

from bodies import STANDING
from conftest import free_udp_port, start_oscdump
from kuatro.clock import VirtualClock
from kuatro.piece.api import Piece, Section, Transition, above, phrase, play, when
from kuatro.piece.performance import Performance
from kuatro.plugins.views.osc import OscView
from kuatro.plugins.views.osc.events import performance_message, sound_message
from kuatro.scene import SceneFrame
from kuatro.skeleton import JOINT_INDEX
from kuatro.sound import ControlEvent, NoteEvent
from kuatro.viewhost import Show

TAGS = {
    "/kuatro/section": "s",
    "/kuatro/trigger": "sssifff",
    "/kuatro/note": "iififff",
    "/kuatro/control": "sf",
    "/kuatro/transition": "sss",
    "/kuatro/end": "ssi",
}


def parsed(data: bytes) -> tuple[str, str, list]:
    address, i = osc_types.get_string(data, 0)
    tags, _ = osc_types.get_string(data, i)
    return address, tags.lstrip(","), OscMessage(data).params


def test_each_event_has_its_type_tags_whatever_the_python_types():
    note = NoteEvent(t=1.0, pitch=60, velocity=90, duration_s=1, channel=2, position=(1, 2, 3))
    assert parsed(sound_message(note)) == ("/kuatro/note", "iififff", [60, 90, 1.0, 2, 1.0, 2.0, 3.0])
    assert parsed(sound_message(NoteEvent(t=0, pitch=61, velocity=1, duration_s=0.5))) == (
        "/kuatro/note",
        "iififff",
        [61, 1, 0.5, 0, 0.0, 0.0, 0.0],
    )
    assert parsed(sound_message(ControlEvent(t=0, value=64, control=7))) == ("/kuatro/control", "sf", ["cc7", 64.0])
    assert parsed(sound_message(ControlEvent(t=0, value=42, control=None, channel=3))) == (
        "/kuatro/control",
        "sf",
        ["program/3", 42.0],
    )
    mapped = ControlEvent(t=0, value=94, control=74, name="brightness", level=0.74)
    assert parsed(sound_message(mapped)) == ("/kuatro/control", "sf", ["brightness", pytest.approx(0.74)])
    assert parsed(sound_message(ControlEvent(t=0, value=-100, kind="bend", channel=1))) == (
        "/kuatro/control",
        "sf",
        ["bend/1", -100.0],
    )
    assert sound_message(ControlEvent(t=0, value=0, kind="marker", name="I. Threshold")) is None
    assert sound_message(ControlEvent(t=0, value=3, control=4, kind="metre", name="metre")) is None
    assert parsed(performance_message("section", {"section": "I. Threshold", "index": 0})) == (
        "/kuatro/section",
        "s",
        ["I. Threshold"],
    )
    trig = {"section": "one", "gesture": "left-hand-rises", "phrase": "call", "person": 4, "position": [0.5, 1, 2]}
    assert parsed(performance_message("trigger", trig)) == (
        "/kuatro/trigger",
        "sssifff",
        ["one", "left-hand-rises", "call", 4, 0.5, 1.0, 2.0],
    )
    nobody = dict(trig, person=None, position=None)
    assert parsed(performance_message("trigger", nobody))[2][3:] == [-1, 0.0, 0.0, 0.0]
    assert performance_message("note", {}) is None  # notes come through play()


def study() -> Piece:
    hand_up = above("HandLeft", "Head", name="left-hand-rises")
    return Piece(
        title="Study",
        tempo=120,
        program=5,
        phrases={"call": phrase("G3 B3 D4")},
        sections=[
            Section("one", when(hand_up, play("call")), until=Transition(timeout_s=1.5)),
            Section("two", when(hand_up, play("call", channel=1)), until=Transition(timeout_s=1.5)),
        ],
    )


def frames(seconds: float = 4.0, hz: float = 30.0):
    for k in range(1, int(seconds * hz) + 1):
        t = k / hz
        p = STANDING + (0.5, 0.0, 2.0)
        if any(a <= t < a + 0.3 for a in (0.5, 2.0)):
            p = p.copy()
            p[JOINT_INDEX["HandLeft"]] = (0.2, 1.95, 2.0)
        yield SceneFrame(
            t=100.0 + t,
            user_ids=np.array([0]),
            positions=p[None],
            confidence=np.ones((1, 25)),
            hands=np.zeros((1, 2), dtype=np.int8),
            new_users=(0,) if k == 1 else (),
            new_user_centres=((0.5, 1.0, 2.0),) if k == 1 else (),
        )


def perform_into(argument: str) -> list[dict]:
    """A performance hosting the view (its ``ViewHost`` sets ``show.performance`` before
    ``open``). Returns the performance's own events, to compare with what went out."""
    view = OscView(argument)
    events: list[dict] = []
    perf = Performance(
        study(), seed=1, views=[view], listeners=[lambda t, e, f: events.append(dict(f, event=e, t=t))], strict=True
    )
    perf.run(frames(), VirtualClock(100.0))
    return events


def test_a_performance_sends_its_sections_triggers_notes_and_controls():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.3)
    try:
        events = perform_into(f"127.0.0.1:{rx.getsockname()[1]},events=1,scene=0")
        got = []
        while True:
            try:
                got.append(parsed(rx.recv(65536)))
            except TimeoutError:
                break
    finally:
        rx.close()
    assert {(a, t) for a, t, _ in got} == set(TAGS.items())  # scene=0: only the piece's events
    assert [v[0] for a, _, v in got if a == "/kuatro/section"] == ["one", "two"]
    triggers = [v for a, _, v in got if a == "/kuatro/trigger"]
    expected = [e for e in events if e["event"] == "trigger"]
    assert [v[:4] for v in triggers] == [[e["section"], e["gesture"], e["phrase"], e["person"]] for e in expected]
    assert triggers[0][4:] == pytest.approx(expected[0]["position"])
    notes = [v for a, _, v in got if a == "/kuatro/note"]
    assert [n[0] for n in notes] == [e["pitch"] for e in events if e["event"] == "note"]
    assert notes[0][4:] == pytest.approx(expected[0]["position"])  # the note sounds where the gesture was
    assert ("/kuatro/control", "sf", ["program", 5.0]) in got


def test_the_view_stops_listening_when_closed():
    view = OscView("127.0.0.1:9,events=1")
    perf = Performance(study(), views=[view])
    view.show = Show(performance=perf)
    view.open()
    assert view.on_event in perf.listeners
    view.close()
    assert view.on_event not in perf.listeners
    assert not OscView("127.0.0.1:9").accepts_sound and OscView("127.0.0.1:9,events=1").accepts_sound


@pytest.mark.skipif(
    shutil.which("oscdump") is None, reason="liblo's oscdump is not installed (apt install liblo-tools)"
)
def test_oscdump_receives_the_events_with_their_type_tags(tmp_path):
    """liblo as the independent receiver, standing in for sclang: scsynth alone (no sclang here)
    answers only its own server commands, so it cannot be the peer of /kuatro/* messages."""
    port = free_udp_port()
    dumped = tmp_path / "oscdump.txt"
    dump = start_oscdump(port, dumped)
    try:
        perform_into(f"127.0.0.1:{port},events=1,scene=0")
        time.sleep(0.5)
    finally:
        dump.terminate()
        dump.wait(timeout=5)
    lines = dumped.read_text().splitlines()
    seen = {}
    for line in lines:
        words = line.split()
        if words and not words[0].startswith("/"):
            words = words[1:]  # the timetag some oscdump versions print first
        seen.setdefault(words[0], words[1])
    assert seen == TAGS
    assert any('/kuatro/section s "one"' in line for line in lines)


def test_the_view_counts_what_it_sent():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        view = OscView(f"127.0.0.1:{rx.getsockname()[1]},preset=wekinator")
        view.open()
        view.update(SceneFrame.empty(0.0))
        view.update(SceneFrame.empty(0.1))
        view.close()
        assert (view.address, view.sent, view.dropped) == (("127.0.0.1", rx.getsockname()[1]), 2, 0)
