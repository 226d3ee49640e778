"""The events of a performance as JSON Lines (SPEC.md §5 ``--events``).

One object per line, ``t`` first (performance seconds, virtual under ``--fast``), then
``event``: ``start``, ``section``, ``trigger``, ``transition``, ``note``, ``enter``, ``leave``,
``return`` (the people, ``kuatro.piece.people``), ``outage`` (no input, or a client silent:
``from``, ``to``, ``seconds``, ``client``, ``to_end``; ``kuatro.piece.outages``), ``end``
(``reason``, and ``why`` in words when more is known: which source ended, which signal, which
error). Numbers are
rounded (times to a microsecond, metres to a tenth of a millimetre) so that the file is the
same for the same seed on any machine.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from kuatro.errors import ConfigError
from kuatro.support.atomic import AtomicFile

log = logging.getLogger(__name__)
SYNC_INTERVAL_S = 1.0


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
    """Writes events to a file, one line each.

    Written under a temporary name beside ``path`` and renamed over it by ``close`` (an
    existing events file stays whole until the new one is complete); flushed at section
    boundaries and fsynced at most once a second, so that after a crash the partial file holds
    the performance up to then. ``abort`` leaves ``path`` alone and keeps the partial file.

    A write that fails during the show (a full disk, a lost network share) never stops it
    (issue 18): it is logged once, the partial file is kept as it is, ``failed`` says why, and
    later events are not written.
    """

    def __init__(self, path: str | Path, *, monotonic: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        try:
            self._atomic: AtomicFile | None = AtomicFile(self.path)
        except OSError as e:
            raise ConfigError(f"--events {path}: cannot write: {e.strerror or e}") from e
        self.replaces = self._atomic.replaces
        self.count = 0
        self.failed: str | None = None
        self.kept: Path | None = None
        self._monotonic = monotonic
        self._synced_at = monotonic()

    def __call__(self, t: float, event: str, fields: dict[str, Any]) -> None:
        if self._atomic is None:
            return
        try:
            self._atomic.file.write((event_line(t, event, **fields) + "\n").encode("utf-8"))
            self.count += 1
            if event in ("section", "end"):
                self._atomic.file.flush()
            if self._monotonic() - self._synced_at >= SYNC_INTERVAL_S:
                self._atomic.sync()
                self._synced_at = self._monotonic()
        except OSError as e:
            self._give_up(e, t)

    def _give_up(self, error: OSError, t: float) -> None:
        atomic, self._atomic = self._atomic, None
        assert atomic is not None
        self.failed = error.strerror or str(error)
        self.kept = atomic.abort(keep=True)
        log.error(
            "--events %s: cannot write at t=%.1f s (%s); the show goes on without it, %d events kept in %s",
            self.path,
            t,
            self.failed,
            self.count,
            self.kept,
        )

    def close(self) -> None:
        """Finish the file and rename it into place."""
        if self._atomic is not None:
            atomic, self._atomic = self._atomic, None
            try:
                atomic.commit()
            except OSError as e:
                kept = atomic.abort(keep=True)
                raise ConfigError(
                    f"--events {self.path}: cannot write: {e.strerror or e} (the events are in {kept})"
                ) from e

    def abort(self) -> Path | None:
        """Leave ``path`` as it was; returns the partial file kept (None if it was empty)."""
        if self._atomic is None:
            return None
        atomic, self._atomic = self._atomic, None
        kept = atomic.abort(keep=self.count > 0)
        if kept is not None:
            log.warning("%s left as it was; this run's events are in %s", self.path, kept)
        return kept


def read_events(path: str | Path) -> list[dict[str, Any]]:
    """The events of a file written by ``EventWriter`` (for tests and analysis)."""
    with Path(path).open(encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
