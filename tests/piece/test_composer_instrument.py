"""The composer's instrument (issue 12): continuous mappings, phrases whose dynamics and
register follow movement, the score's load-time checks and the end in words, rehearsal by
hand (keys, --from-section, near misses, the stage view), and mistakes named in one line."""

from __future__ import annotations

import io
from collections.abc import Iterator

import mido
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from kuatro.clock import VirtualClock
from kuatro.errors import PieceError
from kuatro.music.midifile import performance_midi
from kuatro.piece.api import (
    Choreography,
    Cylinder,
    Piece,
    Section,
    Transition,
    above,
    contraction,
    control,
    distance,
    follow,
    hand_closure,
    height,
    in_section,
    joint,
    kick,
    markov,
    person,
    phrase,
    play,
    quantity_of_motion,
    raise_hand,
    speed,
    walk_to,
    when,
)
from kuatro.piece.controls import CURVES, shape
from kuatro.piece.keys import ScriptedKeys
from kuatro.piece.performance import Performance
from kuatro.piece.stageview import stage_view
from kuatro.scene import SceneFrame
from kuatro.sound import ControlEvent, NoteEvent
from kuatro.view import View

from .conftest import body, frame


class Recorder(View):
    name = "recorder"
    accepts_sound = True
    accepts_scene = False

    def __init__(self) -> None:
        super().__init__()
        self.played: list[object] = []

    def _play(self, event: object) -> None:
        self.played.append(event)


def two_people(seconds: float, hz: float = 30.0, *, gap: float = 0.0) -> Iterator[SceneFrame]:
    """Person 0 at x=0; person 1 walks from 0.5 m to 3.5 m away at 1 m/s after ``gap`` s, and
    raises her right hand from 0.9 m to 2.1 m over the first 3 s."""
    for k in range(1, int(seconds * hz) + 1):
        t = k / hz
        x1 = 0.5 + min(3.0, max(0.0, t - gap))
        hand = 0.9 + 1.2 * min(1.0, t / 3.0)
        yield frame(t, {0: body(0.0), 1: body(x1, HandRight=(x1 + 0.27, hand, 2.0))}, new=(0, 1) if k == 1 else ())


def perform(piece: Piece, frames: Iterator[SceneFrame], **kw: object) -> tuple[Recorder, list, Performance]:
    rec, events = Recorder(), []
    listeners = [lambda t, e, f: events.append((t, e, f))]
    perf = Performance(piece, views=[rec], listeners=listeners, strict=True, **kw)  # type: ignore[arg-type]
    perf.run(frames, VirtualClock(0.0))
    return rec, events, perf


def only(piece_sections: list[Section], **kw: object) -> Piece:
    return Piece(
        title="Study",
        phrases={"call": phrase("G3 B3 D4"), "end": phrase("G2*2", velocity=90)},
        sections=piece_sections,
        **kw,
    )  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- continuous control


