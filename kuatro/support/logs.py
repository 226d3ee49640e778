"""The log of a run: every line stamped with its ISO 8601 time, on stderr and optionally in a
rotating file (issue 18: a show that runs for weeks unattended is read afterwards, line by line).

``kuatro: `` stays at the head of the message so that a line names its program in a shared
terminal or journal; ``--debug`` adds the logger's name and the level."""

from __future__ import annotations

import contextlib
import datetime
import logging
import logging.handlers
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TextIO

#: A log file rolls over at this size, keeping this many older files beside it (``PATH.1`` …).
LOG_FILE_BYTES = 10 * 1024 * 1024
LOG_FILE_BACKUPS = 5


class IsoFormatter(logging.Formatter):
    """``%(asctime)s`` as local ISO 8601 with milliseconds and the UTC offset
    (``2026-12-24T10:00:00.123+00:00``): unambiguous across time zones and daylight saving."""

    def formatTime(self, record: logging.LogRecord, datefmt: str | None = None) -> str:  # noqa: N802 (logging's name)
        moment = datetime.datetime.fromtimestamp(record.created).astimezone()
        return moment.isoformat(timespec="milliseconds")


def log_format(debug: bool) -> str:
    return "%(asctime)s %(name)s %(levelname)s %(message)s" if debug else "%(asctime)s kuatro: %(message)s"


def setup_logging(
    *, debug: bool = False, log_file: Path | None = None, stream: TextIO | None = None
) -> Callable[[], None]:
    """Configure the run's log: stderr (or ``stream``) through the root logger, unless it is
    configured already, and ``log_file`` rotated at ``LOG_FILE_BYTES`` with ``LOG_FILE_BACKUPS``
    older files. Returns the call that closes the file (a no-op without one). Raises ``OSError``
    when the file cannot be opened (the caller turns it into one line)."""
    formatter = IsoFormatter(log_format(debug))
    console = logging.StreamHandler(stream or sys.stderr)
    console.setFormatter(formatter)
    logging.basicConfig(level=logging.DEBUG if debug else logging.INFO, handlers=[console])
    if log_file is None:
        return lambda: None
    log_file.parent.mkdir(parents=True, exist_ok=True)
    handler = logging.handlers.RotatingFileHandler(
        log_file, maxBytes=LOG_FILE_BYTES, backupCount=LOG_FILE_BACKUPS, encoding="utf-8"
    )
    handler.setFormatter(formatter)
    root = logging.getLogger()
    root.addHandler(handler)
    if root.level > logging.INFO or root.level == logging.NOTSET:
        root.setLevel(logging.DEBUG if debug else logging.INFO)

    def close() -> None:
        root.removeHandler(handler)
        handler.close()

    return close


@contextlib.contextmanager
def quiet_stderr() -> Iterator[None]:
    """Silence file descriptor 2 while a C library probes (FluidSynth's drivers, rtmidi's MIDI
    APIs): ALSA's and JACK's print their failures straight to it ("Cannot connect to server
    socket"), which would tear the stage display for an answer that is simply "not here"."""
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
