"""The examples an artist copies: the minimal piece, and the third-party view plugin package."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from kuatro.clock import VirtualClock
from kuatro.piece.loader import load_piece
from kuatro.registry import load_plugins
from kuatro.sim import scene_sensors

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
PACKAGE = EXAMPLES / "kuatro-view-example"


def test_the_minimal_piece_has_one_section_and_one_gesture():
    piece = load_piece(str(EXAMPLES / "minimal_piece.py"))
    assert len(piece.sections) == 1 and len(piece.sections[0].cues) == 1
    assert piece.sections[0].cues[0].gesture.name == "left-hand-rises"
    assert piece.choreography is not None


def test_the_view_package_declares_its_kuatro_entry_point():
    meta = tomllib.loads((PACKAGE / "pyproject.toml").read_text())
    assert meta["project"]["entry-points"]["kuatro"] == {"trace": "kuatro_view_example"}
    assert "kuatro" in meta["project"]["dependencies"]


@pytest.fixture
def example_module(monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    monkeypatch.syspath_prepend(str(PACKAGE))
    import kuatro_view_example

    return kuatro_view_example


def test_the_view_plugs_into_a_performance(example_module, tmp_path):
    """What the entry point does once installed: the registry finds the view, and a
    performance feeds it frames and notes."""
    plugins = load_plugins(entry_points=False, extra=(example_module,))
    view = plugins.view("trace")(options={"path": str(tmp_path / "trace.jsonl"), "every": 1})
    from kuatro.commands.perform import simulated_scene
    from kuatro.fusion.core import FusionCore
    from kuatro.piece.performance import Performance
    from kuatro.server.pipeline import Pipeline

    piece = load_piece(str(EXAMPLES / "minimal_piece.py"))
    scene = simulated_scene(piece, seed=0)
    clock = VirtualClock(0.0)
    pipeline = Pipeline(FusionCore(scene.true_calibration()), scene_sensors(scene, duration_s=4.0), clock)
    Performance(piece, views=[view], strict=True).run(pipeline.frames(), clock)
    kinds = [line.split('"kind": "')[1].split('"')[0] for line in (tmp_path / "trace.jsonl").read_text().splitlines()]
    assert kinds.count("people") > 60 and "note" in kinds


def test_the_packages_own_tests_pass():
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(PACKAGE / "tests")],
        cwd=PACKAGE,
        capture_output=True,
        text=True,
        timeout=120,
        env={**__import__("os").environ, "PYTHONPATH": str(PACKAGE)},
    )
    assert result.returncode == 0, result.stdout + result.stderr