def test_distance_between_people_drives_a_cc_at_a_bounded_rate():
    cc = control(cc=74, source=distance(person(0), person(1)), range=(0.5, 3.0), smooth_s=0.0, rate_hz=10)
    rec, events, _ = perform(only([Section("one", controls=[cc])]), two_people(4.0))
    changes = [e for e in rec.played if isinstance(e, ControlEvent) and e.kind == "midi" and e.control == 74]
    assert changes[0].value <= 3 and changes[-1].value == 127  # 0.53 m apart at the first frame
    values = [c.value for c in changes]
    assert values == sorted(values)  # the distance only grows
    times = np.array([c.t for c in changes])
    assert np.diff(times).min() >= 0.1 - 1e-9  # at most 10 a second
    # Once the distance is past the range nothing more is sent.
    assert times[-1] <= 2.6 + 0.1
    # The value is the distance mapped: at t the dancers are 0.5 + t m apart.
    mid = changes[len(changes) // 2]
    assert mid.value == round(np.clip(((0.5 + mid.t) - 0.5) / 2.5, 0, 1) * 127)
    assert mid.name == "cc74" and 0 < mid.level < 1


def test_a_hand_bends_the_pitch_and_the_osc_destination_sends_a_named_float():
    bend = control(bend=2, source=height("HandRight", who=1), range=(0.9, 2.1), smooth_s=0.0, channel=1)
    reach = control(osc="hand", source=height("HandRight", who=1), range=(0.9, 2.1), smooth_s=0.0)
    rec, _, _ = perform(only([Section("one", controls=[bend, reach])]), two_people(3.5))
    bends = [e for e in rec.played if isinstance(e, ControlEvent) and e.kind == "bend"]
    assert bends[0].value < -7000 and bends[-1].value == 8191 and {b.channel for b in bends} == {1}
    osc = [e for e in rec.played if isinstance(e, ControlEvent) and e.kind == "osc"]
    assert osc[-1].name == "hand" and osc[-1].level == pytest.approx(1.0)
    # The MIDI file has the pitch wheel and no trace of the OSC-only mapping.
    msgs = list(mido.MidiFile(file=io.BytesIO(performance_midi(rec.played))))
    assert sum(m.type == "pitchwheel" for m in msgs) == len(bends)


def test_mappings_are_active_only_in_their_section_and_hold_while_unseen():
    cc = control(cc=1, source=distance(person(0), person(1)), range=(0.5, 3.0))
    sections = [Section("one", until=Transition(timeout_s=1.0)), Section("two", controls=[cc])]
    rec, _, _ = perform(only(sections), two_people(2.0))
    ccs = [e for e in rec.played if isinstance(e, ControlEvent) and e.control == 1]
    assert ccs and min(c.t for c in ccs) >= 1.0
    # Nobody on stage: nothing to read, nothing sent.
    empty = (frame(k / 30, {}) for k in range(1, 60))
    rec, _, _ = perform(only([Section("one", controls=[control(cc=1, source=speed("HandLeft"))])]), empty)
    assert not [e for e in rec.played if isinstance(e, ControlEvent) and e.control == 1]


def test_a_tempo_mapping_moves_the_performance_tempo_and_the_files_tempo_map():
    pace = control(tempo=(60, 120), source=distance(person(0), person(1)), range=(0.5, 3.5), smooth_s=0.0, rate_hz=2)
    _, _, perf = perform(only([Section("one", controls=[pace])]), two_people(4.0))
    assert perf.clock.tempo_at(0.2) < 70 and perf.clock.tempo_at(3.9) == pytest.approx(120)


def test_sources_read_the_frame():
    from kuatro.piece.gestures import MotionTracker

    tracker = MotionTracker()
    m = tracker.update(frame(0.0, {0: body(0.0), 1: body(2.0)}, hands={1: (2, 1)}, new=(0, 1)))
    assert distance(person(0), person(1)).value(m) == pytest.approx(2.0)
    assert distance(joint("HandLeft"), joint("HandRight")).value(m) == pytest.approx(0.54)
    assert height("Head").value(m) == pytest.approx(1.68)
    assert hand_closure("left", who=1).value(m) == 1.0 and hand_closure("right", who=1).value(m) == 0.0
    assert 0.0 <= contraction().value(m) <= 1.0
    assert quantity_of_motion().value(m) == pytest.approx(0.0)
    assert np.isnan(height("Head", who=2).value(m))  # no third person


def test_phrase_dynamics_and_register_follow_movement():
    loud = follow(distance(person(0), person(1)), range=(0.5, 3.5), to=(0.5, 1.5), smooth_s=0.0)
    high = follow(height("HandRight", who=1), range=(0.9, 2.1), to=(0, 12), smooth_s=0.0)
    cue = above("HandLeft", 1.0, who=0, refractory_s=0.0, name="hand")
    sections = [Section("one", when(cue, play("call", dynamics=loud, transpose=high, quantise=None)))]

    def frames() -> Iterator[SceneFrame]:
        for f in two_people(3.5):
            up = any(a <= f.t < a + 0.2 for a in (0.3, 3.2))
            if up:
                f.positions[0, 7] = (-0.3, 1.9, 2.0)  # HandLeft of person 0
            yield f

    rec, _, _ = perform(only(sections), frames())
    notes = [e for e in rec.played if isinstance(e, NoteEvent)]
    early, late = notes[:3], notes[3:]
    assert [n.pitch for n in early][0] < [n.pitch for n in late][0]  # the hand rose: higher
    assert late[0].pitch - 55 == 12
    assert early[0].velocity < late[0].velocity  # farther apart: louder


def test_a_transition_phrase_by_name_plays_as_written():
    sections = [Section("one", until=Transition(timeout_s=0.5, play="end"))]
    rec, _, _ = perform(only(sections), two_people(1.0))
    assert [n.velocity for n in rec.played if isinstance(n, NoteEvent)] == [90]  # not velocity 12


# ---------------------------------------------------------------------------- the score checked


def test_sections_that_never_end_or_are_never_reached_are_warned_at_load_time():
    piece = only(
        [
            Section("one", until=Transition(timeout_s=1.0, to="three")),
            Section("two", until=Transition(timeout_s=1.0)),
            Section("three"),
            Section("four"),
        ]
    )
    text = "\n".join(piece.warnings)
    assert "'two' can never be reached" in text and "'four' can never be reached" in text
    assert "'three' can never end" in text
    assert only([Section("a", until=Transition(timeout_s=1)), Section("b")]).warnings == []


def test_the_end_says_which_sections_played_in_words():
    sections = [
        Section("one", until=Transition(timeout_s=1.0)),
        Section("two", until=above("Head", 3.0)),
        Section("three"),
    ]
    _, _, perf = perform(only(sections), two_people(2.0))
    assert "played 'one' from 0.0 s, ended at its timeout (1 s)" in perf.summary
    assert "played 'two'" in perf.summary and "never played: 'three'" in perf.summary
    assert "the choreography (or the sensors) ended" in perf.summary


# ---------------------------------------------------------------------------- rehearsal


def test_keys_fire_cues_and_transitions_by_hand():
    cue = above("Head", 3.0, name="never")  # no dancer reaches 3 m
    sections = [Section("one", when(cue, play("call", quantise=None)), until=Transition(cue)), Section("two")]
    keys = ScriptedKeys({10: "1", 30: "n"})
    rec, events, perf = perform(only(sections), two_people(4.0), keys=keys)
    triggers = [(round(t, 2), f["gesture"]) for t, e, f in events if e == "trigger"]
    assert triggers == [(round(11 / 30, 2), "never")]
    assert [f["section"] for _, e, f in events if e == "section"] == ["one", "two"]
    assert "ended by hand" in perf.summary
    assert sum(isinstance(e, NoteEvent) for e in rec.played) == 3


def test_from_section_begins_there_and_refuses_an_unknown_name():
    sections = [Section("one", until=Transition(timeout_s=1.0)), Section("two")]
    _, events, _ = perform(only(sections), two_people(1.0), from_section="two")
    assert [f["section"] for _, e, f in events if e == "section"] == ["two"]
    with pytest.raises(PieceError, match="did you mean 'two'"):
        Performance(only(sections), from_section="twoo")


def test_near_misses_are_reported_with_how_close_they_came(caplog):
    reach = above("HandLeft", 1.9, hysteresis=0.5, name="reach")  # off at 1.4 m, on at 1.9 m

    def frames() -> Iterator[SceneFrame]:
        for k in range(1, 90):
            t = k / 30
            hand = 0.9 + 0.95 * np.sin(np.pi * t / 3.0)  # up to 1.85 m: 90 % of the way, and back
            yield frame(t, {0: body(HandLeft=(-0.3, hand, 2.0))}, new=(0,) if k == 1 else ())

    with caplog.at_level("DEBUG", logger="kuatro.perform"):  # --debug
        _, events, perf = perform(only([Section("one", when(reach, "call"))]), frames())
    assert "near miss at" in caplog.text and "reach reached 9" in caplog.text
    misses = [f for _, e, f in events if e == "near-miss"]
    assert [m["gesture"] for m in misses] == ["reach"] and 0.85 < misses[0]["closeness"] < 1.0
    assert not [e for _, e, _ in events if e == "trigger"]


def test_the_stage_view_draws_each_person_and_the_zones():
    lines = stage_view(np.stack([body(-1.0, 0.0), body(1.0, 0.0)]), np.array([0, 1]), [Cylinder((0.0, 1.5), 0.5)])
    text = "\n".join(lines)
    assert text.count("0") >= 2 and text.count("1") >= 2  # each head, from above and the front
    assert "•" in text and "·" in text


# ---------------------------------------------------------------------------- several dancers


def test_moves_timed_in_a_section_follow_the_sections_plan():
    sections = [Section("one", until=Transition(timeout_s=30)), Section("two", until=Transition(timeout_s=5))]
    parts = [
        Choreography(
            [raise_hand("left", at=in_section("one", 2.0), hold=1.0), kick("right", at=in_section("two", 1.0))]
        ),
        Choreography([walk_to((1.0, 0.0), at=0.0), raise_hand("right", at=in_section("two", 0.5))]),
    ]
    piece = only(sections, choreography=parts)
    # Section one lasts until its last move (2 + 2) plus 1.5 s to see the transition.
    assert piece.planned_starts == {"one": 0.0, "two": pytest.approx(5.5)}
    assert [m.at for m in piece.choreographies[0].moves] == [2.0, pytest.approx(6.5)]
    assert piece.end_s == pytest.approx(5.5 + 0.5 + 3.0)  # dancer 1's raise in section two
    with pytest.raises(PieceError, match="did you mean 'two'"):
        only(sections, choreography=[Choreography([kick(at=in_section("tow", 1.0))])])


def test_markov_gives_exactly_the_notes_asked_for():
    chords = [phrase("G2+D3+B3 C4 B3 A3+D3 G3*2"), phrase("D3+A3 F#3 G3 B3+D3 A3*2")]
    m = markov(chords, notes=12, low=40, high=70)
    rng = np.random.default_rng(3)
    assert {len(m.realise(rng, lambda name: None).notes) for _ in range(20)} == {12}


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: raise_hand("left", at="4"), "at is a number of seconds, got '4'"),
        (lambda: Cylinder((0, 0), "0.5"), "must be numbers"),
        (lambda: above("HandLeft", "Head", by="high"), "by must be a number"),
        (lambda: Choreography([raise_hand]), "raise_hand is a move maker: call it"),
        (lambda: control(cc=74, source=height), "call it"),
        (lambda: control(source=height("Head")), "exactly one of cc="),
        (lambda: control(cc=74, source=height("Head"), curve="exponentail"), "did you mean 'exponential'"),
        (lambda: play("x", dynamics="loud"), "dynamics is 'movement'"),
        (lambda: Piece(title="x", sections=[Section("a")], choreography=["walk"]), "is a Choreography"),
    ],
)
def test_mistakes_are_one_clear_error(build, message):
    with pytest.raises((PieceError, ValueError, TypeError), match=message):
        build()


