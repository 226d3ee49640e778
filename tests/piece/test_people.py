"""Who is on stage, said (``kuatro.piece.people``): each person entering, lost and back is one
log line and one event with the person and where; the end summary says who was lost when; a
piece naming a person its choreography does not have is warned of at load time, with its line."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from kuatro.clock import VirtualClock
from kuatro.piece.api import Piece, Section, above, control, distance, person, phrase, play, when
from kuatro.piece.gestures import MotionTracker
from kuatro.piece.performance import Performance
from kuatro.scene import SceneFrame
from kuatro.sim.choreography import Choreography

from .conftest import body, frame


def _piece(**kwargs) -> Piece:
    hand_up = above("HandLeft", "Head", name="left-hand-rises")
    return Piece(
        title="People", phrases={"call": phrase("G3")}, sections=[Section("one", when(hand_up, play("call")))], **kwargs
    )


def _frames() -> list[SceneFrame]:
    """Person 0 from the start; person 1 enters at 1 s, is lost at 2 s and is back at 3 s."""
    out = []
    for k in range(1, 4 * 30 + 1):
        t = k / 30
        bodies = {0: body(0.0, 2.0)}
        if 1.0 <= t < 1.9 or t >= 3.0:
            bodies[1] = body(1.5, 2.5)
        new = (0,) if k == 1 else ((1,) if abs(t - 1.0) < 1e-9 else ())
        lost = (1,) if abs(t - 2.0) < 1e-9 else ()
        f = frame(100 + t, bodies, new=new, lost=lost)
        if abs(t - 3.0) < 1e-9:
            f = SceneFrame(f.t, f.user_ids, f.positions, f.confidence, f.hands, returned_users=(1,))
        out.append(f)
    return out


def test_entering_leaving_and_returning_are_events_log_lines_and_in_the_summary(caplog) -> None:
    events: list = []
    perf = Performance(_piece(), listeners=[lambda t, e, f: events.append((round(t, 3), e, f))], strict=True)
    with caplog.at_level(logging.INFO, logger="kuatro.perform"):
        perf.run(iter(_frames()), VirtualClock(100.0))
    people = [(t, e, f) for t, e, f in events if e in ("enter", "leave", "return")]
    assert [(t, e, f["person"]) for t, e, f in people] == [
        (0.033, "enter", 0),
        (1.0, "enter", 1),
        (2.0, "leave", 1),
        (3.0, "return", 1),
    ]
    assert people[1][2]["x"] == pytest.approx(1.5, abs=0.05) and people[1][2]["z"] == pytest.approx(2.5, abs=0.05)
    assert people[2][2]["x"] == pytest.approx(1.5, abs=0.05)  # where she was last seen
    lines = [r.getMessage() for r in caplog.records if "person 1" in r.getMessage()]
    assert lines == [
        "0:01.0  person 1 enters at (+1.50, +2.50)",
        "0:02.0  person 1 is lost at (+1.50, +2.50)",
        "0:03.0  person 1 is back at (+1.50, +2.50)",
    ]
    assert "  person 1 was lost at 2.0 s (+1.50, +2.50), back at 3.0 s as person 1" in perf.summary.splitlines()


def test_a_loss_with_no_return_is_in_the_summary() -> None:
    perf = Performance(_piece(), strict=True)
    perf.run(iter(_frames()[:80]), VirtualClock(100.0))
    assert "  person 1 was lost at 2.0 s (+1.50, +2.50) and did not come back" in perf.summary.splitlines()


def test_a_person_the_choreography_does_not_have_is_warned_of_with_its_line() -> None:
    reach = above("HandLeft", "Head", who=2, name="reach")
    line = reach.where.line
    apart = control(cc=74, source=distance(person(0), person(3)), range=(0.5, 3.0), name="apart")
    piece = Piece(
        title="Duet",
        phrases={"call": phrase("G3")},
        sections=[Section("one", when(reach, play("call")))],
        controls=[apart],
        choreography=[Choreography(), Choreography()],
    )
    warned = [w for w in piece.warnings if "names person" in w]
    assert len(warned) == 2
    assert warned[0].startswith(f"{__file__}:{line}: who=2 of 'reach' names person 2")
    assert "choreography has 2 parts (persons 0..1)" in warned[0]
    assert warned[1].startswith(f"{__file__}:{line + 2}: person(3) names person 3")
    # A piece whose people all dance is not warned; nor one with no choreography.
    assert not [w for w in _piece(choreography=[Choreography()] * 3).warnings if "names person" in w]


def test_cast_people_are_their_part_whatever_the_order_of_entry() -> None:
    tracker = MotionTracker()
    tracker.cast(2)
    m = tracker.update(frame(0.0, {1: body(1.0)}, new=(1,)))
    assert m.order.tolist() == [1]  # part 1 entered first: she is still person(1)
    m = tracker.update(frame(0.1, {0: body(0.0), 1: body(1.0), 7: body(2.0)}, new=(0, 7)))
    assert m.order.tolist() == [0, 1, 2]
    plain = MotionTracker()
    plain.update(frame(0.0, {1: body(1.0)}))
    assert plain.update(frame(0.1, {0: body(0.0), 1: body(1.0)})).order.tolist() == [1, 0]
    assert np.all(m.user_ids == [0, 1, 7])
