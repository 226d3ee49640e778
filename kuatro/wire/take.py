"""Takes: recordings of what clients send (SPEC.md §3).

A take is UTF-8 JSON Lines, optionally gzip-compressed: a header object, then one Client→Server
message per line, ``{"t": SECONDS, "address": ..., "args": [...]}``, in non-decreasing ``t``.

Reading streams: ``read_take`` checks the header at once, and iterating a ``Take`` reads, checks
and yields one ``TakeLine`` at a time, so an hour-long take is never held in memory. Writing
flushes and fsyncs at most once a second, so a crash loses at most the last second; the reader
accepts such a file (a cut-short last line or gzip stream) with a warning.
"""

from __future__ import annotations

import gzip
import json
import logging
import math
import os
import time
import zlib
from collections.abc import Callable, Generator, Iterator, Mapping, Sequence
from contextlib import closing
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from kuatro.errors import BadInput, TakeError
from kuatro.support.atomic import AtomicFile
from kuatro.wire.protocol import ViewRegistration, parse_client_message

log = logging.getLogger(__name__)

TAKE_FORMAT = "kuatro-take"
TAKE_VERSION = 1
GZIP_MAGIC = b"\x1f\x8b"
FLUSH_INTERVAL_S = 1.0
GZIP_LEVEL = 6
_CHUNK = 1 << 16
MAX_LINE_BYTES = 1 << 20  # a full skeleton is about 1.5 kB; a megabyte is not a take line


@dataclass(frozen=True, slots=True)
class TakeLine:
    """One message of a take: capture time ``t`` (seconds from the take's start), the OSC
    ``address`` and ``args`` exactly as SPEC.md §2 types them (``args[0]`` is the client_id)."""

    t: float
    address: str
    args: tuple[Any, ...]

    @property
    def client_id(self) -> str:
        return str(self.args[0])


@dataclass(frozen=True, slots=True)
class TakeSummary:
    """What a full pass over a take found."""

    lines: int
    client_ids: tuple[str, ...]  # in order of first appearance
    duration_s: float  # the last line's t
    truncated: bool  # the file ends in the middle of a line or of its gzip stream


# ------------------------------------------------------------------------------- raw lines


@dataclass
class ReadStatus:
    """Filled in while ``raw_lines`` reads: whether the file ended early."""

    truncated: bool = False


def _chunks(f: IO[bytes], gz: bool, where: str, status: ReadStatus) -> Iterator[bytes]:
    """Decompressed chunks. A gzip stream that ends early (a crash before close) sets
    ``status.truncated``; anything after its last sync flush is lost, the rest is yielded."""
    if not gz:
        while chunk := f.read(_CHUNK):
            yield chunk
        return
    stream = gzip.GzipFile(fileobj=f, mode="rb")
    while True:
        try:
            chunk = stream.read1(_CHUNK)
        except EOFError:
            status.truncated = True
            return
        except (gzip.BadGzipFile, zlib.error, OSError) as e:
            raise TakeError(f"{where}: corrupt gzip data: {e}") from e
        if not chunk:
            return
        yield chunk


def raw_lines(
    path: str | os.PathLike[str], status: ReadStatus | None = None
) -> Generator[tuple[int, bytes, bool], None, None]:
    """``(line_number, bytes, complete)`` for each line of a plain or gzip file; ``complete``
    is False only for a last line without its newline. Raises ``TakeError`` for I/O errors."""
    where = str(path)
    status = status if status is not None else ReadStatus()
    try:
        with open(path, "rb") as f:
            gz = f.read(2) == GZIP_MAGIC
            f.seek(0)
            number = 0
            pending: list[bytes] = []  # the start of a line that the next chunk continues
            pending_len = 0
            for chunk in _chunks(f, gz, where, status):
                pieces = chunk.split(b"\n")
                if len(pieces) > 1:
                    pieces[0] = b"".join(pending) + pieces[0]
                    pending, pending_len = [], 0
                    for piece in pieces[:-1]:
                        number += 1
                        yield number, piece, True
                pending.append(pieces[-1])
                pending_len += len(pieces[-1])
                if pending_len > MAX_LINE_BYTES:
                    raise TakeError(f"{where}:{number + 1}: line longer than {MAX_LINE_BYTES} bytes: not a take")
            if pending_len:
                yield number + 1, b"".join(pending), False
    except OSError as e:
        raise TakeError(f"{where}: cannot read: {e.strerror or e}") from e
    if status.truncated and gz:
        log.warning("%s: the gzip stream ends early (an interrupted recording?); read what was flushed", where)


