"""Network addresses as the command line and the config give them (``HOST:PORT``)."""

from __future__ import annotations

import socket

from kuatro.errors import ConfigError

Address = tuple[str, int]


def parse_address(
    text: str, *, default_host: str = "127.0.0.1", what: str = "address", resolve: bool = True
) -> Address:
    """``"HOST:PORT"`` or ``":PORT"`` or ``"PORT"`` → ``(host, port)``; raises ``ConfigError``
    for a malformed address and, with ``resolve`` (the default), for a host name that does not
    resolve (``cannot resolve host 'nosuchhost.invalid'``), so that a view finds out while it is
    configured, before the show. The name is kept (not replaced by its address)."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "", text
    host = host.strip("[]") or default_host
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"{what} {text!r}: expected HOST:PORT") from None
    if not 0 <= port < 65536:
        raise ConfigError(f"{what} {text!r}: port out of range")
    if resolve:
        try:
            socket.getaddrinfo(host, port, 0, socket.SOCK_DGRAM)
        except (socket.gaierror, UnicodeError) as e:
            reason = getattr(e, "strerror", None) or str(e)
            raise ConfigError(f"{what} {text}: cannot resolve host {host!r}: {reason}") from None
    return host, port


__all__ = ["Address", "parse_address"]
