"""Writing files so that a crash leaves either the old file or the new one, never half of one."""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from pathlib import Path

_SPECIAL = (
    (stat.S_ISCHR, "a device"),
    (stat.S_ISBLK, "a device"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISSOCK, "a socket"),
)


def refuse_special(path: str | os.PathLike[str]) -> Path:
    """Raise ``OSError`` when ``path`` names (or links to) something that is not a regular file:
    a device (``/dev/full``), a FIFO, a socket. Renaming a file over such a node would replace
    it (issue 18: ``--events /dev/full`` as root left a regular file where the device was), and
    writing to it in place would not be atomic, so neither is attempted."""
    path = Path(path)
    try:
        mode = path.stat().st_mode  # follows a symlink to what it names
    except (FileNotFoundError, NotADirectoryError):
        return path  # nothing there yet (or a dangling link, or no such folder: said later)
    except OSError as e:
        raise OSError(e.errno, f"cannot check what is there: {e.strerror}", str(path)) from e
    if stat.S_ISDIR(mode):
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    if not stat.S_ISREG(mode):
        kind = next((name for test, name in _SPECIAL if test(mode)), "not a regular file")
        raise OSError(
            errno.EINVAL, f"is {kind}, not a regular file: Kuatro writes files whole and will not replace it", str(path)
        )
    return path


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it over ``path``.
    Refuses, before any work, a ``path`` that is not a regular file (``refuse_special``)."""
    path = refuse_special(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        _open_mode(fd)
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _fsync_dir(path.parent)


def _open_mode(fd: int) -> None:
    """mkstemp makes the file private; give it the mode an ordinary open() would have."""
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` itself durable (best effort: not every file system can)."""
    try:
        dir_fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass


def check_writable(path: str | os.PathLike[str], *, make_folder: bool = False) -> Path:
    """Check, before any work, that a file can be written at ``path`` the way ``write_atomic``
    and ``AtomicFile`` do (a temporary file in the same folder, renamed over ``path``).

    A missing folder is an error (a mistyped ``--out`` should not make folders), unless
    ``make_folder``. Raises ``OSError`` whose ``strerror`` a user can act on: the path is a
    folder, a device, FIFO or socket (or a link to one), its folder is missing or is a file, or the
    folder cannot be written."""
    path = refuse_special(path)
    if make_folder:
        path.parent.mkdir(parents=True, exist_ok=True)
    elif not path.parent.exists():
        raise FileNotFoundError(errno.ENOENT, f"folder {path.parent} does not exist", str(path))
    if not path.parent.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"{path.parent} is not a folder", str(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".check", dir=path.parent)
    os.close(fd)
    os.unlink(tmp)
    return path


class AtomicFile:
    """A file written in a stream under a temporary name beside ``path`` and renamed over it by
    ``commit()``: an existing file at ``path`` stays whole until the new one is complete.

    The temporary name is ``NAME.XXXXXX.partial`` in the same folder (visible, so that after a
    crash the partial recording is easy to find and, being flushed as it goes, to read). ``abort``
    removes it, or keeps it and returns its path when what it holds is worth keeping.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = check_writable(path, make_folder=True)
        fd, tmp = tempfile.mkstemp(prefix=f"{self.path.name}.", suffix=".partial", dir=self.path.parent)
        _open_mode(fd)
        self.temp_path = Path(tmp)
        self.file = os.fdopen(fd, "wb")
        self.replaces = self.path.exists()  # known at the start: the caller may say so
        self.done = False

    def sync(self) -> None:
        """Flush and fsync what was written so far (the partial file is readable up to here)."""
        self.file.flush()
        try:
            os.fsync(self.file.fileno())
        except OSError:
            pass

    def commit(self) -> None:
        """Make the file whole on disk and rename it over ``path``."""
        if self.done:
            return
        self.done = True
        try:
            self.sync()
        finally:
            self.file.close()
        os.replace(self.temp_path, self.path)
        _fsync_dir(self.path.parent)

    def abort(self, keep: bool = False) -> Path | None:
        """Give up: ``path`` is left as it was. Returns the kept partial file, or None."""
        if self.done:
            return None
        self.done = True
        try:
            self.file.close()
        except OSError:
            pass
        if keep:
            return self.temp_path
        try:
            os.unlink(self.temp_path)
        except FileNotFoundError:
            pass
        return None
