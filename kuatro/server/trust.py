"""Trust on the network (SPEC.md §9): who may register, and server ids that never repeat.

An installation runs unattended for weeks on a venue's network (issue 11). The server gates
every datagram before the fusion core sees it:

- ``Gate``: with an installation key, ``/registerDevice`` and ``/registerView`` must carry it as
  their last argument, and everything else is accepted only from a sender (a host) that has
  registered with it. Hosts are compared as IP addresses, IPv4-mapped IPv6 addresses
  (``::ffff:127.0.0.1``) as the IPv4 address they carry: peers such as liblo's ``oscsend`` send
  each message from a new port.
- ``IdBlocks``: server user ids continue across restarts from a high-water mark kept beside the
  installation's calibration file (``FILE.ids``), reserved in blocks so that the file is written
  once per ``block`` new people, before any id of the block is used: after any stop, a crash or a
  power cut included, the next run starts past every id given out. Blocks are small (16), so a
  restart skips fewer than 16 ids (issue 18: 4096 made ids jump at every restart) and the file is
  written at most once per 16 new people, an atomic write of a few milliseconds. Kept beside the file, not
  taken from the clock: a clock-based base repeats ids after a run that made more people per
  second than the base advances (a flood of ghosts, then a restart), it must squeeze into OSC's
  int32, and the first run of an installation would not start at 0, as peers expect. A server
  run with no calibration file (a rehearsal, a test) starts at 0 each time.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

from kuatro.errors import BadInput
from kuatro.support.atomic import write_atomic

log = logging.getLogger(__name__)

KEYED = ("/registerDevice", "/registerView")
MAX_TRUSTED_HOSTS = 1024

MAX_ID = 2**31 - 1  # OSC int32


def ip_of(host: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    """The IP address of a host string (IPv4-mapped → IPv4), or None for a name."""
    try:
        ip = ipaddress.ip_address(host.split("%", 1)[0])
    except ValueError:
        return None
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        return ip.ipv4_mapped
    return ip


def is_loopback(host: str) -> bool:
    """Whether a listen host only reaches this machine (``localhost`` counts)."""
    if host == "localhost":
        return True
    ip = ip_of(host)
    return ip is not None and ip.is_loopback


class Gate:
    """The installation key check (SPEC.md §9). ``check`` returns the message's arguments
    without the key, or raises ``BadInput`` (counted by the caller)."""

    def __init__(self, key: str | None = None, *, clock: Callable[[], float] = time.monotonic) -> None:
        if key is not None and not key:
            raise ValueError("the installation key is empty")
        self.key = key
        self._clock = clock
        self.trusted: OrderedDict[str, float] = OrderedDict()  # host → when it last registered

    def check(self, address: str, args: tuple[Any, ...], host: str) -> tuple[tuple[Any, ...], bool]:
        """``(args without the key, keyed)``: ``keyed`` is True for a registration that carried
        the key (it may take over a client id registered from elsewhere)."""
        if self.key is None:
            return args, False
        if address in KEYED:
            given = args[-1] if args else None
            if not isinstance(given, str) or not hmac.compare_digest(
                given.encode("utf-8", "replace"), self.key.encode()
            ):
                raise BadInput("bad-key", f"{address} without the installation key")
            self.trusted[host] = self._clock()
            self.trusted.move_to_end(host)
            while len(self.trusted) > MAX_TRUSTED_HOSTS:
                self.trusted.popitem(last=False)
            return args[:-1], True
        if address == "/unregisterView" and len(args) == 3 and isinstance(args[-1], str):
            if not hmac.compare_digest(args[-1].encode("utf-8", "replace"), self.key.encode()):
                raise BadInput("bad-key", f"{address} with a wrong installation key")
            return args[:-1], True  # the key may come along, as on /registerView
        if host not in self.trusted:
            raise BadInput(
                "untrusted-sender", f"{address} from a host that has not registered with the installation key"
            )
        return args, False

    def trusts(self, host: str) -> bool:
        """Whether data from ``host`` may pass (always, with no key)."""
        return self.key is None or host in self.trusted


class IdBlocks:
    """Server user ids that never repeat across restarts of one installation (module doc).

    ``first()`` is where a run starts; ``reserve(next_id)`` is called whenever ``next_id``
    reaches the reserved limit and returns the new limit (written to ``path`` first)."""

    def __init__(self, path: str | Path | None = None, *, block: int = 16) -> None:
        self.path = Path(path) if path is not None else None
        self.block = block
        self.limit = 0

    def _stored(self) -> int:
        if self.path is None:
            return 0
        try:
            text = self.path.read_text(encoding="utf-8").strip()
            return max(0, int(text.partition(":")[2] or text))
        except (OSError, ValueError):
            return 0

    def first(self) -> int:
        """Where this run's ids start; nothing is reserved until the first one is used."""
        return self._stored()

    def reserve(self, next_id: int) -> int:
        self.limit = min(MAX_ID, next_id + self.block)
        if self.path is not None:
            try:
                write_atomic(self.path, f"next_id: {self.limit}\n")
            except OSError as e:  # ids still come from the clock; say so once
                log.warning("cannot keep server ids in %s (%s): ids start from the clock", self.path, e.strerror or e)
                self.path = None
        return self.limit


__all__ = [
    "Gate",
    "IdBlocks",
    "is_loopback",
]
