"""``kuatro record`` and ``kuatro replay`` over real loopback UDP, with Kuatro's own codec and
liblo's oscsend/oscdump as independent peers."""

from __future__ import annotations

import contextlib
import math
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from bodies import body_at, small_take
from conftest import UdpPeer, free_udp_port, start_oscdump
from kuatro.cli import main
from kuatro.clock import RealClock
from kuatro.commands.takes import record
from kuatro.wire.osc import encode_bundle, encode_message
from kuatro.wire.protocol import client_joint_message
from kuatro.wire.take import TakeWriter, read_take

T0 = 1_700_000_000.0  # capture times that senders stamp on their bundles (Unix seconds)


def frame_bundle(client: str, t: float, x: float = 0.0, register: bool = False) -> bytes:
    messages = []
    if register:
        messages.append(encode_message("/registerDevice", [client, "kinect2"]))
    messages.append(encode_message(*client_joint_message(client, 0, body_at(x, 2.0), np.ones(25))))
    messages.append(encode_message("/handState", [client, 0, "left", "open"]))
    return encode_bundle(t, messages)


BAD_PACKETS = [
    b"\x00\x01garbage",  # malformed-packet
    encode_message("/hello", ["k1"]),  # unknown-address
    encode_message("/newUser", ["k1", 0, math.nan, 1.0, 2.0]),  # non-finite
    encode_message("/lostUser", ["k1", "zero"]),  # wrong-types
    encode_message("/registerView", ["127.0.0.1", 9000]),  # view-message
]


class Sender:
    def __init__(self, address: tuple[str, int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.address = address

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.address)
        time.sleep(0.002)  # keep order on loopback and let the receiver breathe

    def close(self) -> None:
        self.sock.close()


def test_record_writes_client_messages_at_their_capture_times(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    stop = threading.Event()
    path = tmp_path / "rec.take.jsonl"
    with TakeWriter(path, {"source": "test"}, check=False) as writer:
        result: dict = {}
        thread = threading.Thread(
            target=lambda: result.update(stats=record(sock, writer, RealClock(), should_stop=stop.is_set))
        )
        thread.start()
        sender = Sender(sock.getsockname())
        sender.send(frame_bundle("a", T0, register=True))
        sender.send(frame_bundle("b", T0 + 0.001, x=1.0, register=True))
        for packet in BAD_PACKETS:
            sender.send(packet)
        sender.send(frame_bundle("a", T0 + 1 / 30))
        sender.send(frame_bundle("b", T0 + 1 / 30 - 0.01, x=1.0))  # stamped before the last: clamped
        sender.send(encode_message("/lostUser", ["a", 0]))  # bare: its arrival time, far from T0
        sender.send(BAD_PACKETS[1])  # a second unknown address: counted, not logged again
        deadline = time.monotonic() + 5
        while writer.count < 11 and time.monotonic() < deadline:
            time.sleep(0.01)
        stop.set()
        thread.join(5)
        sender.close()
    sock.close()
    stats = result["stats"]
    assert stats.messages == 11
    assert list(stats.clients) == ["a", "b"]
    assert stats.bad == {
        "malformed-packet": 1,
        "unknown-address": 2,
        "non-finite": 1,
        "wrong-types": 1,
        "view-message": 1,
    }
    assert caplog.text.count("unknown address") == 1 and "127.0.0.1:" in caplog.text

    lines = list(read_take(path))
    assert [(line.address, line.client_id) for line in lines[:3]] == [
        ("/registerDevice", "a"),
        ("/jointCoordinates", "a"),
        ("/handState", "a"),
    ]
    times = [line.t for line in lines]
    assert times[:3] == [0.0, 0.0, 0.0]
    assert times[3:6] == pytest.approx([0.001] * 3, abs=1e-6)  # takes keep microseconds
    assert times[6:8] == pytest.approx([1 / 30] * 2, abs=1e-6)
    assert times[8:10] == pytest.approx([1 / 30] * 2, abs=1e-6)  # clamped, not back to 1/30 - 0.01
    assert times[10] > 1e6  # the bare message carries its arrival time, today, minus T0
    # Floats keep their 32-bit value to 7 decimals; the skeleton round-trips.
    head = lines[1].args[lines[1].args.index("Head") + 2]
    assert head == pytest.approx(body_at(0, 2)[3, 1], abs=1e-6) and len(repr(head)) <= 10


def start_recording(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, int, Path]:
    path = tmp_path / "cli.take.jsonl.gz"
    proc = subprocess.Popen(
        [sys.executable, "-m", "kuatro", "record", "--out", str(path), "--listen", "127.0.0.1:0", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    line = proc.stderr.readline()
    found = re.search(r"recording on 127\.0\.0\.1:(\d+)", line)
    assert found, line + proc.stderr.read()
    return proc, int(found.group(1)), path


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGTERM])
def test_kuatro_record_stops_cleanly_on_a_signal(tmp_path: Path, how: signal.Signals) -> None:
    proc, port, path = start_recording(tmp_path)
    sender = Sender(("127.0.0.1", port))
    for k in range(20):
        sender.send(frame_bundle("k1", T0 + k / 30, x=0.01 * k, register=k == 0))
    sender.send(BAD_PACKETS[0])
    sender.close()
    time.sleep(0.3)
    proc.send_signal(how)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "recorded 41 messages from 1 client(s) (k1) over 0.6 s" in out
    assert "bad input dropped: 1 (malformed-packet 1)" in out
    take = read_take(path)
    assert take.header["source"].startswith("kuatro record on 127.0.0.1:")
    assert take.scan().lines == 41 and not take.scan().truncated  # the gzip stream was closed
    assert take.duration_s == pytest.approx(19 / 30, abs=1e-6)


def test_kuatro_record_stops_after_its_duration(tmp_path: Path) -> None:
    proc, port, path = start_recording(tmp_path, "--duration", "0.5")
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "recorded 0 messages from 0 client(s)" in out
    assert list(read_take(path)) == []


@pytest.mark.skipif(
    shutil.which("oscsend") is None, reason="liblo's oscsend is not installed (apt install liblo-tools)"
)
def test_kuatro_record_takes_what_oscsend_sends(tmp_path: Path) -> None:
    proc, port, path = start_recording(tmp_path)
    sends = [
        ["/registerDevice", "ss", "max", "oscsend"],
        [
            "/jointCoordinates",
            "sisffffsffff",
            "max",
            "0",
            "Head",
            "0.1",
            "1.6",
            "2.0",
            "1.0",
            "Neck",
            "0.1",
            "1.45",
            "2.0",
            "0.5",
        ],
        ["/jointCoordinates", "sisffff", "max", "0", "Nose", "0", "0", "0", "1"],  # unknown joint: dropped
        ["/handState", "siss", "max", "0", "right", "lasso"],
    ]
    for args in sends:
        subprocess.run(["oscsend", "localhost", str(port), *args], check=True, timeout=10)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "unknown-joint 1" in out and "unknown joint 'Nose'" in err
    lines = list(read_take(path))
    assert [line.address for line in lines] == ["/registerDevice", "/jointCoordinates", "/handState"]
    assert lines[1].args == ("max", 0, "Head", 0.1, 1.6, 2.0, 1.0, "Neck", 0.1, 1.45, 2.0, 0.5)
    assert lines[2].args == ("max", 0, "right", "lasso")
    assert [line.t for line in lines] == sorted(line.t for line in lines)


# --------------------------------------------------------------------------------- replay


def test_kuatro_replay_sends_the_take_with_its_timing(tmp_path: Path) -> None:
    take = small_take(tmp_path / "small.take.jsonl")
    peer = UdpPeer()
    try:
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "kuatro",
                "replay",
                str(take),
                "--server",
                f"127.0.0.1:{peer.address[1]}",
                "--speed",
                "2",
            ],
            capture_output=True,
            text=True,
            timeout=20,
        )
        received = peer.messages(timeout=1.0)
    finally:
        peer.close()
    assert done.returncode == 0, done.stderr
    assert "sent 6 frames" in done.stdout
    assert [m.address for m in received] == ["/registerDevice", "/newUser"] + ["/jointCoordinates"] * 6 + ["/lostUser"]
    stamps = sorted({m.timetag for m in received})
    assert np.diff(stamps) == pytest.approx([0.05] * 5, abs=1e-5)  # 0.1 s of take at speed 2
    assert abs(stamps[0] - time.time()) < 30  # stamped on the real clock