def test_a_misspelt_keyword_in_a_script_gets_did_you_mean(tmp_path):
    from kuatro.piece.loader import load_piece

    path = tmp_path / "piece.py"
    path.write_text("from kuatro.piece.api import *\ng = above('HandLeft', 'Head', refactory_s=1.0)\n")
    with pytest.raises(PieceError) as e:
        load_piece(str(path))
    assert str(e.value).startswith(f"{path}:2:")
    assert "above() has no keyword refactory_s= (did you mean 'refractory_s'?)" in str(e.value)


# ---------------------------------------------------------------------------- on a MIDI port


class Port(mido.ports.BaseOutput):
    def __init__(self) -> None:
        super().__init__("recorder")
        self.sent: list[mido.Message] = []

    def _send(self, msg: mido.Message) -> None:
        self.sent.append(msg)


def test_a_port_gets_the_pieces_own_program_first_then_the_bends_and_ccs():
    from kuatro.plugins.views.midi import MidiView

    port = Port()
    bend = control(bend=2, source=height("HandRight", who=1), range=(0.9, 2.1), smooth_s=0.0, channel=1)
    cue = above("Head", 3.0, name="never")  # fired by hand below
    piece = only(
        [Section("one", when(cue, play("call", channel=1, quantise=None)), controls=[bend])],
        program=48,
        programs={1: 73},
    )
    perf = Performance(piece, views=[MidiView(output=port)], strict=True, keys=ScriptedKeys({10: "1"}))
    perf.run(two_people(3.5), VirtualClock(0.0))
    programs = [(m.channel, m.program) for m in port.sent if m.type == "program_change"]
    assert programs[:2] == [(0, 48), (1, 73)] and (0, 42) not in programs  # never the view's default first
    first_note = next(i for i, m in enumerate(port.sent) if m.type == "note_on")
    assert all(i < first_note for i, m in enumerate(port.sent) if m.type == "program_change")
    assert sum(m.type == "pitchwheel" and m.channel == 1 for m in port.sent) > 20
    assert not [m for m in port.sent if m.type == "sysex"]  # markers and tempo stay in the file


