"""The simulated dancers follow the performance (issue 19): moves timed ``in_section`` begin
when their section really begins, the past never changes, seeded runs stay one run."""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import kuatro.commands.perform as perform_command
from kuatro.cli import main
from kuatro.errors import ConfigError
from kuatro.piece.loader import load_piece
from kuatro.sim.choreography import Choreography, in_section, keep_still, kick, raise_hand, walk_to
from kuatro.sim.scene import SimScene
from kuatro.sim.sensor import scene_sensors
from kuatro.skeleton import JOINT_INDEX

FRAME_S = 1 / 30
HAND_R, HEAD = JOINT_INDEX["HandRight"], JOINT_INDEX["Head"]

# Section II ends on a raised left hand, long before its plan (the plan counts the stillness that
# follows), so section III begins about 13 s early; its right hand rises 1 s into it.
EARLY_PIECE = """
from kuatro.piece.api import *

left_up = above("HandLeft", "Head", by=0.05, hold_s=0.3, name="left-up")
right_up = above("HandRight", "Head", by=0.05, hold_s=0.3, name="right-up")

piece = Piece(
    title="Early",
    tempo=90,
    phrases={"a": phrase("C4 E4 G4")},
    sections=[
        Section("I", until=Transition(timeout_s=3)),
        Section("II", when(left_up, play("a")), until=Transition(left_up, after_s=1, timeout_s=30)),
        Section("III", when(right_up, play("a")), until=Transition(right_up, after_s=1.5, timeout_s=20)),
    ],
    choreography=Choreography(
        [
            walk_to((0.3, 0.2), at=0.0, speed=0.6),
            raise_hand("left", at=in_section("II", 1.0), hold=2.0),
            keep_still(at=in_section("II", 2.0), duration=12.0),
            raise_hand("right", at=in_section("III", 1.0), hold=2.0),
        ]
    ),
)
"""


def score() -> list[Choreography]:
    return [
        Choreography(
            [
                walk_to((0.4, 0.0), at=0.0, speed=0.6),
                raise_hand("left", at=in_section("II", 1.0), hold=1.0),
                kick("right", at=in_section("III", 0.0)),
                keep_still(at=in_section("III", 0.0), duration=2.0),
                raise_hand("right", at=in_section("III", 1.0), hold=1.0),
                walk_to((-0.4, 0.3), at=in_section("III", 2.0), speed=0.6),
            ]
        ),
        Choreography([walk_to((-0.6, -0.2), at=0.0, speed=0.6), raise_hand("both", at=in_section("III", 0.5))]),
    ]


PLAN = {"I": 0.0, "II": 4.0, "III": 12.0}


def scene(begun: list[str] | None = None) -> SimScene:
    return SimScene.around(3, dancers=score(), seed=5, sections=PLAN, begun=begun)


def test_a_scene_without_begun_plays_the_plan():
    planned = scene()
    resolved = SimScene.around(3, dancers=[c.resolved(PLAN) for c in score()], seed=5)
    ts = np.arange(0.0, 20.0, 0.25)
    assert np.array_equal(planned.truth_many(ts), resolved.truth_many(ts))
    assert planned.begin_section("III", 3.0) is None  # planned already: nothing moves


def test_a_section_not_begun_waits_and_then_begins_where_the_performance_says():
    live = scene(["I", "II"])
    ts = np.arange(0.0, 16.0, FRAME_S)
    before = live.truth_many(ts)
    hands = before[:, 0, HAND_R, 1] - before[:, 0, HEAD, 1]
    assert hands.max() < 0  # III's moves do not come at their planned 12 s: they wait
    assert live.begin_section("III", 7.0) == 7.0
    after = live.truth_many(ts)
    changed = np.flatnonzero(np.any(before != after, axis=(1, 2, 3)))
    # The stillness fades the idle dance out 0.3 s ahead of it: the first change is then.
    assert 7.0 - 0.3 <= ts[changed[0]] <= 7.0 - 0.3 + FRAME_S
    assert np.array_equal(before[ts < 6.7], after[ts < 6.7])  # the past is the same, bit for bit
    hands = after[:, 0, HAND_R, 1] - after[:, 0, HEAD, 1]
    up = ts[hands > 0.05]
    assert 8.0 < up[0] < 8.0 + 0.5 + 0.1  # the raise 1 s into III, seen once its ramp is done
    # The same as a scene that knew III's start from the beginning.
    known = SimScene.around(3, dancers=score(), seed=5, sections={**PLAN, "III": 7.0})
    assert np.allclose(after, known.truth_many(ts), atol=1e-9)
    assert live.begin_section("III", 9.0) is None  # a section's moves are danced once


