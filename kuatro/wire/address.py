"""Network addresses as the command line and the config give them (``HOST:PORT``)."""

from __future__ import annotations

from kuatro.errors import ConfigError

Address = tuple[str, int]


def parse_address(text: str, *, default_host: str = "127.0.0.1", what: str = "address") -> Address:
    """``"HOST:PORT"`` or ``":PORT"`` or ``"PORT"`` → ``(host, port)``; raises ``ConfigError``."""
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
    return host, port


__all__ = ["Address", "parse_address"]
