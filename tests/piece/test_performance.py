"""The performance loop on hand-built frames: sections in order, transitions by gesture and by
time, triggers with phrases, notes to the sound views, guarded views, determinism."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from kuatro.clock import VirtualClock
from kuatro.piece.api import Piece, Section, Transition, above, below, one_of, phrase, play, still, when
from kuatro.piece.performance import Performance
from kuatro.scene import SceneFrame
from kuatro.sound import ControlEvent, NoteEvent
from kuatro.view import View

from .conftest import body, frame


class Recorder(View):
    """A sound view that remembers what it was asked to do."""

    name = "recorder"
    accepts_sound = True
    accepts_scene = True

    def __init__(self) -> None:
        super().__init__()
        self.played: list[object] = []
        self.frames = 0
        self.advanced: list[float] = []
        self.closed = 0

    def _play(self, event: object) -> None:
        self.played.append(event)

    def _update(self, frame: SceneFrame) -> None:
        self.frames += 1

    def _tick(self, now: float) -> None:
        self.advanced.append(now)

    def close(self) -> None:
        self.closed += 1


class Broken(Recorder):
    name = "broken"

    def _play(self, event: object) -> None:
        raise RuntimeError("the synthesiser caught fire")


def make_piece() -> Piece:
    hand_up = above("HandLeft", "Head", name="left-hand-rises")
    head_bows = below("Head", 1.5, name="head-bows", refractory_s=0)
    return Piece(
        title="Study",
        tempo=120,
        program=42,
        phrases={"call": phrase("G3 B3 D4"), "answer": phrase("D4 B3 G3*2"), "either": one_of(["call", "answer"])},
        sections=[
            Section("one", when(hand_up, play("call")), until=Transition(head_bows, after_s=1.0)),
            Section("two", when(hand_up, play("either", channel=1)), until=Transition(timeout_s=2.0)),
        ],
    )


def choreography(t: float) -> np.ndarray:
    """Left hand up at 0.5 s and 1.5 s; a bow at 0.8 s (too early) and 2.2 s; hand up at 3 s."""
    hand_up = any(a <= t < a + 0.3 for a in (0.5, 1.5, 3.0, 3.6))
    bow = any(a <= t < a + 0.3 for a in (0.8, 2.2))
    moved = {}
    if hand_up:
        moved["HandLeft"] = (-0.3, 1.95, 2.0)
    if bow:
        moved["Head"] = (0.0, 1.35, 2.2)
    return body(**moved)


def frames(seconds: float = 6.0, hz: float = 30.0, start: float = 100.0) -> Iterator[SceneFrame]:
    for k in range(1, int(seconds * hz) + 1):
        t = k / hz
        yield frame(start + t, {0: choreography(t)}, new=(0,) if k == 1 else ())


def perform(seed: int = 1, views: list[View] | None = None, strict: bool = True) -> tuple[list, Performance]:
    events: list = []
    perf = Performance(
        make_piece(),
        seed=seed,
        views=views or [],
        listeners=[lambda t, e, f: events.append((round(t, 6), e, f))],
        strict=strict,
    )
    clock = VirtualClock(100.0)
    perf.run(frames(), clock)
    return events, perf


def test_sections_follow_the_dancer_and_the_clock():
    events, perf = perform()
    kinds = [(e, f.get("section")) for _, e, f in events if e in ("section", "transition", "end")]
    assert kinds == [
        ("section", "one"),
        ("transition", "one"),
        ("section", "two"),
        ("transition", "two"),
        ("end", None),
    ]
    t_two = next(t for t, e, f in events if e == "section" and f["section"] == "two")
    # The bow at 0.8 s is before after_s; the one at 2.2 s moves on.
    assert 2.2 <= t_two <= 2.3
    t_end = next(t for t, e, f in events if e == "transition" and f["section"] == "two")
    assert t_end == pytest.approx(t_two + 2.0, abs=0.04)
    assert perf.ended == "piece"


def test_triggers_carry_gesture_phrase_person_and_place():
    events, _ = perform()
    triggers = [(round(t, 1), f["section"], f["gesture"], f["phrase"]) for t, e, f in events if e == "trigger"]
    assert [tr[:3] for tr in triggers] == [
        (0.5, "one", "left-hand-rises"),
        (1.5, "one", "left-hand-rises"),
        (3.0, "two", "left-hand-rises"),
        (3.6, "two", "left-hand-rises"),
    ]
    assert [tr[3] for tr in triggers[:2]] == ["call", "call"]
    assert {tr[3] for tr in triggers[2:]} <= {"call", "answer"}
    assert triggers[2][3] != triggers[3][3]  # one_of never repeats
    first = next(f for _, e, f in events if e == "trigger")
    assert first["person"] == 0
    assert first["position"] == pytest.approx([-0.3, 1.95, 2.0])


def test_notes_reach_the_sound_views_in_time_order_with_the_gestures_place():
    rec = Recorder()
    events, _ = perform(views=[rec])
    notes = [e for e in rec.played if isinstance(e, NoteEvent)]
    # (the other ControlEvents are the file's metre, tempo map and markers)
    programs = [e for e in rec.played if isinstance(e, ControlEvent) and e.kind == "midi" and e.control is None]
    assert [p.value for p in programs] == [42, 42]  # both channels the piece uses
    assert [n.pitch for n in notes[:3]] == [55, 59, 62]  # G3 B3 D4
    assert notes[0].t == pytest.approx(0.5, abs=1e-6) and notes[1].t == pytest.approx(1.0, abs=1e-6)
    assert all(a.t <= b.t for a, b in zip(notes, notes[1:]))
    assert notes[0].position == pytest.approx((-0.3, 1.95, 2.0))
    assert notes[0].source == "one/left-hand-rises/call"
    assert {n.channel for n in notes[6:]} == {1}
    # Every note was played, the last ones after the last frame (the tail rings out).
    assert len(notes) == sum(f["notes"] for _, e, f in events if e == "trigger")
    assert rec.frames > 0 and rec.closed == 1
    assert rec.advanced[-1] >= notes[-1].t + notes[-1].duration_s - 1e-6


def test_a_broken_view_is_disabled_and_the_show_goes_on():
    rec, broken = Recorder(), Broken()
    events, _ = perform(views=[broken, rec], strict=False)
    assert any(isinstance(e, NoteEvent) for e in rec.played)
    assert broken.closed >= 1
    with pytest.raises(RuntimeError, match="caught fire"):
        perform(views=[Broken()], strict=True)


def test_the_same_seed_gives_the_same_performance_and_another_seed_another():
    a, _ = perform(seed=3)
    b, _ = perform(seed=3)
    assert a == b
    phrases = {s: [f["phrase"] for _, e, f in perform(seed=s)[0] if e == "trigger"] for s in range(8)}
    assert len({tuple(p) for p in phrases.values()}) > 1


def test_duration_stops_the_performance_and_closes_the_views():
    rec = Recorder()
    perf = Performance(make_piece(), views=[rec], strict=True)
    reason = perf.run(frames(), VirtualClock(100.0), duration_s=1.0)
    assert reason == "duration" and rec.closed == 1
    assert perf.status.t == pytest.approx(1.0, abs=0.04)


def test_a_section_without_until_lasts_until_the_frames_end():
    g = still(for_s=0.5)
    piece = Piece(title="Rest", phrases={"a": phrase("C4")}, sections=[Section("only", when(g, play("a")))])
    events: list = []
    perf = Performance(piece, listeners=[lambda t, e, f: events.append((e, f))])
    assert perf.run(frames(6.0), VirtualClock(100.0)) == "frames"
    assert [e for e, _ in events].count("trigger") >= 1
    assert events[-1][0] == "end" and events[-1][1]["reason"] == "frames"


def test_a_port_that_cannot_be_opened_stops_the_show_before_it_starts():
    from kuatro.errors import ConfigError

    class NoPort(Recorder):
        name = "noport"

        def open(self) -> None:
            raise ConfigError("views.noport: cannot open port 'Nope'")

    rec = Recorder()
    perf = Performance(make_piece(), views=[rec, NoPort()])
    with pytest.raises(ConfigError, match="Nope"):
        perf.run(frames(), VirtualClock(100.0))
    assert rec.closed == 1


def test_a_view_that_crashes_on_open_is_disabled():
    class Crash(Recorder):
        name = "crash"

        def open(self) -> None:
            raise RuntimeError("driver bug")

    rec = Recorder()
    perf = Performance(make_piece(), views=[Crash(), rec])
    assert perf.run(frames(), VirtualClock(100.0)) == "piece"
    assert any(isinstance(e, NoteEvent) for e in rec.played)


def test_a_failing_sensor_still_closes_the_views():
    def failing() -> Iterator[SceneFrame]:
        yield from list(frames())[:40]
        raise OSError("the sensor's cable came out")

    rec = Recorder()
    with pytest.raises(OSError, match="cable"):
        Performance(make_piece(), views=[rec]).run(failing(), VirtualClock(100.0))
    assert rec.closed == 1