def test_moves_never_show_before_the_last_frame_produced():
    live = scene(["I", "II"])
    sensors = scene_sensors(live)
    from kuatro.clock import VirtualClock

    clock = VirtualClock(0.0)
    frames = [s.frames(clock) for s in sensors]
    seen = [[next(f) for _ in range(181)] for f in frames]  # 6 s of every sensor
    produced = live.produced_s
    assert 6.0 - FRAME_S < produced <= 6.0 + FRAME_S
    reference = scene(["I", "II"]).truth_many(np.arange(0.0, produced + 1e-9, FRAME_S / 4))
    placed = live.begin_section("III", 4.5)  # reported late: 4.5 s to 6 s are already seen
    assert placed == pytest.approx(produced)
    again = live.truth_many(np.arange(0.0, produced + 1e-9, FRAME_S / 4))
    assert np.array_equal(reference, again)  # nothing produced changes: no body jumps
    # Each move is put off until just after the last frame made (its lead-in included), not the
    # section as a whole: the walk 2 s into III keeps its place after III's real start.
    choreo = live.dancers[0].choreography.resolved(live.section_starts, waiting=True, floors=live.floors)
    at = {type(m).__name__ + getattr(m, "hand", ""): m.at for m in choreo.moves}
    assert at["Kick"] - m_lead("Kick", choreo) >= produced and at["Kick"] < produced + 0.2
    assert at["KeepStill"] == pytest.approx(produced + 0.3, abs=1e-5)
    assert at["RaiseHandright"] == pytest.approx(produced, abs=1e-5)
    assert at["RaiseHandleft"] == 5.0  # section II's, as planned
    walks = sorted(m.at for m in choreo.moves if type(m).__name__ == "WalkTo")
    assert walks == [0.0, 6.5]
    # The sensors read the truth afresh from their next frame on (no stale read-ahead).
    nxt = [next(f) for f in frames]
    assert all(n.t > produced for n in nxt)
    assert len(seen[0]) == 181


def m_lead(kind: str, choreo: Choreography) -> float:
    return next(m.lead_s() for m in choreo.moves if type(m).__name__ == kind)


def run_early(tmp_path: Path, seed: int, spy: list, *more: str) -> list[dict]:
    path = tmp_path / "early.py"
    path.write_text(EARLY_PIECE)
    ev = tmp_path / f"ev{seed}-{len(spy)}.jsonl"
    args = ["--no-entry-points", "perform", str(path), "--fast", "--seed", str(seed), "--events", str(ev), *more]
    assert main([*args, "--midi-file", str(tmp_path / "early.mid")]) == 0
    return [json.loads(line) for line in ev.read_text().splitlines()]


@pytest.fixture
def scenes(monkeypatch) -> list:
    """Every scene ``kuatro perform`` builds (the real function, watched)."""
    built: list = []
    real = perform_command.simulated_scene

    def watched(*args, **kwargs):
        s = real(*args, **kwargs)
        built.append(s)
        return s

    monkeypatch.setattr(perform_command, "simulated_scene", watched)
    return built


def test_a_section_that_begins_early_has_its_moves_at_its_real_start(tmp_path, scenes):
    events = run_early(tmp_path, 3, scenes)
    assert [e["section"] for e in events if e["event"] == "section"] == ["I", "II", "III"]
    assert events[-1]["reason"] == "piece"
    (live,) = scenes
    began = {e["section"]: e["t"] for e in events if e["event"] == "section"}
    t3 = began["III"]
    piece = load_piece(tmp_path / "early.py")
    assert piece.planned_starts["III"] - t3 > 8.0  # III really began long before its plan
    # On --fast scene time is performance time; the first section is the plan's, from 0.
    assert live.section_starts == pytest.approx({**began, "I": 0.0}, abs=1e-6)
    # In the simulator's truth: III's right hand rises 1 s after III's real start. The scene
    # as it was before III began is the reference: the first frame that differs is the move's.
    before = SimScene.around(
        3,
        dancers=piece.written_choreographies,
        seed=3,
        sections={**piece.planned_starts, "II": live.section_starts["II"]},
        begun=["I", "II"],
    )
    ts = np.arange(0.0, t3 + 6.0, FRAME_S / 2)
    a, b = before.truth_many(ts), live.truth_many(ts)
    first = ts[np.flatnonzero(np.any(a != b, axis=(1, 2, 3)))[0]]
    assert abs(first - (t3 + 1.0)) <= FRAME_S + 1e-9
    up = ts[(b[:, 0, HAND_R, 1] - b[:, 0, HEAD, 1]) > 0.05]
    assert t3 + 1.0 < up[0] < t3 + 1.0 + 0.6
    # and the right hand's gesture ended the piece: III's own transition came from its move
    ends = [e for e in events if e["event"] == "transition" and e["section"] == "III"]
    assert ends and ends[0]["gesture"] == "right-up" and ends[0]["t"] < piece.planned_starts["III"]


def test_seeds_give_identical_runs(tmp_path, scenes):
    one, two = run_early(tmp_path, 7, scenes), run_early(tmp_path, 7, scenes)
    assert one == two
    ts = np.arange(0.0, 20.0, 0.1)
    assert np.array_equal(scenes[0].truth_many(ts), scenes[1].truth_many(ts))
    assert scenes[0].section_starts == scenes[1].section_starts


