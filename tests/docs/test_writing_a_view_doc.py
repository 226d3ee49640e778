"""The complete view of docs/writing-a-view.md works as the page says: it keeps the view
contract, and `kuatro --plugins-dir` hosts it under perform; the page's subscription hears a
performance's sections, and its table of faces names every face."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from bodies import STANDING
from conftest import import_file, write_doc_example
from kuatro import faces
from kuatro.cli import main
from kuatro.clock import VirtualClock
from kuatro.piece.api import Piece, Section, Transition, above, phrase, play, when
from kuatro.piece.performance import Performance
from kuatro.scene import SceneFrame
from kuatro.testing import check_view

DOC = Path(__file__).resolve().parents[2] / "docs" / "writing-a-view.md"


def write_example(folder: Path) -> Path:
    return write_doc_example("writing-a-view.md", folder / "lights.py")


def test_the_documented_view_keeps_the_contract(tmp_path):
    module = import_file(write_example(tmp_path))
    check_view(module.Lights, options={"target": "127.0.0.1:9"})


def test_the_documented_command_runs(tmp_path):
    write_example(tmp_path)
    argv = [
        "--no-entry-points",
        "--plugins-dir",
        str(tmp_path),
        "perform",
        "liminal",
        "--fast",
        "--duration",
        "2",
        "--view",
        "lights:target=127.0.0.1:9",
        "--midi-file",
        str(tmp_path / "m.mid"),
    ]
    assert main(argv) == 0


def test_the_documented_subscription_hears_the_sections(capsys):
    block = next(code for code in re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S) if "subscribe(" in code)
    namespace: dict = {}
    exec(compile("import kuatro\n" + block, "writing-a-view.md", "exec"), namespace)
    cues = namespace["Cues"]
    check_view(cues)  # with no performance it subscribes to nothing and keeps the contract
    piece = Piece(
        title="Two",
        tempo=120,
        phrases={"call": phrase("G3")},
        sections=[
            Section("one", when(above("HandLeft", "Head", name="up"), play("call")), until=Transition(timeout_s=0.5)),
            Section("two", until=Transition(timeout_s=0.5)),
        ],
    )
    view = cues()
    body = (STANDING + (0.0, 0.0, 2.0))[None]
    frames = [
        SceneFrame(k / 30, np.array([0]), body, np.ones((1, 25)), np.zeros((1, 2), dtype=np.int8)) for k in range(1, 60)
    ]
    Performance(piece, views=[view], strict=True).run(frames, VirtualClock(0.0))
    out = capsys.readouterr().out
    assert "section one" in out and "section two" in out
    assert view._unsubscribe is None  # ended in close


def test_the_faces_table_names_every_face():
    text = DOC.read_text()
    for name in faces.__all__:
        if name.endswith("Face"):
            assert name in text, f"docs/writing-a-view.md does not name {name}"
    for member in ("subscribe", "live_recalibration", "set_calibration", "last_step_t", "t0"):
        assert f"`{member}" in text, member
