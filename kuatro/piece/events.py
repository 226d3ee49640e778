"""The events of a performance as JSON Lines (SPEC.md §5 ``--events``).

One object per line, ``t`` first (performance seconds, virtual under ``--fast``), then
``event``: ``start``, ``section``, ``trigger``, ``transition``, ``note``, ``end``. Numbers are
rounded (times to a microsecond, metres to a tenth of a millimetre) so that the file is the
same for the same seed on any machine.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import IO, Any


def _clean(value: Any) -> Any:
    if isinstance(value, float):
        if not math.isfinite(value):
            return None
        return round(value, 6)
    if isinstance(value, (tuple, list)):
        return [_clean(v) for v in value]
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    return value


def event_line(t: float, event: str, **fields: Any) -> str:
    """One JSON line (without the newline)."""
    return json.dumps({"t": round(float(t), 6), "event": event, **_clean(fields)}, ensure_ascii=False)


class EventWriter:
    """Writes events to a file, one line each, flushed at section boundaries and at the end."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file: IO[str] | None = self.path.open("w", encoding="utf-8")
        except OSError as e:
            from ..errors import ConfigError

            raise ConfigError(f"--events {path}: cannot write: {e.strerror}") from e

    def __call__(self, t: float, event: str, fields: dict[str, Any]) -> None:
        if self._file is None:
            return
        self._file.write(event_line(t, event, **fields) + "\n")
        if event in ("section", "end"):
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def read_events(path: str | Path) -> list[dict[str, Any]]:
    """The events of a file written by ``EventWriter`` (for tests and analysis)."""
    with Path(path).open(encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