def test_record_then_replay_round_trips(tmp_path: Path) -> None:
    original = small_take(tmp_path / "original.take.jsonl")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    stop = threading.Event()
    copy = tmp_path / "copy.take.jsonl"
    with TakeWriter(copy, check=False) as writer:
        thread = threading.Thread(target=record, args=(sock, writer, RealClock()), kwargs={"should_stop": stop.is_set})
        thread.start()
        assert main(["replay", str(original), "--server", f"127.0.0.1:{sock.getsockname()[1]}", "--speed", "4"]) == 0
        deadline = time.monotonic() + 5
        while writer.count < 9 and time.monotonic() < deadline:
            time.sleep(0.01)
        stop.set()
        thread.join(5)
    sock.close()
    before, after = list(read_take(original)), list(read_take(copy))
    assert [(b.address, b.args[:2]) for b in before] == [(a.address, a.args[:2]) for a in after]
    assert [a.t for a in after] == pytest.approx([b.t / 4 for b in before], abs=1e-5)
    for b, a in zip(before, after):
        floats = [(x, y) for x, y in zip(b.args, a.args) if isinstance(x, float)]
        assert all(abs(x - y) < 1e-6 for x, y in floats)  # through 32-bit OSC floats


@pytest.mark.skipif(
    shutil.which("oscdump") is None, reason="liblo's oscdump is not installed (apt install liblo-tools)"
)
def test_oscdump_sees_what_kuatro_replay_sends(tmp_path: Path) -> None:
    take = small_take(tmp_path / "small.take.jsonl")
    port = free_udp_port()
    dumped = tmp_path / "oscdump.txt"
    dump = start_oscdump(port, dumped)
    try:
        assert main(["replay", str(take), "--server", f"127.0.0.1:{port}", "--speed", "5"]) == 0
        time.sleep(0.3)
    finally:
        dump.send_signal(signal.SIGINT)
        dump.wait(timeout=10)
    out = dumped.read_text()
    joint_lines = [line for line in out.splitlines() if "/jointCoordinates" in line]
    assert len(joint_lines) == 6, out
    # oscdump prints: TIMETAG ADDRESS TYPES ARGS; bundles keep their capture timetag (not "immediate").
    stamp, address, types, *args = joint_lines[0].split()
    assert address == "/jointCoordinates" and types == "si" + "sffff" * 25
    assert args[:3] == ['"k1"', "0", '"SpineBase"']
    assert stamp != "00000000.00000001"


