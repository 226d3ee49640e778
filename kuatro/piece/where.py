"""Where in a piece script something was written, so that errors point at the score's line."""

from __future__ import annotations

import difflib
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from kuatro.errors import PieceError

# What `from ... import *` gives: the names a composer uses, not this module's imports.
__all__ = ["Where", "caller", "did_you_mean"]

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