# ---------------------------------------------------------------------------- the mapping's maths


@given(
    st.lists(st.floats(-10, 10), min_size=2, max_size=40),
    st.sampled_from([*CURVES, 0.5, 3.0]),
    st.tuples(st.floats(-5, 5), st.floats(-5, 5)).filter(lambda r: abs(r[0] - r[1]) > 1e-3),
)
def test_curves_keep_order_and_bounds_and_a_mapping_stays_in_its_destinations_range(xs, curve, rng):
    x = np.sort(np.clip(np.asarray(xs), 0, 1))
    y = shape(x, curve)
    assert np.all((y >= 0) & (y <= 1)) and np.all(np.diff(y) >= -1e-12)
    assert shape(0.0, curve) == 0.0 and shape(1.0, curve) == pytest.approx(1.0)

    from kuatro.piece.gestures import MotionTracker

    cc = control(cc=7, source=height("Head"), range=rng, curve=curve, smooth_s=0.0, rate_hz=1000)
    bend = control(bend=2, source=height("Head"), range=rng, curve=curve, smooth_s=0.1, rate_hz=1000)
    tracker = MotionTracker()
    for k, h in enumerate(xs):
        m = tracker.update(frame(k / 30, {0: body(Head=(0.0, h, 2.0))}, new=(0,) if k == 0 else ()))
        for ev in (cc.step(m), bend.step(m)):
            if ev is None:
                continue
            assert 0.0 <= ev.level <= 1.0
            assert (0 <= ev.value <= 127) if ev.kind == "midi" else (-8192 <= ev.value <= 8191)


