"""``play()``'s own parameters as patterns (drawn once per firing, a stream per cue, seeded from
the performance's seed), endless note patterns refused at load time unless looped or held, and
``all_of`` reporting the part that completed it (issue 22)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kuatro.errors import PieceError
from kuatro.piece.api import (
    Piece,
    Section,
    Transition,
    above,
    all_of,
    choose,
    hold,
    loop,
    notes,
    one_of,
    phrase,
    play,
    seq,
    walk,
    when,
)
from kuatro.piece.loader import load_piece
from kuatro.piece.performance import Performance
from kuatro.sound import NoteEvent, released

from .test_actions import HZ, frames, left_up, run
from .test_performance import Recorder

RAISES = [(0.5 + k, 0.8 + k) for k in range(5)]  # the left hand up five times, a second apart


def played(piece: Piece, seconds: float = 5.5, left=RAISES, right=(), seed: int = 0) -> list[NoteEvent]:
    from kuatro.clock import VirtualClock

    rec = Recorder()
    perf = Performance(piece, views=[rec], strict=True, seed=seed)
    perf.run(frames(seconds, left=left, right=right), VirtualClock(0.0))
    return [e for e in rec.played if isinstance(e, NoteEvent)]


def one_cue(**play_options) -> Piece:
    return Piece(
        title="Patterned",
        phrases={"a": phrase("D4")},
        sections=[Section("one", when(left_up(), play("a", quantise=None, **play_options)))],
    )


def test_transpose_channel_and_dynamics_draw_their_next_value_at_each_firing() -> None:
    notes_ = played(
        one_cue(transpose=seq([0, 5, 7]), channel=seq([1, 2]), dynamics=seq([0.5, 1.0]), program=seq([None, 40]))
    )
    assert [n.pitch for n in notes_] == [62, 67, 69, 62, 67]  # D4 moved 0, 5, 7, then round again
    assert [n.channel for n in notes_] == [1, 2, 1, 2, 1]
    assert [n.velocity for n in notes_] == [40, 80, 40, 80, 40]  # half, then as written (80)


def test_a_rest_in_a_pattern_is_the_parameter_s_default_and_a_finite_pattern_comes_round() -> None:
    notes_ = played(one_cue(transpose=seq([None, 12], repeats=1)))
    assert [n.pitch for n in notes_] == [62, 74, 62, 74, 62]


def test_each_cue_draws_from_a_stream_of_its_own() -> None:
    shared = seq([0, 12, 24])
    piece = Piece(
        title="Two cues",
        phrases={"a": phrase("D4")},
        sections=[
            Section(
                "one",
                when(left_up("left"), play("a", quantise=None, transpose=shared)),
                when(
                    above("HandRight", "Head", name="right", refractory_s=0.2),
                    play("a", quantise=None, transpose=shared),
                ),
            )
        ],
    )
    notes_ = played(piece, left=[(0.5, 0.8), (1.5, 1.8)], right=[(3.0, 3.3)])
    assert [n.pitch for n in notes_] == [62, 74, 62]  # the right hand's cue starts the pattern afresh


def test_chance_in_a_parameter_is_the_seed_s_and_leaves_the_other_cues_draws_alone() -> None:
    def piece(with_pattern: bool) -> Piece:
        rises = above("HandRight", "Head", name="right", refractory_s=0.2)
        options = {"transpose": choose([0, 12, 24])} if with_pattern else {}
        return Piece(
            title="Chance",
            phrases={"a": phrase("D4"), "b": phrase("F4"), "c": phrase("A4")},
            sections=[
                Section(
                    "one",
                    when(left_up(), play("a", quantise=None, **options)),
                    when(rises, play(one_of(["a", "b", "c"], repeat=True), quantise=None)),
                )
            ],
        )

    right = [(0.5 + k, 0.8 + k) for k in range(5)]
    left = [(0.2 + k, 0.4 + k) for k in range(5)]

    def draws(p: Piece, seed: int) -> tuple[list[int], list[int]]:
        ns = played(p, left=left, right=right, seed=seed)
        lefts = [n.pitch - 62 for n in ns if round(n.t * HZ) % 30 in (6, 7)]
        rights = [n.pitch for n in ns if round(n.t * HZ) % 30 in (15, 16)]
        return lefts, rights

    first, again = draws(piece(True), 3), draws(piece(True), 3)
    assert first == again and len(first[0]) == 5 and set(first[0]) <= {0, 12, 24}
    assert len(set(first[0])) > 1  # it does draw
    # The one_of of the other cue draws as it did before the pattern was added.
    assert draws(piece(False), 3)[1] == first[1]
    # Another seed, other draws (these seeds are known to differ over five firings).
    assert {tuple(draws(piece(True), s)[0]) for s in (3, 4, 5)} != {tuple(first[0])}


def test_a_loop_draws_at_each_turn() -> None:
    piece = Piece(
        title="Loop",
        tempo=120,
        phrases={"ost": phrase("D3 A3")},
        sections=[Section("one", loop("ost", transpose=seq([0, 12])), until=Transition(timeout_s=4.0)), Section("two")],
    )
    assert [n.pitch for n in played(piece, 6.0, left=())] == [50, 57, 62, 69] * 2


def test_a_play_returned_by_call_goes_on_with_its_pattern() -> None:
    steps = seq([0, 2, 4])
    piece = Piece(
        title="Call",
        phrases={"a": phrase("D4")},
        sections=[Section("one", when(left_up(), lambda moment: play("a", quantise=None, transpose=steps)))],
    )
    assert [n.pitch for n in played(piece)] == [62, 64, 66, 62, 64]


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"transpose": seq([0, 60])}, "transpose=: value 2 of the pattern, 60: transpose is a whole number"),
        ({"channel": seq([3, 16])}, "channel=: value 2 of the pattern, 16: channel is 0..15"),
        ({"dynamics": seq([1.0, 9])}, "dynamics=: value 2 of the pattern, 9: dynamics is 'movement' or a velocity"),
        ({"channel": notes(pitch=[60])}, "channel= takes a value pattern (seq, choose, walk, ...), not a note pattern"),
    ],
)
def test_a_pattern_without_chance_is_checked_when_the_script_loads(options, message) -> None:
    with pytest.raises(PieceError, match=r"test_play_patterns\.py:\d+: " + _re(message)):
        play("a", **options)


def test_a_drawn_value_the_parameter_cannot_take_silences_that_firing_only() -> None:
    from kuatro.clock import VirtualClock

    piece = one_cue(channel=choose([3, 99]))
    rec = Recorder()
    Performance(piece, views=[rec], strict=False, seed=0).run(frames(5.5, left=RAISES), VirtualClock(0.0))
    heard = [n.channel for n in rec.played if isinstance(n, NoteEvent)]
    assert 0 < len(heard) < 5 and set(heard) == {3}  # the firings that drew 99 stayed silent
    with pytest.raises(PieceError, match="channel= drew 99: channel is 0..15"):  # --debug: it stops
        Performance(one_cue(channel=choose([3, 99])), views=[], strict=True, seed=0).run(
            frames(5.5, left=RAISES), VirtualClock(0.0)
        )


def _re(text: str) -> str:
    import re

    return re.escape(text)


SCRIPT = """\
from kuatro.piece.api import *

