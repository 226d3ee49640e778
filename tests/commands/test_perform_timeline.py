"""``kuatro perform PIECE --fast --timeline FILE.png`` (issue 22): the parts' moves, the planned
and the actual section times, the triggers and the mappings' values, drawn after the show."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from kuatro.cli import main

ROOT = Path(__file__).resolve().parents[2]
MINIMAL = ROOT / "examples" / "minimal_piece.py"

PLANNED = """\
from kuatro.piece.api import *
up = above("HandLeft", "Head", hysteresis=0.15, name="left-up")
reach = control(cc=74, source=height("HandLeft"), range=(0.8, 2.0), name="reach")
piece = Piece(
    title="Planned",
    phrases={"a": phrase("G3")},
    controls=[reach],
    sections=[
        Section("one", when(up, "a"), until=Transition(up, after_s=3.0, timeout_s=8)),
        Section("two", when(up, "a")),
    ],
    choreography=Choreography([
        raise_hand("left", at=in_section("one", 1.0)),
        raise_hand("left", at=in_section("one", 4.0)),
        raise_hand("left", at=in_section("two", 1.0)),
    ]),
)
"""


def test_the_timeline_is_drawn_after_a_fast_performance(tmp_path: Path, capsys) -> None:
    pytest.importorskip("matplotlib")
    script = tmp_path / "planned.py"
    script.write_text(PLANNED)
    image, events = tmp_path / "timeline.png", tmp_path / "events.jsonl"
    assert (
        main(["--no-entry-points", "perform", str(script), "--fast", "--timeline", str(image), "--events", str(events)])
        == 0
    )
    data = image.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert f"timeline: {image}" in capsys.readouterr().out
    lines = [json.loads(line) for line in events.read_text().splitlines()]
    controls = [e for e in lines if e["event"] == "control"]  # the mappings' values are in the events file too
    assert controls and {c["name"] for c in controls} == {"reach"} and all(0 <= c["level"] <= 1 for c in controls)
    assert controls[0]["kind"] == "midi" and controls[0]["control"] == 74


def test_the_timeline_records_and_draws_a_performance(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from kuatro.clock import VirtualClock
    from kuatro.piece.loader import load_piece
    from kuatro.piece.performance import Performance
    from kuatro.piece.timeline import TimelineRecorder, _moves, draw_timeline

    from ..piece.conftest import body, frame

    piece = load_piece(str(MINIMAL))
    record = TimelineRecorder()
    perf = Performance(piece)
    perf.subscribe(record)
    hands = [frame(k / 30, {0: body(HandLeft=(-0.3, 1.9 if 20 < k < 40 else 0.9, 2.0))}) for k in range(1, 90)]
    perf.run(hands, VirtualClock(0.0))
    assert record.sections == [(1 / 30, "only")] and len(record.triggers) == 1 and record.end is not None
    assert [label for _, _, label in _moves(piece.choreography)] == ["raise hand"] * 3
    out = draw_timeline(piece, record, tmp_path / "t.svg")
    assert out.read_text(encoding="utf-8").lstrip().startswith("<?xml")


def test_a_timeline_that_cannot_be_written_is_refused_before_the_show(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "no" / "such" / "dir" / "t.png"
    code = main(["--no-entry-points", "perform", str(MINIMAL), "--fast", "--duration", "1", "--timeline", str(missing)])
    assert code == 2 and "--timeline" in capsys.readouterr().err
