"""Latency of ``kuatro perform --listen``: from the joint datagram that completes a gesture
leaving the client to the MIDI note-on leaving Kuatro, p50/p99, beside a bare relay measured in
the same run.

A client thread sends one skeleton per 1/29.7 s over loopback UDP to a real ``FusionServer``,
its left hand going above the head and back every few frames; the performance (the real
pipeline under the real clock, a one-gesture piece) plays a note on each rise through the real
``midi`` view, whose output port records when each note-on leaves. The latency of a rise is the
note-on's time minus the send time of the first datagram with the hand up.

The baseline is a bare relay in this process, fed by the same client thread: the main thread
waits on a socket as the pipeline does and stamps each rise's datagram as it takes it (the
network's and the wake-up's share). Also printed: the performance's own time per step
(gestures, scheduling, MIDI) and the frame period.

    python bench/perform_latency.py [--seconds 20] [--frame-hz 30] [--liminal]

``--liminal`` also times ``kuatro perform liminal --fast --seed 1`` (the whole piece, simulated
sensors, virtual clock): performance seconds per wall second, and the share of the wall time
that the performance itself (gestures, sections, scheduling, MIDI) takes beside the simulation
and the fusion.
"""

from __future__ import annotations

import argparse
import selectors
import socket
import sys
import threading
import time
from pathlib import Path

import mido
import numpy as np

from kuatro.clock import RealClock
from kuatro.fusion.core import FusionCore
from kuatro.piece.api import Piece, Section, above, phrase, play, when
from kuatro.piece.performance import Performance
from kuatro.plugins.views.midi import MidiView
from kuatro.server.pipeline import Pipeline
from kuatro.server.server import FusionServer
from kuatro.sim import scene_sensors
from kuatro.skeleton import JOINTS

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _relay import osc_message as encode_message  # noqa: E402  (the bench's own encoder)


class TimingPort(mido.ports.BaseOutput):
    """A MIDI output that notes when each note-on leaves."""

    def __init__(self) -> None:
        super().__init__(name="timing")
        self.note_on_times: list[float] = []

    def _send(self, msg: mido.Message) -> None:
        if msg.type == "note_on" and msg.velocity > 0:
            self.note_on_times.append(time.perf_counter())


def skeleton(hand_y: float) -> bytes:
    args: list[object] = ["bench", 0]
    for name in JOINTS:
        y = {"Head": 1.65, "Neck": 1.5, "HandLeft": hand_y, "HandRight": 0.9}.get(name, 1.1)
        args += [name, 0.1 if "Left" in name else -0.1, float(y), 2.5, 1.0]
    return encode_message("/jointCoordinates", args)