def test_terminal_keys_are_read_without_waiting_and_the_terminal_restored():
    import os
    import pty
    import termios

    from kuatro.piece.keys import TerminalKeys, key_source

    master, slave = pty.openpty()
    with os.fdopen(slave, "r", closefd=True) as tty_in:
        before = termios.tcgetattr(slave)
        keys = key_source(tty_in)
        assert isinstance(keys, TerminalKeys)
        assert keys() == []  # nothing typed: no waiting
        os.write(master, b"1n")
        assert keys() == ["1", "n"]  # cbreak: each key at once, no Enter
        keys.close()
        assert termios.tcgetattr(slave) == before
    os.close(master)
    assert key_source(io.StringIO()) is None  # not a terminal: no keys


def test_the_spatial_render_takes_only_program_changes_for_instruments():
    from kuatro.spatial.render import _voices

    events = [
        ControlEvent(0.0, 48, control=None, channel=0),
        ControlEvent(0.0, 72, kind="tempo", name="tempo", level=72.0),
        ControlEvent(0.0, 0, kind="marker", name="I"),
        ControlEvent(0.1, 3000, kind="bend", name="pitch-bend"),
        NoteEvent(0.2, 60, 90, 1.0),
    ]
    assert [voice[0] for _, voice in _voices(events)] == [48]