# -------------------------------------------------------------------------------- checking


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number in a take")


def _json(text: bytes, where: str) -> Any:
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except UnicodeDecodeError as e:
        raise TakeError(f"{where}: not UTF-8 text") from e
    except (ValueError, RecursionError) as e:  # JSONDecodeError is a ValueError
        raise TakeError(f"{where}: not valid JSON ({e})") from e


def check_header(header: Any, where: str) -> dict[str, Any]:
    """The header object, checked: ``format`` is ``kuatro-take`` and ``version`` is 1."""
    if not isinstance(header, dict):
        raise TakeError(
            f'{where}: the first line must be the take header, a JSON object with "format": "{TAKE_FORMAT}"'
        )
    if header.get("format") != TAKE_FORMAT:
        raise TakeError(f'{where}: not a take (header "format" is {header.get("format")!r}, expected {TAKE_FORMAT!r})')
    version = header.get("version")
    if version != TAKE_VERSION or isinstance(version, bool):
        raise TakeError(f"{where}: unsupported take version {version!r} (this Kuatro reads version {TAKE_VERSION})")
    return header


# Positions of float arguments, by address: a take written by hand (or by JSON tools) may hold
# 1 where OSC wants 1.0, and a replayed message must carry SPEC.md §2's type tags.
_FLOAT_SLICES: dict[str, tuple[slice, ...]] = {
    "/jointCoordinates": (slice(3, None, 5), slice(4, None, 5), slice(5, None, 5), slice(6, None, 5)),
    "/newUser": (slice(2, 5),),
}


def typed_args(address: str, args: Sequence[Any], digits: int | None = None) -> tuple[Any, ...]:
    """``args`` with every number that SPEC.md §2 types ``f`` as a Python float, rounded to
    ``digits`` decimals when given (OSC floats are 32-bit: their 17-digit doubles are noise)."""
    slices = _FLOAT_SLICES.get(address)
    if slices is None:
        return tuple(args)
    out = list(args)
    for s in slices:
        out[s] = map(float, out[s]) if digits is None else map(partial(round, ndigits=digits), map(float, out[s]))
    return tuple(out)


def check_line(obj: Any, where: str, previous_t: float = -math.inf) -> TakeLine:
    """One take line (a decoded JSON value), checked: ``t`` finite, ≥ 0 and not before
    ``previous_t``; ``address`` and ``args`` a Client→Server message of SPEC.md §2."""
    if not isinstance(obj, dict):
        raise TakeError(f'{where}: expected an object {{"t", "address", "args"}}, got {type(obj).__name__}')
    missing = [key for key in ("t", "address", "args") if key not in obj]
    if missing:
        raise TakeError(f"{where}: missing {', '.join(map(repr, missing))}")
    t, address, args = obj["t"], obj["address"], obj["args"]
    if not isinstance(t, (int, float)) or isinstance(t, bool):
        raise TakeError(f'{where}: "t" must be a number of seconds, got {t!r}')
    try:
        t = float(t)
    except OverflowError:
        t = math.inf
    if not math.isfinite(t) or t < 0:
        raise TakeError(f'{where}: "t" must be a finite number of seconds ≥ 0, got {obj["t"]!r}')
    if t < previous_t:
        raise TakeError(f'{where}: "t" goes backwards ({t} after {previous_t}); lines must be in time order')
    if not isinstance(address, str):
        raise TakeError(f'{where}: "address" must be a string, got {address!r}')
    if not isinstance(args, list):
        raise TakeError(f'{where}: "args" must be a list, got {type(args).__name__}')
    try:
        record = parse_client_message(address, tuple(args))
    except BadInput as e:
        raise TakeError(f"{where}: {e.detail}") from e
    except OverflowError as e:  # an integer too large for a float among the numbers
        raise TakeError(f"{where}: {address}: a number is too large") from e
    if isinstance(record, ViewRegistration):
        raise TakeError(f"{where}: {address} is a View→Server message; a take holds Client→Server messages")
    return TakeLine(t, address, typed_args(address, args))


