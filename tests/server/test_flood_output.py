"""SPEC §9 under a flood (issue 18), with the server as the command a builder runs: ``kuatro
server`` as a process on loopback, a 30 fps sensor, a view, and 2 000 junk datagrams a second
(random bytes, and skeletons under the sensor's id from another port). While the sensor sends,
the view gets one frame per frame that came in, flood or not (the server used to step on the
idle tick as well whenever the junk kept its loop busy as the tick came due: 29.5 → 38.3
messages a second), and the flood takes none away."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from bodies import body_at, joints
from conftest import UdpListener, free_udp_port
from kuatro.wire.osc import encode_bundle, encode_message

pytestmark = pytest.mark.slow

FPS = 30.0


class Counter(UdpListener):
    """The view: the arrival (monotonic) of every skeleton the server sends it."""

    def __init__(self, port: int) -> None:
        self.arrivals: list[float] = []
        super().__init__(port, buffer=1 << 20)

    def received(self, data: bytes, now: float) -> None:
        if data.startswith(b"/jointCoordinates\x00"):
            self.arrivals.append(now)

    def between(self, t0: float, t1: float) -> int:
        return sum(t0 <= t <= t1 for t in list(self.arrivals))


def _stream(server: tuple[str, int], view: Counter, flood_per_s: int, seconds: float = 3.0) -> list[tuple[int, int]]:
    """One sensor streaming a person throughout: ``seconds`` quiet, then ``seconds`` under the
    flood (started half a second before). One stream, one person: a person lost and seen again
    between two runs would be held back while the identity settles whether she came back,
    which is not the flood's doing. Returns (frames sent, skeletons the view got meanwhile)
    for each window."""
    sensor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stop = threading.Event()
    fa, fargs = joints("k1", 3, body_at(1.5, 2.0))
    forged = encode_bundle(None, [encode_message(fa, list(fargs))])  # data under the real client's id

    def flood() -> None:
        per_tick = max(1, flood_per_s // 100)
        while not stop.is_set():
            for k in range(per_tick):
                junk.sendto(forged if k % 2 else os.urandom(40), server)
            time.sleep(0.01)

    flooder = threading.Thread(target=flood, daemon=True)
    address, args = joints("k1", 0, body_at(0.0, 2.0))
    message = encode_message(address, list(args))
    n = int(seconds * FPS)
    warm, gap = int(FPS), int(FPS / 2)  # a second for the person to be seen; the flood's lead
    # frame k → window: quiet [warm, warm + n), flood [warm + n + gap, warm + 2n + gap)
    windows = [(warm, warm + n), (warm + n + gap, warm + 2 * n + gap)]
    sent_at: dict[int, float] = {}
    try:
        sensor.sendto(encode_message("/registerDevice", ["k1", "kinect2"]), server)
        time.sleep(0.2)
        start = time.monotonic()
        for k in range(windows[1][1]):
            if k == warm + n and flood_per_s:
                flooder.start()
            sensor.sendto(encode_bundle(time.time(), [message]), server)
            sent_at[k] = time.monotonic()
            time.sleep(max(0.0, start + (k + 1) / FPS - time.monotonic()))
        time.sleep(0.1)  # the last frame's output on its way
    finally:
        stop.set()
        if flooder.is_alive():
            flooder.join(2.0)
        sensor.close()
        junk.close()
    # Each window's frames, and the output from its first frame to its last (plus the time the
    # server takes to step and send one: well under half a frame).
    return [(b - a, view.between(sent_at[a], sent_at[b - 1] + 0.5 / FPS)) for a, b in windows]


def test_junk_never_makes_the_server_command_send_more_than_the_sensor_sends(tmp_path: Path):
    port, view_port = free_udp_port(), free_udp_port()
    view = Counter(view_port)
    log = tmp_path / "server.log"
    with open(log, "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "kuatro", "server", "--listen", f"127.0.0.1:{port}"]
            + ["--view", f"127.0.0.1:{view_port}"],
            stderr=err,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    try:
        deadline = time.monotonic() + 120
        while "listening on" not in log.read_text():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        (quiet_in, quiet_out), (flood_in, flood_out) = _stream(("127.0.0.1", port), view, 2000)
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
        view.close()
    assert proc.returncode == 0, log.read_text()
    assert "bad input from" in log.read_text()  # the junk reached it, and was counted
    assert quiet_out <= quiet_in + 2
    assert flood_out <= flood_in * 1.02 + 2, (flood_in, flood_out, quiet_out)
    assert flood_out >= flood_in * 0.98 - 2, (flood_in, flood_out, quiet_out)  # and the flood takes nothing away
