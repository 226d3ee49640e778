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


def _specials(tmp_path):
    """A device, a FIFO, a socket and a link to a device: none of them may be replaced."""
    import socket

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    sock_path = tmp_path / "sock"
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(sock_path))
    link = tmp_path / "link"
    link.symlink_to("/dev/null")
    return sock, {"/dev/null": "a device", str(fifo): "a FIFO", str(sock_path): "a socket", str(link): "a device"}


@pytest.mark.parametrize("writer", ["write_atomic", "check_writable", "AtomicFile"])
def test_devices_fifos_sockets_and_links_to_them_are_refused_before_any_work(tmp_path, writer):
    from kuatro.support import atomic

    sock, specials = _specials(tmp_path)
    try:
        before = sorted(p.name for p in tmp_path.iterdir())
        for path, kind in specials.items():
            with pytest.raises(OSError, match=f"is {kind}, not a regular file"):
                if writer == "write_atomic":
                    atomic.write_atomic(path, "x")
                else:
                    getattr(atomic, writer)(path)
        assert os.path.islink(tmp_path / "link") and stat.S_ISCHR(os.stat("/dev/null").st_mode)
        assert stat.S_ISFIFO(os.stat(tmp_path / "pipe").st_mode)
        assert sorted(p.name for p in tmp_path.iterdir()) == before  # no temporary file left behind
    finally:
        sock.close()
