"""A sensor client: one sensor plugin's captures → one OSC bundle per captured frame, stamped
with the capture time, sent to a server over UDP."""

from __future__ import annotations

from typing import Any

from kuatro.clock import Clock
from kuatro.sensor import Sensor
from kuatro.wire.client import Capture
from kuatro.wire.osc import encode_bundle, encode_message
from kuatro.wire.udp import UdpSender

REGISTER_EVERY_S = 2.0  # UDP may lose the first /registerDevice; the server ignores repeats


class SensorClient:
    """Turns one sensor's captures into bundles for a server (``send``), repeating
    ``/registerDevice`` every couple of seconds."""

    def __init__(self, sensor: Sensor, server: tuple[str, int], key: str | None = None) -> None:
        """:param key: the installation key, sent as the last argument of ``/registerDevice``
        (SPEC.md §9)."""
        self.sensor = sensor
        self.sender = UdpSender(server)
        self.frames = 0
        self.key = key
        # Every client this sensor speaks for (a take may hold several) is re-registered.
        address, args = sensor.register_message()
        self._registers: dict[str, bytes] = {args[0]: encode_message(address, self._keyed(address, args))}
        self._last_register = -1e18

    def send(self, capture: Capture) -> None:
        elements = []
        for address, args in capture.messages:
            data = encode_message(address, self._keyed(address, args))
            if address == "/registerDevice" and args:
                self._registers[str(args[0])] = data
            elements.append(data)
        if capture.t - self._last_register >= REGISTER_EVERY_S:
            sent = {args[0] for address, args in capture.messages if address == "/registerDevice" and args}
            elements[:0] = [data for cid, data in self._registers.items() if cid not in sent]
            self._last_register = capture.t
        if elements:
            self.sender.send(encode_bundle(capture.timetag, elements))
            self.frames += 1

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
