"""What ``--watch`` says an edit changed (issue 22): a play's parameters are named with their
old and new values, not only the phrase, so an edit of ``transpose=`` alone is not silent."""

from __future__ import annotations

from pathlib import Path

from kuatro.piece.live_edit import changes
from kuatro.piece.loader import load_piece

SCRIPT = """\
from kuatro.piece.api import *
up = above("HandLeft", "Head", name="up")
piece = Piece(title="Live", phrases={"a": phrase("C4 E4")}, sections=[
    Section("one", when(up, play("a", transpose=PARAM)), until=Transition(timeout_s=60)),
])
"""


def _said(tmp_path: Path, before: str, after: str) -> list[str]:
    (tmp_path / "old.py").write_text(SCRIPT.replace("PARAM", before))
    (tmp_path / "new.py").write_text(SCRIPT.replace("PARAM", after))
    old, new = load_piece(tmp_path / "old.py"), load_piece(tmp_path / "new.py")
    return changes(old, new, old.sections[0], new.sections[0])


def test_a_changed_transpose_is_named_with_both_values(tmp_path: Path) -> None:
    assert _said(tmp_path, "5", "7") == ["cue 1 (up) → a (transpose 5 → 7)"]


def test_a_pattern_given_for_a_value_is_named(tmp_path: Path) -> None:
    assert _said(tmp_path, "0", "seq([0, 2, 4])") == ["cue 1 (up) → a (transpose 0 → seq([0, 2, 4], repeats=None))"]


def test_an_unchanged_play_says_nothing(tmp_path: Path) -> None:
    assert _said(tmp_path, "seq([0, 2])", "seq([0, 2])") == []
