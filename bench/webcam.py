"""Webcam, synthetic cameras and osc-in, each against a baseline measured in the same run.

1. ``video:`` on a 640×480 clip (made here from messi5.jpg when cached, else from a synthetic
   image): frames per second and capture → datagram latency on a real clock, against
   MediaPipe's own inference time on the same frames. The sensor's share is the difference.
2. Simulated webcams (``kuatro.plugins.sensors.webcam_sim``): per-joint error of 1, 2 and 3 cameras fused
   against the simulator's truth, and the calibration error.
3. ``osc-in``: decode cost per KinectV2-OSC joint datagram (against Kuatro's bare OSC decode),
   and last joint datagram → body frame latency (against a bare UDP relay's receive).

Run: ``python bench/webcam.py`` (needs ``pip install 'kuatro[webcam]'`` for part 1).
"""

from __future__ import annotations

import importlib.util
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from kuatro.clock import RealClock
from kuatro.wire.client import ClientEncoder
from kuatro.wire.osc import decode_packet, encode_bundle, encode_message


def make_clip(path: Path, frames: int = 90) -> Path:
    import cv2

    photo = Path.home() / ".cache" / "kuatro-tests" / "messi5.jpg"
    base = cv2.imread(str(photo)) if photo.is_file() else None
    if base is None:
        base = np.full((480, 640, 3), 120, np.uint8)
    base = cv2.resize(base, (640, 480))
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    for k in range(frames):
        out.write(np.roll(base, 2 * k, axis=1))
    out.release()
    return path


def bench_video() -> None:
    if importlib.util.find_spec("mediapipe") is None:
        print("video: skipped (pip install 'kuatro[webcam]')")
        return
    import cv2

    from kuatro.plugins.sensors.webcam import MediaPipePose, VideoSensor

    with tempfile.TemporaryDirectory() as d:
        clip = make_clip(Path(d) / "clip.avi")
        cap = cv2.VideoCapture(str(clip))
        images = []
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        pose = MediaPipePose("bench", video=True)
        pose(images[0])
        t0 = time.perf_counter()
        for im in images:
            pose(im)
        infer_ms = (time.perf_counter() - t0) / len(images) * 1000
        pose.close()

        sensor = VideoSensor(str(clip))
        encoder = ClientEncoder(lambda _c: "webcam")
        latencies = []
        times = []
        yielded: list[float] = []
        try:
            for frame in sensor.frames(RealClock()):
                data = encode_bundle(
                    frame.timetag, [encode_message(a, args) for a, args in encoder.messages(frame, "cam")]
                )
                now = time.time()
                if getattr(sensor, "timings", None):
                    yielded.append(now)
                if len(frame) or times:
                    latencies.append((now - frame.stamp) * 1000)
                    times.append(frame.t)
                del data
        finally:
            sensor.close()
        fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0
        med = statistics.median(latencies)
        # A frame's latency = waiting for the worker (inference slower than the camera) +
        # inference + the sensor's own work; the last is what the sensor adds.
        timings = np.array(sensor.timings[: len(yielded)])
        wait_ms = np.median(timings[:, 1] - timings[:, 0]) * 1000
        live_infer_ms = np.median(timings[:, 2] - timings[:, 1]) * 1000
        own_ms = np.median(np.array(yielded[: len(timings)]) - timings[:, 2]) * 1000
        print(
            f"video 640x480 ({len(images)} frames at 30 fps): MediaPipe inference {infer_ms:.1f} ms/frame; "
            f"sensor {fps:.1f} fps, capture→datagram median {med:.1f} ms (p90 {np.percentile(latencies, 90):.1f}); "
            f"of which waiting for the worker {wait_ms:.1f}, inference {live_infer_ms:.1f}, the sensor's own work "
            f"(placement, mapping, encoding) {own_ms:.2f} ms; dropped {sensor.dropped}, inferred {sensor.inferred}"
        )


