"""SPEC §9 under a flood (issue 18): junk datagrams never make the server send more. A 30 fps
sensor and 2 000 junk datagrams a second on loopback (random bytes, and skeletons under the
sensor's id from another port): while the sensor sends, the server steps
once per frame that came in, flood or not (it used to step on the idle tick as well, whenever
the junk kept the loop busy as the tick came due: 29.5 → 38.3 messages a second)."""

from __future__ import annotations

import os
import socket
import threading
import time

from bodies import body_at, joints
from kuatro.fusion.core import FusionCore
from kuatro.server.server import FusionServer
from kuatro.wire.osc import encode_bundle, encode_message


class _Steps(FusionServer):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.steps: list[float] = []

    def step(self):
        frame = super().step()
        self.steps.append(self.clock.now())
        return frame


def _run(flood_per_s: int, seconds: float = 3.0) -> tuple[int, int]:
    """(frames sent by the sensor, steps of the server from its first frame to its last)."""
    srv = _Steps(FusionCore(), ("127.0.0.1", 0))
    thread = threading.Thread(target=srv.serve, daemon=True)
    thread.start()
    sensor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stop = threading.Event()

    fa, fargs = joints("k1", 3, body_at(1.5, 2.0))
    forged = encode_bundle(None, [encode_message(fa, list(fargs))])  # data under the real client's id

    def flood() -> None:
        per_tick = max(1, flood_per_s // 100)
        while not stop.is_set():
            for k in range(per_tick):
                junk.sendto(forged if k % 2 else os.urandom(40), srv.address)
            time.sleep(0.01)

    flooder = threading.Thread(target=flood, daemon=True)
    try:
        sensor.sendto(encode_message("/registerDevice", ["k1", "kinect2"]), srv.address)
        time.sleep(0.1)
        if flood_per_s:
            flooder.start()
            time.sleep(0.2)
        address, args = joints("k1", 0, body_at(0.0, 2.0))
        message = encode_message(address, list(args))
        n = int(seconds * 30)
        start = time.monotonic()
        first = srv.clock.now()
        for k in range(n):
            sensor.sendto(encode_bundle(time.time(), [message]), srv.address)
            time.sleep(max(0.0, start + (k + 1) / 30 - time.monotonic()))
        last = srv.clock.now()
    finally:
        stop.set()
        srv.stop()
        thread.join(2.0)
        srv.close()
        sensor.close()
        junk.close()
    return n, sum(first <= t <= last for t in srv.steps)


def test_junk_never_makes_the_server_step_more_than_the_sensor_sends():
    quiet_in, quiet_out = _run(0)
    flood_in, flood_out = _run(2000)
    assert quiet_out <= quiet_in + 2
    assert flood_out <= flood_in * 1.02 + 2, (flood_in, flood_out, quiet_out)
    assert flood_out >= flood_in * 0.98 - 2  # and the flood takes nothing away