# ---------------------------------------------------------------------------------- reading


class Take:
    """A take on disk. Iterate it (as many times as wanted) for its ``TakeLine``s, checked as
    they are read; a bad line raises ``TakeError`` naming ``file:line`` and what is wrong."""

    def __init__(self, path: Path, header: dict[str, Any]) -> None:
        self.path = path
        self.header = header
        self._summary: TakeSummary | None = None

    def __repr__(self) -> str:
        return f"Take({str(self.path)!r})"

    def __iter__(self) -> Iterator[TakeLine]:
        return self.lines()

    def lines(self, status: ReadStatus | None = None) -> Generator[TakeLine, None, None]:
        """Stream the lines after the header. A cut-short last line (the recording was
        interrupted) is skipped with a warning; ``status.truncated`` tells afterwards."""
        previous_t = -math.inf
        for number, raw, complete in raw_lines(self.path, status):
            where = f"{self.path}:{number}"
            if number == 1:
                continue  # the header, checked by read_take
            if not raw.strip():
                continue  # a blank line (an editor's trailing newline) carries nothing
            try:
                line = check_line(_json(raw, where), where, previous_t)
            except TakeError:
                if complete:
                    raise
                log.warning("%s: the last line is cut short (an interrupted recording?); ignoring it", where)
                if status is not None:
                    status.truncated = True
                return
            previous_t = line.t
            yield line

    def scan(self) -> TakeSummary:
        """Read and check the whole take once (streaming); the result is cached."""
        if self._summary is None:
            count = 0
            clients: dict[str, None] = {}
            last_t = 0.0
            status = ReadStatus()
            for line in self.lines(status):
                count += 1
                clients.setdefault(line.client_id)
                last_t = line.t
            self._summary = TakeSummary(count, tuple(clients), last_t, status.truncated)
        return self._summary

    @property
    def client_ids(self) -> tuple[str, ...]:
        """The sensors in the take, in order of first appearance (reads the whole take once)."""
        return self.scan().client_ids

    @property
    def duration_s(self) -> float:
        """The last line's ``t`` (reads the whole take once)."""
        return self.scan().duration_s


def read_take(path: str | os.PathLike[str]) -> Take:
    """Open a take (plain or gzip, told apart by content) and check its header. The lines are
    read, and checked, when the ``Take`` is iterated. Raises ``TakeError``."""
    path = Path(path)
    with closing(raw_lines(path)) as lines:
        for number, raw, _complete in lines:
            if not raw.strip():
                raise TakeError(f"{path}:{number}: expected the take header, found a blank line")
            if raw.lstrip()[:1] == b"[":
                raise TakeError(
                    f"{path}:1: not a take: it starts with a list, like Kinect v2 JSON body frames (those play with "
                    "--sensor replay:PATH)"
                )
            return Take(path, check_header(_json(raw, f"{path}:1"), f"{path}:1"))
    raise TakeError(
        f'{path}: empty file, expected a take header {{"format": "{TAKE_FORMAT}", "version": {TAKE_VERSION}}}'
    )


# ---------------------------------------------------------------------------------- writing


