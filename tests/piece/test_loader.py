"""Loading piece scripts: a broken piece fails at load with its file, its line and what is wrong."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from kuatro.errors import PieceError
from kuatro.piece.loader import load_piece

GOOD = """\
from kuatro.piece.api import *

rises = above("HandLeft", "Head", name="left-hand-rises")
piece = Piece(
    title="Good",
    phrases={"call": phrase("G3 B3 D4")},
    sections=[Section("only", when(rises, play("call")))],
)
"""


def write(tmp_path: Path, text: str, name: str = "piece.py") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_a_good_piece_loads_by_path(tmp_path):
    path = write(tmp_path, GOOD)
    piece = load_piece(str(path))
    assert piece.title == "Good" and [s.name for s in piece.sections] == ["only"]
    assert piece.path == str(path)
    assert piece.sections[0].cues[0].gesture.where.line == 3


@pytest.mark.parametrize(
    "change, line, message",
    [
        (('play("call")))]', 'play("call"))]'), 7, "syntax error"),
        (('"HandLeft", "Head"', '"HandLeftt", "Head"'), 3, "unknown joint 'HandLeftt' (did you mean 'HandLeft'?)"),
        (('play("call")', 'play("cal")'), 7, "unknown phrase 'cal' (did you mean 'call'?)"),
        (('rises = above("HandLeft", "Head"', 'rises = inside("HandLeft", Cylinder((0, 0), 0)'), 3, "bad zone"),
        (('phrase("G3 B3 D4")', 'phrase("G3 B3 Q4")'), 6, ""),
        (
            ('title="Good",', 'title="Good", sections_=[],'),
            4,
            "Piece() has no keyword sections_= (did you mean 'sections'?); it takes title, sections",
        ),
    ],
)
def test_a_broken_piece_names_file_line_and_what(tmp_path, change, line, message):
    path = write(tmp_path, GOOD.replace(*change))
    with pytest.raises(PieceError) as e:
        load_piece(str(path))
    text = str(e.value)
    assert text.startswith(f"{path}:{line}:"), text
    assert message in text
    assert "Error:" not in text  # no Python class name before the composer's message


def test_a_script_without_a_piece(tmp_path):
    path = write(tmp_path, "x = 1\n")
    with pytest.raises(PieceError, match="defines no `piece`"):
        load_piece(str(path))


def test_unknown_names_and_missing_files():
    from kuatro.registry import load_plugins

    plugins = load_plugins(entry_points=False)
    with pytest.raises(PieceError, match="unknown piece 'limnal' \\(did you mean 'liminal'\\?\\)"):
        load_piece("limnal", plugins)
    with pytest.raises(PieceError, match="no such piece script"):
        load_piece("./nowhere.py", plugins)


def test_a_duplicate_section_and_an_unknown_transition_target(tmp_path):
    text = GOOD.replace(
        'sections=[Section("only", when(rises, play("call")))],',
        'sections=[\n        Section("a", when(rises, play("call")), until=Transition(rises, to="c")),\n        '
        'Section("b"),\n    ],',
    )
    path = write(tmp_path, text)
    with pytest.raises(PieceError) as e:
        load_piece(str(path))
    assert str(e.value).startswith(f"{path}:8:") and "unknown section 'c'" in str(e.value)
