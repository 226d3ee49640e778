"""Files written so that a crash cannot corrupt them."""

from __future__ import annotations

import os
import stat

import pytest

from kuatro.support.atomic import write_atomic


def test_replaces_the_file_whole_with_ordinary_permissions(tmp_path):
    path = tmp_path / "room.yaml"
    path.write_text("old")
    write_atomic(path, "new")
    assert path.read_text() == "new"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert [p.name for p in tmp_path.iterdir()] == ["room.yaml"]


def test_a_failure_mid_write_leaves_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "room.yaml"
    path.write_text("old")

    def crash(*args):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        write_atomic(path, "new")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["room.yaml"]
