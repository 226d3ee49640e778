"""Output rate of the fusion server with and without a junk flood (issue 18, SPEC §9: junk never
makes the server send more). Prints figures; asserts nothing.

    python bench/flood.py                 # 10 s each, 2 000 junk datagrams a second
    python bench/flood.py --seconds 5 --rate 4000

The server is the command a builder runs (``kuatro server --view``, a process of its own); it
sends the scene to one view (a socket here that counts skeletons). One sensor streams one person
at 30 fps throughout: ``--seconds`` quiet, then ``--seconds`` under the flood (started half a
second before its window), random bytes and skeletons under the sensor's client id from another
port, half each. One stream, one person: between two separate runs the person would be lost and
seen again, and held back while the identity settles whether she came back, which is not the
flood's doing. The figure is the view's skeletons a second in the flood's window against the
quiet one's, and each against the sensor's frames a second.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from kuatro.testing.frames import standing_at  # noqa: E402
from kuatro.wire.osc import encode_bundle, encode_message  # noqa: E402
from kuatro.wire.protocol import client_joint_message  # noqa: E402

FPS = 30.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(seconds: float, rate: float) -> dict[str, float]:
    """The figures of one run (module doc)."""
    port, view_port = free_port(), free_port()
    view = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    view.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    view.bind(("127.0.0.1", view_port))
    view.settimeout(0.05)
    arrivals: list[float] = []
    stop = threading.Event()

    def count() -> None:
        while not stop.is_set():
            try:
                data = view.recv(65536)
            except TimeoutError:
                continue
            if data.startswith(b"/jointCoordinates\x00"):
                arrivals.append(time.monotonic())

    counter = threading.Thread(target=count, daemon=True)
    counter.start()
    log = Path(tempfile.mkdtemp(prefix="kuatro-flood-")) / "server.log"
    with open(log, "w") as err:
        server = subprocess.Popen(
            [sys.executable, "-m", "kuatro", "server", "--listen", f"127.0.0.1:{port}"]
            + ["--view", f"127.0.0.1:{view_port}"],
            stderr=err,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    to = ("127.0.0.1", port)
    sensor, junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    message = encode_message(*client_joint_message("k1", 0, standing_at(0.0, 2.0), np.ones(25)))
    forged_msg = client_joint_message("k1", 3, standing_at(1.5, 2.0), np.ones(25))
    forged = encode_bundle(None, [encode_message(forged_msg[0], list(forged_msg[1]))])
    sent_junk = [0]
    flooding = threading.Event()

    def flood() -> None:
        per_tick = max(1, int(rate / 100))
        while not stop.is_set():
            if flooding.is_set():
                for k in range(per_tick):
                    junk.sendto(forged if k % 2 else os.urandom(40), to)
                sent_junk[0] += per_tick
            time.sleep(0.01)

    threading.Thread(target=flood, daemon=True).start()
    try:
        while "listening on" not in log.read_text():
            if server.poll() is not None:
                raise SystemExit(f"the server ended: {log.read_text()}")
            time.sleep(0.05)
        n, warm, lead = int(seconds * FPS), int(FPS), int(FPS / 2)
        windows = [(warm, warm + n), (warm + n + lead, warm + 2 * n + lead)]
        sent_at: dict[int, float] = {}
        sensor.sendto(encode_message("/registerDevice", ["k1", "kinect2"]), to)
        time.sleep(0.2)
        start = time.monotonic()
        for k in range(windows[1][1]):
            if k == warm + n and rate > 0:
                flooding.set()
            sensor.sendto(encode_bundle(time.time(), [message]), to)
            sent_at[k] = time.monotonic()
            time.sleep(max(0.0, start + (k + 1) / FPS - time.monotonic()))
        time.sleep(0.1)
        junk_window = sent_junk[0]
    finally:
        stop.set()
        server.send_signal(signal.SIGTERM)
        server.wait(10)
        for s in (view, sensor, junk):
            s.close()
    figures: dict[str, float] = {"junk_per_s": junk_window / (seconds + lead / FPS)}
    for name, (a, b) in zip(("quiet", "flooded"), windows):
        t0, t1 = sent_at[a], sent_at[b - 1]
        got = sum(t0 <= t <= t1 + 0.5 / FPS for t in arrivals)
        span = t1 - t0 + 1 / FPS  # the window's frames, each one frame long
        figures[f"{name}_out"] = got / span
        figures[f"{name}_in"] = (b - a) / span
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=2000.0, help="junk datagrams per second")
    args = parser.parse_args()
    f = measure(args.seconds, args.rate)
    quiet, flooded = f["quiet_out"], f["flooded_out"]
    print("server: `kuatro server` as a process; one sensor, one person, one view")
    print(f"sensor frames/s: {f['quiet_in']:.2f} quiet, {f['flooded_in']:.2f} flooded")
    print(f"view skeletons/s: {quiet:.2f} quiet, {flooded:.2f} under {f['junk_per_s']:.0f} junk datagrams/s")
    print(
        f"ratio flooded/quiet: {flooded / quiet:.4f} (SPEC §9: within 2 %: {abs(flooded / quiet - 1) <= 0.02}); "
        f"view/sensor: {quiet / f['quiet_in']:.4f} quiet, {flooded / f['flooded_in']:.4f} flooded"
    )


if __name__ == "__main__":
    main()
