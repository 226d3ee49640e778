"""The example view, as its author would test it: Kuatro's contract check, then what the view
itself promises, with frames from kuatro.testing's frame builder (a pytest fixture)."""

from __future__ import annotations

import json

import kuatro_view_example
import pytest

import kuatro
from kuatro.testing import check_view


def test_keeps_the_view_contract(tmp_path):
    view = check_view(kuatro_view_example.TraceView, options={"path": str(tmp_path / "trace.jsonl")})
    kinds = [json.loads(line)["kind"] for line in (tmp_path / "trace.jsonl").read_text().splitlines()]
    assert "people" in kinds and "note" in kinds and view._file is None  # closed


def test_writes_people_and_notes(tmp_path, frame_builder):
    path = tmp_path / "trace.jsonl"
    view = kuatro_view_example.TraceView(options={"path": str(path), "every": 2})
    with kuatro.ViewHost([view], strict=True) as host:
        for k in range(4):
            host.update(
                frame_builder.frame(k / 30, {4: (0.0, 2.0)}, hands=(kuatro.HandState.CLOSED, kuatro.HandState.OPEN))
            )
        host.play(kuatro.NoteEvent(t=0.1, pitch=43, velocity=80, duration_s=1.0, position=(-0.22, 0.86, 2.0)))
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [line["kind"] for line in lines] == ["people", "people", "note"]
    assert lines[0]["people"][0]["id"] == 4
    assert lines[0]["people"][0]["hands"]["left"] == [-0.22, 0.86, 2.0]
    assert lines[0]["people"][0]["hand_states"] == ["closed", "open"]
    assert lines[2]["pitch"] == 43 and lines[2]["position"] == [-0.22, 0.86, 2.0]


def test_a_misspelled_option_is_named():
    with pytest.raises(kuatro.ConfigError, match="unknown option 'pth' \\(did you mean 'path'\\?\\)"):
        kuatro_view_example.TraceView(options={"pth": "x"})