class RisingHand:
    """A client thread: one skeleton per 1/29.7 s, the left hand up every other
    ``period_frames`` frames; ``rises`` holds the send time of each first datagram up."""

    def __init__(self, address: tuple[str, int], period_frames: int = 3) -> None:
        self.address = address
        self.period_frames = period_frames
        self.rises: list[float] = []
        self.up, self.down = skeleton(1.95), skeleton(0.9)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.sendto(encode_message("/registerDevice", ["bench", "kinect2"]), self.address)
        k = 0
        next_t = time.perf_counter()
        while not self._stop.is_set():
            up = (k // self.period_frames) % 2 == 1
            if up and k % self.period_frames == 0:
                self.rises.append(time.perf_counter())
            tx.sendto(self.up if up else self.down, self.address)
            k += 1
            # Slightly slower than 30 fps, as a real sensor's clock is never the server's: the
            # arrival phase sweeps across the frame period instead of locking to it.
            next_t += 1 / 29.7
            time.sleep(max(0.0, next_t - time.perf_counter()))
        tx.close()


def pair(rises: list[float], events: list[float]) -> np.ndarray:
    """Each event's delay after the latest rise sent before it, seconds (the first rise after
    start is primed)."""
    ev, sent = np.array(events), np.array(rises)
    idx = np.searchsorted(sent, ev) - 1
    return ev[idx >= 0] - sent[idx[idx >= 0]]


def relay_baseline(seconds: float) -> np.ndarray:
    """A bare relay's latency for the same client: wait on the socket, take each datagram,
    stamp the first of each rise (seconds)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    selector = selectors.DefaultSelector()
    selector.register(rx, selectors.EVENT_READ)
    client = RisingHand(rx.getsockname())
    taken: list[float] = []
    was_up = False
    client.start()
    end = time.perf_counter() + seconds
    try:
        while time.perf_counter() < end:
            if not selector.select(0.1):
                continue
            data = rx.recv(65536)
            up = data == client.up
            if up and not was_up:
                taken.append(time.perf_counter())
            was_up = up
    finally:
        client.stop()
        selector.close()
        rx.close()
    return pair(client.rises, taken)


def measure(seconds: float, frame_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Latencies of each rise (s) and the performance's processing time per frame (s)."""
    core = FusionCore()
    server = FusionServer(core, ("127.0.0.1", 0), clock=RealClock())
    port = TimingPort()
    piece = Piece(
        title="latency",
        phrases={"note": phrase("C4/4")},
        sections=[
            Section(
                "only", when(above("HandLeft", "Head", hysteresis=0.1, refractory_s=0.0), play("note", quantise=None))
            )
        ],
    )
    midi = MidiView(output=port)
    perf = Performance(piece, views=[midi], strict=True)
    step = perf.step
    step_times: list[float] = []

    def timed_step(frame):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        step(frame)
        step_times.append(time.perf_counter() - t0)

    perf.step = timed_step  # type: ignore[method-assign]
    client = RisingHand(server.address)
    clock = RealClock()
    pipeline = Pipeline(core, [], clock, frame_hz=frame_hz, network=server)
    client.start()
    try:
        perf.run(pipeline.frames(seconds), clock, duration_s=seconds)
    finally:
        client.stop()
        server.close()
    return pair(client.rises, port.note_on_times), np.array(step_times)


def time_liminal() -> None:
    import tempfile

    from kuatro.clock import VirtualClock
    from kuatro.commands.perform import SIM_RADIUS_M, simulated_scene
    from kuatro.piece.loader import load_piece
    from kuatro.registry import load_plugins

    plugins = load_plugins(entry_points=False)
    piece = load_piece("liminal", plugins)
    scene = simulated_scene(piece, 1)
    clock = VirtualClock(0.0)
    core = FusionCore(scene.true_calibration())
    pipeline = Pipeline(core, scene_sensors(scene, duration_s=piece.choreography.end_s + 5), clock)
    with tempfile.TemporaryDirectory() as tmp:
        midi = MidiView(options={"file": str(Path(tmp) / "liminal.mid")})
        perf = Performance(piece, seed=1, views=[midi])
        step = perf.step
        spent = [0.0]

        def timed_step(frame):  # type: ignore[no-untyped-def]
            t0 = time.perf_counter()
            step(frame)
            spent[0] += time.perf_counter() - t0

        perf.step = timed_step  # type: ignore[method-assign]
        t0 = time.perf_counter()
        reason = perf.run(pipeline.frames(), clock)
        wall = time.perf_counter() - t0
    print(
        f"liminal --fast --seed 1 ({SIM_RADIUS_M:g} m stage, {len(scene.poses)} simulated sensors): "
        f"{perf.status.t:.1f} s of"
        f" performance in {wall:.1f} s wall = {perf.status.t / wall:.1f}× real time (ended: {reason});"
        f" the performance's own share {spent[0] / wall:.1%} of the wall time"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--frame-hz", type=float, action="append", default=[])
    ap.add_argument("--liminal", action="store_true", help="also time the whole of Liminal Space under --fast")
    args = ap.parse_args()
    relay = relay_baseline(args.seconds)
    r50, r99 = np.percentile(relay, [50, 99]) * 1e3
    print(f"baseline: bare relay, datagram → taken p50 {r50:.3f} ms, p99 {r99:.3f} ms ({len(relay)} rises)")
    for hz in args.frame_hz or [30.0]:
        lat, steps = measure(args.seconds, hz)
        p50, p99 = np.percentile(lat, [50, 99]) * 1e3
        s50, s99 = np.percentile(steps, [50, 99]) * 1e3
        period = 1e3 / hz
        print(
            f"frame {hz:g} Hz ({len(lat)} rises): joint datagram → MIDI note-on p50 {p50:.2f} ms, p99 {p99:.2f} ms"
            f" = {p50 / period:.2f} / {p99 / period:.2f} frame periods ({period:.1f} ms);"
            f" the performance's own step p50 {s50:.3f} ms, p99 {s99:.3f} ms"
        )
        print(
            f"  p99 above the relay's: {p99 - r99:+.2f} ms ({p99 / max(r99, 1e-6):.1f}× the relay's p99)  (target ≤ 5 "
            "ms)"
        )
    if args.liminal:
        time_liminal()


if __name__ == "__main__":
    main()
