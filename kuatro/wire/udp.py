"""Sending datagrams without ever blocking the loop that sends them."""

from __future__ import annotations

import logging
import socket

from kuatro.errors import ConfigError
from kuatro.wire.address import Address

log = logging.getLogger("kuatro.wire")


def resolve(address: Address) -> tuple:
    """``address``'s first UDP ``getaddrinfo`` entry (family, type, proto, name, sockaddr).

    :raises ConfigError: the host does not resolve (one line, not a ``socket.gaierror``)."""
    try:
        return socket.getaddrinfo(address[0], address[1], 0, socket.SOCK_DGRAM)[0]
    except (socket.gaierror, UnicodeError) as e:
        reason = getattr(e, "strerror", None) or str(e)
        raise ConfigError(
            f"cannot send to {address[0]}:{address[1]}: cannot resolve host {address[0]!r}: {reason}"
        ) from None


class UdpSender:
    """Sends datagrams to one address, never blocking the caller: a full buffer or a peer that
    is not up yet loses that datagram (counted in ``dropped``, the first loss logged).

    :raises ConfigError: the host does not resolve (one line, not a ``socket.gaierror``).
    """

    def __init__(self, address: Address) -> None:
        info = resolve(address)
        self.sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.address = info[4]
        self.sent = 0
        self.dropped = 0

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.address)
            self.sent += 1
        except OSError as e:  # full buffer, or the peer is not up yet (ICMP refused)
            self.dropped += 1
            if self.dropped == 1:
                log.warning("cannot send to %s:%d: %s (counting further losses)", self.address[0], self.address[1], e)

    def close(self) -> None:
        self.sock.close()


__all__ = ["UdpSender", "resolve"]
