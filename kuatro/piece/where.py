"""Where in a piece script something was written, so that errors point at the score's line."""

from __future__ import annotations

import difflib
import os
import re
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

from kuatro.errors import PieceError

# What `from ... import *` gives: the names a composer uses, not this module's imports.
__all__ = ["Where", "caller", "did_you_mean"]  # in_words, script_line: for the loader and the cues

_PACKAGE_DIR = str(Path(__file__).resolve().parent) + os.sep


@dataclass(frozen=True, slots=True)
class Where:
    """A file and line of a piece script (``"<unknown>"``, 0 when not known)."""

    file: str = "<unknown>"
    line: int = 0

    def __str__(self) -> str:
        return f"{self.file}:{self.line}" if self.line else self.file

    def error(self, message: str) -> PieceError:
        """A ``PieceError`` "file:line: message" for this place."""
        return PieceError(f"{self}: {message}")


def caller() -> Where:
    """The first frame up the stack that is outside ``kuatro.piece``: the piece script's line
    (or the test's) that built the object being constructed."""
    frame = sys._getframe(1)
    while frame is not None:
        filename = frame.f_code.co_filename
        if not str(Path(filename).resolve()).startswith(_PACKAGE_DIR):
            return Where(filename, frame.f_lineno)
        frame = frame.f_back  # type: ignore[assignment]
    return Where()


def did_you_mean(word: str, choices: list[str] | tuple[str, ...]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


_NAME = re.compile(r"^name '(\w+)' is not defined")


def in_words(error: BaseException, namespace: dict[str, object] | None = None) -> str:
    """An exception in a composer's words, without Python's class name (``TypeError: ``,
    ``NameError: ``): its message, which says what went wrong (``name 'x' is not defined``,
    ``Section.__init__() missing 1 required positional argument: 'name'``), made whole where
    the bare message is not (a ``KeyError``'s is only the key; an ``assert``'s may be empty)."""
    message = str(error)
    if isinstance(error, NameError):
        match = _NAME.match(message)
        if match:  # the script's names, the composer's API among them (``import *``)
            names = sorted({n for n in namespace or {} if not n.startswith("_")} - {match.group(1)})
            return f"name {match.group(1)!r} is not defined{did_you_mean(match.group(1), names)}"
    if isinstance(error, KeyError):
        return f"no such key: {message}" if message else "a key is missing"
    if isinstance(error, AssertionError):
        return f"an assert failed: {message}" if message else "an assert failed"
    # Anything else says its own story; without a message, its kind in words is all there is.
    return message or f"{_words(type(error).__name__)} (no message)"


def _words(class_name: str) -> str:
    """``RuntimeError`` → ``runtime error``: an exception's kind said, not spelt as code."""
    return re.sub(r"(?<!^)(?=[A-Z])", " ", class_name).lower()


def script_line(error: BaseException, filename: str) -> str:
    """ "file:line" of the deepest frame of ``error``'s traceback that is in the script."""
    line = 0
    for frame in traceback.extract_tb(error.__traceback__):
        if frame.filename == filename:
            line = frame.lineno or 0
    return f"{filename}:{line}" if line else filename