def test_from_section_begins_there_and_follows_on(tmp_path, scenes):
    events = run_early(tmp_path, 3, scenes, "--from-section", "III")
    assert [e["section"] for e in events if e["event"] == "section"] == ["III"]
    assert events[-1]["reason"] == "piece"
    (live,) = scenes
    piece = load_piece(tmp_path / "early.py")
    # The dancers begin where the plan puts III: its moves at its planned start.
    assert live.section_starts == piece.planned_starts
    assert not math.isinf(live.produced_s)


# ---------------------------------------------------------------------- --watch: an edited choreography


def renamed_score() -> list[Choreography]:
    """``score()`` with its section III renamed "Three" and its moves there changed (dancer 0
    raises her left hand where she raised her right)."""
    out = []
    for part in score():
        moves = []
        for m in (*part.moves, *part.pending):
            if getattr(m.at, "section", None) == "III":
                m = replace(m, at=in_section("Three", m.at.at))
                if getattr(m, "hand", None) == "right":
                    m = replace(m, hand="left")
            moves.append(m)
        out.append(Choreography(moves, energy=part.energy))
    return out


def test_an_edit_takes_over_from_the_last_frame_produced_and_the_past_stays():
    live = scene(["I", "II"])
    produced = 6.0
    live.produced_s = produced  # the sensors have made their frames up to 6 s
    ts = np.arange(0.0, produced, FRAME_S / 4)
    before = live.truth_many(ts)
    revision = live.revision
    since = live.take_edit(renamed_score(), {**PLAN, "Three": PLAN["III"]})
    assert since == produced and live.revision == revision + 1
    assert np.array_equal(live.truth_many(ts), before)  # nothing produced changes
    assert live.planned["Three"] == PLAN["III"]
    assert live.begin_section("III", 7.0) is None  # the old name has no moves any more
    assert live.begin_section("Three", 7.0) == 7.0
    moves = live.dancers[0].choreography.resolved(live.section_starts, waiting=True, floors=live.floors).moves
    hands = [(m.hand, m.at) for m in moves if type(m).__name__ == "RaiseHand"]
    assert hands == [("left", 5.0), ("left", 8.0)]  # II's as it was danced, then the edit's in Three
    # The edit's section is danced where it began: the left hand is up after 8 s.
    t = np.arange(8.0, 9.5, 0.1)
    assert (live.truth_many(t)[:, 0, JOINT_INDEX["HandLeft"], 1] > live.truth_many(t)[:, 0, HEAD, 1]).any()
    # The same edit again changes nothing.
    assert live.take_edit(renamed_score(), {**PLAN, "Three": PLAN["III"]}) is None


def test_an_edit_keeps_the_moves_begun_and_refuses_another_number_of_parts():
    live = scene(["I", "II"])
    live.produced_s = 5.2  # II's left hand (at 5.0) has begun rising
    edited = [Choreography([walk_to((0.4, 0.0), at=0.0, speed=0.6)]), score()[1]]  # dancer 0's II and III gone
    live.take_edit(edited, PLAN)
    moves = live.dancers[0].choreography.resolved(live.section_starts, waiting=True, floors=live.floors)
    assert [type(m).__name__ for m in moves.moves] == ["WalkTo", "RaiseHand"]  # begun: danced to its end
    assert not live.dancers[0].choreography.pending or all(
        m.at.section in live.section_starts for m in live.dancers[0].choreography.pending
    )
    with pytest.raises(ConfigError, match="the edit has 1 parts, the scene 2 dancers"):
        live.take_edit(edited[:1], PLAN)


class _EditingWatcher(perform_command._Watcher):
    """The real ``--watch`` reader, and the composer saving an edit at the 3rd look (1.5 s in)."""

    edit: tuple[str, str] = ("", "")
    looks = 0

    def __call__(self):
        type(self).looks += 1
        if type(self).looks == 3:
            text = self.path.read_text().replace(*self.edit)
            self.path.write_text(text)
            st = self.path.stat()
            os.utime(self.path, ns=(st.st_mtime_ns + 10**9, st.st_mtime_ns + 10**9))
        return super().__call__()


def test_watch_renaming_a_section_moves_the_simulated_dancers_with_it(tmp_path, scenes, monkeypatch, caplog):
    """Renamed while section I plays, III is danced under its new name: its right hand rises and
    ends the piece on its gesture (without the edit's choreography it would wait for its
    timeout: the old name never begins)."""
    monkeypatch.setattr(_EditingWatcher, "edit", ('"III"', '"III. Reach"'))
    monkeypatch.setattr(_EditingWatcher, "looks", 0)
    monkeypatch.setattr(perform_command, "_Watcher", _EditingWatcher)
    with caplog.at_level(logging.INFO, logger="kuatro.perform"):
        events = run_early(tmp_path, 3, scenes, "--watch")
    assert [e["section"] for e in events if e["event"] == "section"] == ["I", "II", "III. Reach"]
    assert any(e["event"] == "edit" for e in events)
    ends = [e for e in events if e["event"] == "transition" and e["section"] == "III. Reach"]
    assert ends and ends[0]["gesture"] == "right-up"
    (live,) = scenes
    assert "III. Reach" in live.section_starts and "III" not in live.section_starts
    assert "the simulated dancers dance the edited choreography from" in caplog.text