class TakeWriter:
    """Write a take: the header at once, then one line per ``write``.

    The take is written under a temporary name beside ``path`` (``NAME.XXXXXX.partial``) and
    renamed over ``path`` by ``close``: an existing take is never destroyed by a recording that
    fails or is interrupted (issue 11). ``replaces`` tells whether one existed. Leaving a
    ``with`` block by an exception keeps the partial file (when it holds any message) and
    leaves ``path`` alone; a crash leaves both, and the partial file reads as a take.

    Data reaches the disk (flush + fsync) at most ``flush_interval_s`` after it was written,
    provided ``write`` or ``maybe_flush`` is called now and then, and on ``close``. A ``.gz``
    path is gzip-compressed with sync flushes, so the file stays readable up to the last flush
    even if the process dies before ``close``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        header: Mapping[str, Any] | None = None,
        *,
        check: bool = True,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        """:param check: check each message against SPEC.md §2 (callers that already parsed
        the message pass False). :param monotonic: the time source for flushing, injectable."""
        self.path = Path(path)
        self.check = check
        self.flush_interval_s = flush_interval_s
        self._monotonic = monotonic
        self.count = 0
        self.last_t = 0.0
        self._flushed_at = monotonic()
        full_header = {"format": TAKE_FORMAT, "version": TAKE_VERSION, **dict(header or {})}
        check_header(full_header, f"{self.path}: header")
        try:
            self._file = AtomicFile(self.path)
        except OSError as e:
            raise TakeError(f"{self.path}: cannot write: {e.strerror or e}") from e
        self._raw: IO[bytes] = self._file.file
        self.replaces = self._file.replaces
        self.temp_path = self._file.temp_path
        # Level 6 (gzip's own default) compresses about 6x faster than Python's 9 for 8% more bytes.
        gz = self.path.suffix == ".gz"
        self._gz = gzip.GzipFile(fileobj=self._raw, mode="wb", filename="", compresslevel=GZIP_LEVEL) if gz else None
        self._out: IO[bytes] = self._gz if self._gz is not None else self._raw  # type: ignore[assignment]
        self._closed = False
        self._write_bytes(_dumps(full_header))
        self.flush()

    def write(self, t: float, address: str, args: Sequence[Any]) -> None:
        """Append one message at take time ``t`` (seconds, not before the previous line)."""
        if self._closed:
            raise ValueError("write to a closed TakeWriter")
        where = f"{self.path}:{self.count + 2}"
        if not math.isfinite(t) or t < 0:
            raise TakeError(f"{where}: t must be finite and ≥ 0, got {t!r}")
        if t < self.last_t:
            raise TakeError(f"{where}: t goes backwards ({t} after {self.last_t})")
        if self.check:
            check_line({"t": t, "address": address, "args": list(args)}, where)
        try:
            line = _dumps({"t": round(t, 6), "address": address, "args": list(args)})
        except (TypeError, ValueError) as e:
            raise TakeError(f"{where}: cannot write {address} {list(args)!r}: {e}") from e
        self._write_bytes(line)
        self.count += 1
        self.last_t = t
        self.maybe_flush()

    def write_line(self, line: TakeLine) -> None:
        self.write(line.t, line.address, line.args)

    def maybe_flush(self) -> None:
        """Flush if the last flush is ``flush_interval_s`` old; cheap to call often."""
        if self._monotonic() - self._flushed_at >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Everything written so far to the disk (gzip: a sync flush, readable from here)."""
        if self._gz is not None:
            self._gz.flush(zlib.Z_SYNC_FLUSH)
        self._file.sync()
        self._flushed_at = self._monotonic()

    def close(self) -> None:
        """Finish the take and rename it into place (over an existing take, if any)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._gz is not None:
                self._gz.close()  # writes the gzip trailer
        except BaseException:
            self._file.abort(keep=self.count > 0)
            raise
        try:
            self._file.commit()
        except OSError as e:
            self._file.abort(keep=self.count > 0)
            raise TakeError(f"{self.path}: cannot write: {e.strerror or e}") from e

    def abort(self) -> Path | None:
        """Stop without touching ``path``; returns the partial file kept (None when it held no
        message and was removed)."""
        if self._closed:
            return None
        self._closed = True
        try:
            if self._gz is not None:
                self._gz.close()
        except OSError:
            pass
        kept = self._file.abort(keep=self.count > 0)
        if kept is not None:
            log.warning("%s left as it was; what was recorded is in %s", self.path, kept)
        return kept

    def __enter__(self) -> TakeWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _write_bytes(self, data: bytes) -> None:
        try:
            self._out.write(data)
        except OSError as e:
            raise TakeError(f"{self.path}: cannot write: {e.strerror or e}") from e


def _dumps(obj: Any) -> bytes:
    return (json.dumps(obj, ensure_ascii=False, allow_nan=False, separators=(", ", ": ")) + "\n").encode("utf-8")