# --------------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("argv", "what"),
    [
        (["record", "--out", "{tmp}/x.take.jsonl", "--listen", "nowhere"], "--listen 'nowhere': expected HOST:PORT"),
        (["record", "--out", "{tmp}/x.take.jsonl", "--duration", "-1"], "expected a number > 0"),
        (["replay", "{tmp}/missing.take.jsonl"], "missing.take.jsonl: cannot read"),
        (["replay", "{tmp}/missing.take.jsonl", "--speed", "0"], "expected a number > 0"),
        (["replay", "{tmp}/x.take.jsonl", "--server", "a:b"], "--server 'a:b': expected HOST:PORT"),
    ],
)
def test_user_errors_are_one_line_and_status_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], what: str
) -> None:
    # argparse rejects a bad number itself (SystemExit 2); the rest returns 2 from main.
    with pytest.raises(SystemExit) if "expected a number" in what else contextlib.nullcontext():
        status = main([a.format(tmp=tmp_path) for a in argv])
        assert status == 2
    err = capsys.readouterr().err
    assert what in err and len(err.strip().splitlines()) == 1


def test_a_busy_port_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        status = main(
            ["record", "--out", str(tmp_path / "x.take.jsonl"), "--listen", f"127.0.0.1:{busy.getsockname()[1]}"]
        )
    finally:
        busy.close()
    assert status == 2
    assert "cannot listen" in capsys.readouterr().err
    assert not (tmp_path / "x.take.jsonl").exists()


# ----------------------------------------------------------------- in-process sensors


def test_record_of_in_process_sensors_holds_what_their_clients_would_send(tmp_path: Path) -> None:
    from kuatro.clock import VirtualClock
    from kuatro.commands.takes import FLOAT_DIGITS, record_sensors
    from kuatro.sim import SimScene, scene_sensors
    from kuatro.wire.take import typed_args

    scene = SimScene.around(2, dancers=2, seed=4)
    path = tmp_path / "sim.take.jsonl"
    with TakeWriter(path, {"source": "test"}, check=False) as writer:
        stats = record_sensors(scene_sensors(scene), writer, VirtualClock(50.0), duration_s=3.0)
    assert list(stats.clients) == ["sim0", "sim1"] and not stats.bad
    # The same sensors as kuatro client would send them: every capture's messages at its timetag.
    expected = []
    for sensor in scene_sensors(scene):
        clock = VirtualClock(50.0)
        for capture in sensor.captures(clock):
            if capture.t - 50.0 > 3.0:
                break
            expected += [
                (capture.t, capture.timetag, a, typed_args(a, args, FLOAT_DIGITS)) for a, args in capture.messages
            ]
    expected.sort(key=lambda e: e[0])  # as they happen (stable: ties in sensor order)
    lines = list(read_take(path))
    assert [(line.address, line.args) for line in lines] == [(a, args) for _, _, a, args in expected]
    # Each at its timetag (the sensor's clock) from the first, never going back.
    times = np.maximum.accumulate([stamp - expected[0][1] for _, stamp, _, _ in expected])
    assert [line.t for line in lines] == pytest.approx(times, abs=1e-6)
    assert {line.address for line in lines} >= {"/registerDevice", "/newUser", "/jointCoordinates", "/handState"}


def test_record_cli_with_sensors_and_its_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.take.jsonl"
    assert (
        main(
            [
                "record",
                "--out",
                str(out),
                "--sensor",
                "simulated:sensors=2,index=1",
                "--fast",
                "--duration",
                "1",
                "--seed",
                "2",
            ]
        )
        == 0
    )
    assert "from 1 client(s) (sim1)" in capsys.readouterr().out
    assert {line.client_id for line in read_take(out)} == {"sim1"}
    for argv, message in [
        (["--sensor", "simulated", "--listen", ":0"], "not both"),
        (["--sensor", "simulated", "--fast"], "needs --duration"),
        (["--fast", "--duration", "1"], "--fast is for --sensor"),
        (["--sensor", "simulated", "--sensor", "simulated", "--fast", "--duration", "1"], "client id 'sim0' is taken"),
    ]:
        assert main(["record", "--out", str(tmp_path / "x.take.jsonl"), *argv]) == 2
        assert message in capsys.readouterr().err
