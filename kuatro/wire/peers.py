"""Who is at the other end of a datagram: a sender's host, and the limits SPEC.md §9 puts on a
client. The core, the intake and the server's trust all read them; they live on the wire, below
all three."""

from __future__ import annotations

import functools
import ipaddress

MAX_CLIENT_ID = 64  # characters (SPEC.md §9)
IDLE_S = 30.0  # a registration silent this long makes room when the server is full
DEFAULT_MAX_BODIES = 6  # per sensor, unless its type says otherwise (a Kinect v2 tracks 6)


@functools.lru_cache(maxsize=4096)  # per message on the input path; senders repeat
def host_of(sender: str) -> str:
    """``"HOST:PORT"`` (or an IPv6 ``"::ffff:1.2.3.4:PORT"``) → the host, IPv4-mapped IPv6
    written as its IPv4 address."""
    host = sender.rpartition(":")[0] or sender
    return normalise_host(host)


def normalise_host(host: str) -> str:
    """``::ffff:127.0.0.1`` → ``127.0.0.1``; other addresses (and names) as they are."""
    try:
        ip = ipaddress.ip_address(host.split("%", 1)[0])
    except ValueError:
        return host
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        return str(ip.ipv4_mapped)
    return str(ip)


def short(text: str, limit: int = 24) -> str:
    """``text`` cut for a log line: a 65,000-character id is not logged whole."""
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}… ({len(text)} characters)"