def bench_synthetic() -> None:
    from kuatro.calibration.session import calibrate_takes
    from kuatro.plugins.sensors.webcam_sim import calibration_error, fused_joint_error, run_webcams, write_take
    from kuatro.registry import load_plugins
    from kuatro.sim import SimScene
    from kuatro.sim.pinhole import PinholeCamera

    scene = SimScene.around(3, radius_m=3.0, dancers=1, seed=2)
    run = run_webcams(scene, [PinholeCamera(p, size_error=0.08) for p in scene.poses], 15.0, floor=True)
    with tempfile.TemporaryDirectory() as d:
        cal, _ = calibrate_takes(
            [write_take(run, Path(d) / "w.take.jsonl")], load_plugins().calibration("kabsch"), reference="sim0"
        )
    truth = scene.true_calibration("sim0")
    for cid in ("sim1", "sim2"):
        angle, offset = calibration_error(cal, truth, cid)
        print(f"synthetic: calibration {cid}→sim0 error {angle:.2f}° {offset * 100:.1f} cm")
    for ids in (["sim0"], ["sim0", "sim1"], ["sim0", "sim1", "sim2"]):
        e = fused_joint_error(run, cal, "sim0", ids)
        print(
            f"synthetic: {len(ids)} camera(s) fused: per-joint error mean {np.nanmean(e) * 100:.1f} cm, "
            f"median {np.nanmedian(e) * 100:.1f} cm"
        )


def bench_osc_in() -> None:
    from pythonosc.osc_message_builder import OscMessageBuilder

    from kuatro.plugins.sensors.osc_in import Assembler, OscInSensor
    from kuatro.skeleton import JOINTS

    def m(address: str, *args: object) -> bytes:
        b = OscMessageBuilder(address)
        for a in args:
            b.add_arg(a)
        return b.build().dgram

    body = [m(f"/bodies/7/joints/{n}", 0.1, 0.2, 2.0, "Tracked") for n in JOINTS]
    body += [m("/bodies/7/hands/Left", "Open", "High"), m("/bodies/7/hands/Right", "Open", "High")]
    reps = 400
    t0 = time.perf_counter()
    for _ in range(reps):
        for d in body:
            decode_packet(d)
    bare = (time.perf_counter() - t0) / (reps * len(body)) * 1e6
    asm = Assembler("kinectv2-osc")
    t0 = time.perf_counter()
    for k in range(reps):
        for d in body:
            asm.feed(d, k / 30)
        asm.poll(k / 30)
        asm.frame(k / 30)
    full = (time.perf_counter() - t0) / (reps * len(body)) * 1e6
    print(f"osc-in: {full:.1f} µs per joint datagram, frame assembly included (bare OSC decode {bare:.1f} µs)")

    # Last joint datagram → body frame, against a bare relay that only receives it.
    relay = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    relay.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bare_ms = []
    for _ in range(50):
        for d in body:
            tx.sendto(d, relay.getsockname())
        sent = time.perf_counter()
        for _ in body:
            relay.recv(65536)
        bare_ms.append((time.perf_counter() - sent) * 1000)
        time.sleep(0.01)
    relay.close()
    sensor = OscInSensor("format=kinectv2-osc,listen=127.0.0.1:0")
    port = sensor.bind()[1]
    got: list[float] = []
    done = threading.Event()

    def consume() -> None:
        for frame in sensor.frames(RealClock()):
            if len(frame) and np.isfinite(frame.positions).any():
                got.append(time.perf_counter())
            if done.is_set():
                return

    thread = threading.Thread(target=consume, daemon=True)
    thread.start()
    time.sleep(0.2)
    sensor_ms = []
    for _ in range(50):
        n = len(got)
        for d in body:
            tx.sendto(d, ("127.0.0.1", port))
        sent = time.perf_counter()
        while len(got) == n:
            time.sleep(0.0002)
        sensor_ms.append((got[-1] - sent) * 1000)
        time.sleep(0.02)
    done.set()
    tx.sendto(body[0], ("127.0.0.1", port))
    thread.join(2)
    sensor.close()
    tx.close()
    print(
        f"osc-in: last joint datagram → body frame median {statistics.median(sensor_ms):.2f} ms "
        f"(bare relay receive {statistics.median(bare_ms):.2f} ms)"
    )


if __name__ == "__main__":
    parts = sys.argv[1:] or ["video", "synthetic", "osc"]
    if "video" in parts:
        bench_video()
    if "synthetic" in parts:
        bench_synthetic()
    if "osc" in parts:
        bench_osc_in()
