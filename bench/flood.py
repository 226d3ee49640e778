"""Output rate of the fusion server with and without a junk flood (issue 18, SPEC §9: junk never
makes the server send more). Prints figures; asserts nothing.

    python bench/flood.py                 # 10 s each, 2 000 junk datagrams a second
    python bench/flood.py --seconds 5 --rate 4000

The server (``FusionServer``, in a thread of this process) sends the scene to one view (a
socket here that counts datagrams); one sensor sends a skeleton bundle at 30 fps. The flood is
random bytes and skeletons under the sensor's client id from another port, half each. The
figure is the view's messages a second with the flood against without it, in the same run.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from kuatro.fusion.core import FusionCore  # noqa: E402
from kuatro.server.server import FusionServer  # noqa: E402
from kuatro.testing.frames import standing_at  # noqa: E402
from kuatro.wire.osc import encode_bundle, encode_message  # noqa: E402
from kuatro.wire.protocol import client_joint_message  # noqa: E402


def measure(seconds: float, rate: float) -> tuple[float, float, int]:
    """(view messages a second, sensor frames a second, junk sent) for one run."""
    view = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    view.bind(("127.0.0.1", 0))
    view.settimeout(0.2)
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), views=[view.getsockname()])
    serving = threading.Thread(target=srv.serve, daemon=True)
    serving.start()
    stop = threading.Event()
    received = [0]

    def count() -> None:
        while not stop.is_set():
            try:
                view.recv(65536)
                received[0] += 1
            except TimeoutError:
                pass

    counter = threading.Thread(target=count, daemon=True)
    counter.start()
    sensor, junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sensor.sendto(encode_message("/registerDevice", ["k1", "kinect2"]), srv.address)
    message = encode_message(*client_joint_message("k1", 0, standing_at(0.0, 2.0), np.ones(25)))
    forged_msg = client_joint_message("k1", 3, standing_at(1.5, 2.0), np.ones(25))
    forged = encode_bundle(None, [encode_message(forged_msg[0], list(forged_msg[1]))])
    sent_junk = [0]

    def flood() -> None:
        per_tick = max(1, int(rate / 100))
        while not stop.is_set():
            for k in range(per_tick):
                junk.sendto(forged if k % 2 else os.urandom(40), srv.address)
            sent_junk[0] += per_tick
            time.sleep(0.01)

    if rate > 0:
        threading.Thread(target=flood, daemon=True).start()
    time.sleep(0.5)  # warm: the first frames
    frames = 0
    start = time.monotonic()
    for k in range(int(seconds * 30) + 15):
        sensor.sendto(encode_bundle(time.time(), [message]), srv.address)
        if k == 15:
            received[0], frames, t0 = 0, 0, time.monotonic()
        frames += 1
        time.sleep(max(0.0, start + (k + 1) / 30 - time.monotonic()))
    elapsed = time.monotonic() - t0
    got = received[0]
    stop.set()
    srv.stop()
    serving.join(2.0)
    srv.close()
    for s in (view, sensor, junk):
        s.close()
    return got / elapsed, frames / elapsed, sent_junk[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=2000.0, help="junk datagrams per second")
    args = parser.parse_args()
    quiet, quiet_in, _ = measure(args.seconds, 0.0)
    flooded, flooded_in, junk = measure(args.seconds, args.rate)
    print(f"sensor frames/s: {quiet_in:.2f} quiet, {flooded_in:.2f} flooded")
    print(f"view messages/s: {quiet:.2f} quiet, {flooded:.2f} under {junk / args.seconds:.0f} junk datagrams/s")
    print(f"ratio flooded/quiet: {flooded / quiet:.4f} (SPEC §9: within 2 %: {abs(flooded / quiet - 1) <= 0.02})")


if __name__ == "__main__":
    main()