up = above("HandLeft", "Head", name="up")
drift = notes(pitch=walk("D4", low="A3", high="D5"), duration=0.5, name="drift")
piece = Piece(
    title="Drift",
    phrases={{"drift": drift}},
    sections=[Section("one", {cue})],
)
"""


@pytest.mark.parametrize(
    ("cue", "line", "message"),
    [
        ('when(up, play("drift"))', 8, "play('drift'): the pattern 'drift' never ends"),
        ("when(up, play(drift))", 8, "play(notes(...)): the pattern 'drift' never ends"),
        ('when(up, "drift")', 8, "play('drift'): the pattern 'drift' never ends"),
        ("when(up, drift)", 8, "play(notes(...)): the pattern 'drift' never ends"),
        ('until=Transition(up, play="drift")', 8, "play('drift'): the pattern 'drift' never ends"),
        ("when(up, play(one_of([drift, phrase('D4')])))", 8, "one_of(): a note pattern in it never ends"),
        ("when(up, play(humanized(drift)))", 8, "humanized(): a note pattern in it never ends"),
    ],
)
def test_an_endless_pattern_played_once_is_refused_when_the_script_loads(
    tmp_path: Path, cue: str, line: int, message: str
) -> None:
    path = tmp_path / "drift.py"
    path.write_text(SCRIPT.format(cue=cue))
    with pytest.raises(PieceError) as e:
        load_piece(str(path))
    text = str(e.value)
    assert text.startswith(f"{path}:{line}: ") and message in text, text
    if "play(" in message:
        assert "events=N" in text and "loop(" in text and "hold(" in text  # what to write instead


@pytest.mark.parametrize(
    "cue",
    [
        'when(up, loop("drift"))',
        'loop("drift")',
        'when(up, hold("drift"))',
        "when(up, notes(pitch=['D4', 'F4'], events=2), phrase('A4'))",  # a pattern or a phrase: played
    ],
)
def test_an_endless_pattern_loops_and_holds(tmp_path: Path, cue: str) -> None:
    path = tmp_path / "drift.py"
    path.write_text(SCRIPT.format(cue=cue))
    assert load_piece(str(path)).sections[0].name == "one"


def test_a_held_endless_pattern_plays_on_while_the_gesture_is_held_and_stops_at_its_release() -> None:
    drift = notes(pitch=walk(60, low=48, high=72), duration=0.5, name="drift")  # a note every quarter second
    piece = Piece(
        title="Held drift",
        tempo=120,
        phrases={"drift": drift},
        sections=[Section("one", when(left_up(), hold("drift", dynamics=1.0, transpose=seq([12, 0]))))],
    )
    rec = Recorder()
    events, _ = run(piece, frames(6.0, left=[(1.0, 3.5)]), views=[rec])
    ns = [e for e in released(rec.played) if isinstance(e, NoteEvent)]
    start, end = 1.0 - 1e-9, 3.5 + 1e-9  # the hand is up from the frame at 1.0 s to the one before 3.5 s
    assert ns and all(start <= n.t < end for n in ns)
    assert len(ns) == 10  # 2.5 s of quarter seconds: the walk went on past its first bar (2 s)
    assert all(n.t + n.duration_s <= end for n in ns)  # the note sounding at the release ends there
    stream = drift.stream(np.random.default_rng(0))
    # One walk, on from event to event, transposed as its firing drew (once: 12 throughout).
    assert [n.pitch for n in ns] == [next(stream).pitch + 12 for _ in ns]
    assert [f["phrase"] for _, e, f in events if e == "trigger"] == ["drift"]


def test_all_of_reports_the_part_that_completed_it() -> None:
    left = above("HandLeft", "Head", name="left")
    right = above("HandRight", "Head", name="right")
    both = all_of(left, right, name="both", refractory_s=0.2)
    piece = Piece(
        title="Both", phrases={"a": phrase("G3")}, sections=[Section("one", when(both, play("a", quantise=None)))]
    )
    # The left hand first, then the right completes it; then the right first, the left completes it.
    events, _ = run(piece, frames(4.0, left=[(0.5, 1.5), (2.6, 3.5)], right=[(1.0, 1.5), (2.2, 3.5)]))
    triggers = [f for _, e, f in events if e == "trigger"]
    assert [f["part"] for f in triggers] == ["right", "left"]
    assert triggers[0]["position"][0] > 0.2 and triggers[1]["position"][0] < -0.2  # where that hand is


def test_a_loop_s_grid_may_be_a_pattern_and_each_channel_a_pattern_draws_gets_the_piece_s_program() -> None:
    from kuatro.sound import ControlEvent

    piece = Piece(
        title="Grid",
        tempo=60,
        program=40,
        phrases={"ost": phrase("D3 A3"), "a": phrase("D4")},
        sections=[
            Section(
                "one",
                loop("ost", quantise=seq([2.0])),
                when(left_up(), play("a", quantise=None, channel=choose([3, 5]))),
                until=Transition(timeout_s=4.0),
            ),
            Section("two"),
        ],
    )
    rec = Recorder()
    run(piece, frames(5.0, left=RAISES), views=[rec])
    ost = [n for n in rec.played if isinstance(n, NoteEvent) and n.source.endswith("/ost")]
    assert ost and abs(ost[0].t - 2.0) < 1e-6  # the first turn waited for beat 2 (a second a beat)
    programs = {
        e.channel: e.value for e in rec.played if isinstance(e, ControlEvent) and e.t == 0.0 and e.control is None
    }
    assert programs.get(3) == 40 and programs.get(5) == 40  # before any note, on every channel it may draw


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shifts=st.lists(st.integers(-12, 12), min_size=1, max_size=4), channels=st.lists(st.integers(0, 15), min_size=1))
def test_the_k_th_firing_plays_the_k_th_value_of_a_pattern_round_its_period(shifts, channels) -> None:
    ns = played(one_cue(transpose=seq(shifts), channel=seq(channels)))
    assert [n.pitch - 62 for n in ns] == [shifts[k % len(shifts)] for k in range(5)]
    assert [n.channel for n in ns] == [channels[k % len(channels)] for k in range(5)]


def test_a_failing_function_of_the_composer_is_logged_in_words_with_its_line_and_the_show_goes_on(caplog) -> None:
    from kuatro.clock import VirtualClock

    def answer(moment):
        return play(undefined_phrase)  # noqa: F821 - the composer's slip

    piece = Piece(
        title="Slip", phrases={"a": phrase("D4")}, sections=[Section("one", when(left_up(), answer, play("a")))]
    )
    rec = Recorder()
    with caplog.at_level("ERROR", logger="kuatro.perform"):
        Performance(piece, views=[rec], strict=False).run(frames(5.5, left=RAISES), VirtualClock(0.0))
    assert len([n for n in rec.played if isinstance(n, NoteEvent)]) == 5  # the cue's play sounds each time
    line = answer.__code__.co_firstlineno + 1
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 5 and all(f"test_play_patterns.py:{line}: left-up → call failed: " in m for m in messages)
    assert "name 'undefined_phrase' is not defined" in messages[0] and "NameError" not in messages[0]
