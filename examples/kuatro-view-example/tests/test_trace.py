"""The example view, as its author would test it: through Kuatro's plugin registry, with a
scene frame and a note."""

from __future__ import annotations

import json

import numpy as np
import pytest

import kuatro_view_example
from kuatro.errors import ConfigError
from kuatro.registry import load_plugins
from kuatro.scene import SceneFrame
from kuatro.skeleton import JOINT_INDEX, N_JOINTS
from kuatro.sound import NoteEvent


def one_person(t: float) -> SceneFrame:
    pos = np.zeros((1, N_JOINTS, 3))
    pos[0, :, 1] = 1.0
    pos[0, JOINT_INDEX["HandLeft"]] = (-0.3, 1.9, 2.0)
    return SceneFrame(
        t=t, user_ids=np.array([4]), positions=pos, confidence=np.ones((1, N_JOINTS)),
        hands=np.array([[2, 1]], dtype=np.int8),
    )  # fmt: skip


def test_registered_as_a_kuatro_view():
    plugins = load_plugins(entry_points=False, extra=(kuatro_view_example,))
    assert plugins.view("trace") is kuatro_view_example.TraceView


def test_writes_people_and_notes(tmp_path):
    path = tmp_path / "trace.jsonl"
    view = kuatro_view_example.TraceView(options={"path": str(path), "every": 2})
    view.open()
    for k in range(4):
        view.update(one_person(k / 30))
    view.play(NoteEvent(t=0.1, pitch=43, velocity=80, duration_s=1.0, position=(-0.3, 1.9, 2.0)))
    view.close()
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [line["kind"] for line in lines] == ["people", "people", "note"]
    assert lines[0]["people"][0]["hands"]["left"] == [-0.3, 1.9, 2.0]
    assert lines[0]["people"][0]["hand_states"] == ["closed", "open"]
    assert lines[2]["pitch"] == 43 and lines[2]["position"] == [-0.3, 1.9, 2.0]


def test_a_misspelled_option_is_named():
    with pytest.raises(ConfigError, match="unknown option 'pth' \\(did you mean 'path'\\?\\)"):
        kuatro_view_example.TraceView(options={"pth": "x"})
