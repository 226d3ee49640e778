"""A sensor client: one sensor plugin's captures → one OSC bundle per captured frame, stamped
with the capture time, sent to a server over UDP.

The client notices a server that is not there: its socket is connected to the server, so the
kernel hands back the network's "port unreachable" (ICMP) as a refused send. A refused bundle is
sent again at once, and for ``REREGISTER_AFTER_REFUSED_S`` after the latest refusal every bundle
carries ``/registerDevice``: a restarted server knows the client from its first bundle, instead
of dropping data until the next periodic registration (issue 18: up to 2 s of a restart's lost
output). Both changes are said once in the log ("unreachable; retrying", "reachable again")."""

from __future__ import annotations

import errno
import logging
import socket
from typing import Any

from kuatro.clock import Clock
from kuatro.errors import ConfigError
from kuatro.sensor import Sensor
from kuatro.wire.client import Capture
from kuatro.wire.osc import encode_bundle, encode_message
from kuatro.wire.udp import resolve

log = logging.getLogger("kuatro.client")

REGISTER_EVERY_S = 2.0  # UDP may lose the first /registerDevice; the server ignores repeats
# After a refused send (nothing listens at the server's port: it is restarting), every bundle
# registers for this long. ICMP errors from another host are rate-limited to about one a
# second, so this outlasts the gap between two of them: the first bundle the new server gets
# registers the client, whichever bundle that is.
REREGISTER_AFTER_REFUSED_S = 2.0
REACHABLE_AFTER_S = 1.0  # no refusal for this long after one: the server is back (said once)
UNREACHABLE = (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH)


class ServerLink:
    """Datagrams to the server on a connected UDP socket, never blocking the caller. ``send``
    returns False for a datagram that did not go out: a full buffer (counted in ``dropped``), or
    refused (the network says nothing listens there: counted in ``refused``, sent again once at
    once, since the refusal was for an earlier datagram and this one may reach a server that
    has just come up).

    :raises ConfigError: the host does not resolve (one line, not a ``socket.gaierror``)."""

    def __init__(self, address: tuple[str, int]) -> None:
        info = resolve(address)
        self.address = info[4]
        self.sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        try:
            self.sock.connect(self.address)
        except OSError as e:
            self.sock.close()
            raise ConfigError(f"cannot send to {address[0]}:{address[1]}: {e.strerror or e}") from None
        self.sent = 0
        self.dropped = 0
        self.refused = 0
        self._told_full = False

    def send(self, data: bytes) -> bool:
        """Send one datagram; whether it went out (``refused`` grows when it was refused)."""
        for _attempt in (0, 1):
            try:
                self.sock.send(data)
                self.sent += 1
                return True
            except OSError as e:
                if e.errno in UNREACHABLE:
                    self.refused += 1
                    continue  # the error was an earlier datagram's: try this one once more
                self.dropped += 1
                if not self._told_full:
                    self._told_full = True
                    log.warning("cannot send to %s:%d: %s (counting further losses)", *self.address[:2], e)
                return False
        return False

    def close(self) -> None:
        self.sock.close()


class SensorClient:
    """Turns one sensor's captures into bundles for a server (``send``), repeating
    ``/registerDevice`` every couple of seconds, and with every bundle while the server is
    coming back (module doc)."""

    def __init__(self, sensor: Sensor, server: tuple[str, int], key: str | None = None) -> None:
        """:param key: the installation key, sent as the last argument of ``/registerDevice``
        (SPEC.md §9)."""
        self.sensor = sensor
        self.sender = ServerLink(server)
        self.server = f"{server[0]}:{server[1]}"
        self.frames = 0
        self.key = key
        # Every client this sensor speaks for (a take may hold several) is re-registered.
        address, args = sensor.register_message()
        self._registers: dict[str, bytes] = {args[0]: encode_message(address, self._keyed(address, args))}
        self._last_register = -1e18
        self._refused_at: float | None = None  # the latest refusal (capture time), while it matters
        self._down_since: float | None = None  # the first refusal of a spell the log told

    def send(self, capture: Capture) -> None:
        elements = []
        for address, args in capture.messages:
            data = encode_message(address, self._keyed(address, args))
            if address == "/registerDevice" and args:
                self._registers[str(args[0])] = data
            elements.append(data)
        coming_back = self._refused_at is not None and capture.t - self._refused_at < REREGISTER_AFTER_REFUSED_S
        if capture.t - self._last_register >= REGISTER_EVERY_S or coming_back:
            sent = {args[0] for address, args in capture.messages if address == "/registerDevice" and args}
            elements[:0] = [data for cid, data in self._registers.items() if cid not in sent]
            self._last_register = capture.t
        if elements:
            refused = self.sender.refused
            if self.sender.send(encode_bundle(capture.timetag, elements)):
                self.frames += 1
            self._reachability(capture.t, self.sender.refused > refused)

    def _reachability(self, t: float, refused: bool) -> None:
        """The log's two lines per outage of the server, from the refusals."""
        if refused:
            self._refused_at = t
            if self._down_since is None:
                self._down_since = t
                log.warning("server %s unreachable (nothing listens there); retrying with every frame", self.server)
        elif (
            self._down_since is not None and self._refused_at is not None and t - self._refused_at >= REACHABLE_AFTER_S
        ):
            log.info("server %s reachable again after %.1f s", self.server, self._refused_at - self._down_since)
            self._down_since = None

    def _keyed(self, address: str, args: Any) -> list[Any]:
        if self.key is not None and address == "/registerDevice":
            return [*args, self.key]
        return list(args)

    def close(self) -> None:
        self.sensor.close()
        self.sender.close()


def run_client(
    sensor: Sensor, server: tuple[str, int], clock: Clock, *, duration_s: float | None = None, key: str | None = None
) -> int:
    """Send ``sensor``'s captures to ``server`` as they happen; returns the frames sent.

    Each capture becomes one bundle whose timetag is the capture time (SPEC.md §2)."""
    client = SensorClient(sensor, server, key)
    start = clock.now()
    try:
        for capture in sensor.captures(clock):
            if duration_s is not None and capture.t - start > duration_s:
                break
            clock.sleep_until(capture.t)
            client.send(capture)
    finally:
        client.close()
    return client.frames
