"""``kuatro perform`` and ``kuatro pieces`` from the command line: pieces by path and by name,
errors as one line with exit 2, OSC views, real clients over the network."""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import deep_receive_buffer, free_udp_port, needs_fluidsynth, shared_data
from kuatro.cli import main
from kuatro.skeleton import JOINTS
from kuatro.wire.osc import decode_packet, encode_message

ROOT = Path(__file__).resolve().parents[2]
MINIMAL = ROOT / "examples" / "minimal_piece.py"


def events(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_pieces_lists_liminal_with_its_sections(capsys):
    assert main(["--no-entry-points", "pieces"]) == 0
    out = capsys.readouterr().out
    assert "liminal  Liminal Space" in out
    assert "sections: I. Threshold, II. Memory, III. Mirror, IV. Chance, V. Return" in out


def test_a_piece_by_path_with_duration_events_and_midi_file(tmp_path):
    ev, mid = tmp_path / "ev.jsonl", tmp_path / "out.mid"
    argv = [
        "--no-entry-points",
        "perform",
        str(MINIMAL),
        "--fast",
        "--seed",
        "2",
        "--duration",
        "8",
        "--events",
        str(ev),
        "--midi-file",
        str(mid),
    ]
    assert main(argv) == 0
    lines = events(ev)
    assert lines[0]["event"] == "start" and lines[1] == {
        "t": lines[1]["t"],
        "event": "section",
        "section": "only",
        "index": 0,
    }
    triggers = [e for e in lines if e["event"] == "trigger"]
    # The hand begins to rise at 2 s and 6 s and passes the head during its 0.5 s ramp.
    assert [int(e["t"]) for e in triggers] == [2, 6]
    assert all(e["gesture"] == "left-hand-rises" and e["phrase"] == "chord" for e in triggers)
    assert lines[-1]["event"] == "end" and lines[-1]["reason"] == "duration"
    assert lines[-1]["t"] == pytest.approx(8.0, abs=0.05)
    import mido

    pitches = sorted({m.note for m in mido.MidiFile(mid) if m.type == "note_on" and m.velocity > 0})
    assert pitches == [43, 50, 59]  # G2 D3 B3


@pytest.mark.parametrize(
    "script, line, what",
    [
        (
            "from kuatro.piece.api import *\npiece = Piece(title='x', sections=[Section('a', when(above('Hed', 1.0), "
            "play('p')))])\n",
            2,
            "unknown joint 'Hed'",
        ),
        (
            "from kuatro.piece.api import *\npiece = Piece(title='x', sections=[Section('a', when(above('Head', 1.0), "
            "play('p')))])\n",
            2,
            "unknown phrase 'p'",
        ),
        ("from kuatro.piece.api import *\n\nz = Box((0, 0, 0), (1, 1))\n", 3, "bad zone"),
        ("piece = (\n", 1, "syntax error"),
    ],
)
def test_a_broken_piece_is_one_line_and_exit_2(tmp_path, capsys, script, line, what):
    path = tmp_path / "broken.py"
    path.write_text(script)
    assert main(["--no-entry-points", "perform", str(path), "--fast"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"kuatro: error: {path}:{line}: ") and what in err[0]


def test_unknown_piece_and_bad_options_exit_2(capsys):
    assert main(["--no-entry-points", "perform", "limnal"]) == 2
    assert "unknown piece 'limnal' (did you mean 'liminal'?)" in capsys.readouterr().err
    assert main(["--no-entry-points", "perform", "liminal", "--fast", "--listen", "127.0.0.1:0"]) == 2
    assert "--fast" in capsys.readouterr().err
    assert main(["--no-entry-points", "perform", "liminal", "--duration", "-3"]) == 2
    assert main(["--no-entry-points", "perform", "liminal", "--fast", "--osc-view", "nowhere:port"]) == 2


def test_osc_views_receive_the_fused_scene(tmp_path):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    deep_receive_buffer(rx)  # --fast sends as fast as it can
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.2)
    port = rx.getsockname()[1]
    try:
        argv = [
            "--no-entry-points",
            "perform",
            str(MINIMAL),
            "--fast",
            "--duration",
            "3",
            "--osc-view",
            f"127.0.0.1:{port}",
            "--midi-file",
            str(tmp_path / "m.mid"),
        ]
        assert main(argv) == 0
        addresses = []
        while True:
            try:
                data = rx.recv(65536)
            except TimeoutError:
                break
            addresses += [m.address for m in decode_packet(data)]
    finally:
        rx.close()
    assert "/newUser" in addresses and addresses.count("/jointCoordinates") > 30


def _skeleton_message(client: str, hand_y: float) -> bytes:
    """A standing body seen by a real client (its own camera space: y up), left hand at hand_y."""
    args: list[object] = [client, 0]
    for name in JOINTS:
        y = {"Head": 1.65, "Neck": 1.5, "HandLeft": hand_y, "HandRight": 0.9}.get(name, 1.1)
        args += [name, 0.1 if "Left" in name else -0.1, float(y), 2.5, 1.0]
    return encode_message("/jointCoordinates", args)


def test_real_clients_over_the_network_drive_the_piece(tmp_path):
    """--listen: a client on another machine (here: this test) sends skeletons; the piece hears
    the hand rise. Real clock, a few seconds."""
    port = free_udp_port()
    ev = tmp_path / "ev.jsonl"
    argv = [
        "--no-entry-points",
        "perform",
        str(MINIMAL),
        "--listen",
        f"127.0.0.1:{port}",
        "--duration",
        "2.5",
        "--events",
        str(ev),
        "--midi-file",
        str(tmp_path / "m.mid"),
    ]
    result: list[int] = []
    runner = threading.Thread(target=lambda: result.append(main(argv)))
    runner.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        deadline = time.monotonic() + 2.0
        k = 0
        while time.monotonic() < deadline and runner.is_alive():
            tx.sendto(
                encode_message("/registerDevice", ["k1", "kinect2"]), ("127.0.0.1", port)
            ) if k % 30 == 0 else None
            up = (k // 15) % 2 == 1  # half a second down, half a second up
            tx.sendto(_skeleton_message("k1", 1.95 if up else 0.9), ("127.0.0.1", port))
            k += 1
            time.sleep(1 / 30)
    finally:
        tx.close()
        runner.join(timeout=10)
    assert result == [0]
    triggers = [e for e in events(ev) if e["event"] == "trigger"]
    assert len(triggers) >= 1 and triggers[0]["gesture"] == "left-hand-rises"
    assert np.isfinite(triggers[0]["position"]).all()


def test_audio_is_rendered_from_the_performance(tmp_path):
    needs_fluidsynth()
    wav = tmp_path / "out.wav"
    assert main(["--no-entry-points", "perform", str(MINIMAL), "--fast", "--duration", "4", "--audio", str(wav)]) == 0
    data = wav.read_bytes()
    assert data[:4] == b"RIFF" and data[8:12] == b"WAVE" and len(data) > 44_100  # more than a quarter second of sound
    assert not list(tmp_path.glob("*.mid"))  # the temporary MIDI file is gone


def test_watch_reloads_the_script_at_the_next_section_boundary(tmp_path):
    from kuatro.clock import VirtualClock
    from kuatro.commands.perform import _Watcher
    from kuatro.piece.loader import load_piece
    from kuatro.piece.performance import Performance

    from ..piece.conftest import body, frame

    text = """\
from kuatro.piece.api import *
up = above("HandLeft", "Head", refractory_s=0)
piece = Piece(title="w", phrases={"a": phrase("C4"), "b": phrase("E4")}, sections=[
    Section("one", when(up, play("a")), until=Transition(timeout_s=1.0)),
    Section("two", when(up, play("a")), until=Transition(timeout_s=1.0)),
])
"""
    path = tmp_path / "w.py"
    path.write_text(text)
    watcher = _Watcher(path)
    events: list = []
    perf = Performance(load_piece(str(path)), reload=watcher, listeners=[lambda t, e, f: events.append((t, e, f))])

    def frames():  # type: ignore[no-untyped-def]
        for k in range(1, 61):
            t = k / 30
            if k == 10:  # the composer saves a change during section one
                path.write_text(
                    text.replace(
                        'when(up, play("a")), until=Transition(timeout_s=1.0)),\n])',
                        'when(up, play("b")), until=Transition(timeout_s=1.0)),\n])',
                    )
                )
                os.utime(path, ns=(path.stat().st_mtime_ns + 10**9,) * 2)
            hand = (-0.3, 1.9, 2.0) if (k // 5) % 2 else (-0.3, 0.9, 2.0)
            yield frame(t, {0: body(HandLeft=hand)})

    perf.run(frames(), VirtualClock(0.0))
    played = {(f["section"], f["phrase"]) for _, e, f in events if e == "trigger"}
    assert ("one", "a") in played and ("two", "b") in played and ("two", "a") not in played


def test_the_live_display_shows_section_time_people_and_triggers():
    import io

    from rich.console import Console

    from kuatro.clock import VirtualClock
    from kuatro.piece.display import LiveDisplay
    from kuatro.piece.loader import load_piece
    from kuatro.piece.performance import Performance

    from ..piece.conftest import body, frame

    perf = Performance(load_piece(str(MINIMAL)))
    frames = [frame(k / 30, {3: body(HandLeft=(-0.3, 1.9 if k > 20 else 0.9, 2.0))}) for k in range(1, 40)]
    perf.run(frames, VirtualClock(0.0))
    out = io.StringIO()
    Console(file=out, width=100).print(LiveDisplay(perf))
    text = out.getvalue()
    assert "Minimal" in text and "1/1  only" in text and "left-hand-rises" in text and "chord" in text
    assert "people" in text


SQUATS_PIECE = (
    "from kuatro.piece.api import *\n"
    "down = below('SpineBase', 0.65, hysteresis=0.15, refractory_s=0.5, name='squats')\n"
    "piece = Piece(title='Squats', phrases={'n': phrase('G2')}, sections=[Section('only', when(down, play('n')))])\n"
)


def _squats(tmp_path: Path, take: Path) -> list[dict]:
    """Calibrate from the take itself (with the floor, so heights are above it), then perform
    a piece in which each squat (the pelvis sinking below 0.65 m) plays a note, replaying it."""
    calibration = tmp_path / "room.yaml"
    assert main(["--no-entry-points", "calibrate", str(take), "--method", "kabsch", "--out", str(calibration)]) == 0
    piece = tmp_path / "squats.py"
    piece.write_text(SQUATS_PIECE)
    ev = tmp_path / "ev.jsonl"
    argv = [
        "--no-entry-points",
        "perform",
        str(piece),
        "--fast",
        "--sensor",
        f"replay:{take}",
        "--calibration",
        str(calibration),
        "--events",
        str(ev),
        "--midi-file",
        str(tmp_path / "m.mid"),
    ]
    assert main(argv) == 0
    return events(ev)


def _two_camera_squats(path: Path, squats: int, period_s: float = 3.0) -> Path:
    """A take of two cameras 2.4 m apart, 1.1 m above the floor and turned towards a person
    who squats ``squats`` times (the pelvis from 1.0 m down to 0.45 m) and sways meanwhile."""
    from kuatro.calibration.rigid import apply, rotation_y, to_matrix
    from kuatro.testing.frames import STANDING
    from kuatro.wire.protocol import client_joint_message
    from kuatro.wire.take import TakeWriter

    rng = np.random.default_rng(5)
    poses = {
        "front": to_matrix(rotation_y(np.radians(160)), np.array([-1.2, 1.1, 2.5])),
        "side": to_matrix(rotation_y(np.radians(200)), np.array([1.2, 1.1, 2.5])),
    }
    times = np.arange(0, squats * period_s + 1.0, 1 / 30)
    sink = 0.55 * (0.5 - 0.5 * np.cos(2 * np.pi * np.minimum(times, squats * period_s) / period_s))
    world = np.repeat(STANDING[None], len(times), axis=0)
    world[..., 1] -= np.where(STANDING[:, 1] > 0.5, sink[:, None], 0.0)  # everything above the knees
    world[..., 0] += 0.3 * np.sin(2 * np.pi * times / 7.0)[:, None]
    world[..., 2] += 0.2 * np.sin(2 * np.pi * times / 5.0)[:, None]
    with TakeWriter(path, {"source": "test"}) as take:
        for cid in poses:
            take.write(0.0, "/registerDevice", [cid, "simulated"])
        for i, t in enumerate(times):
            for cid, pose in poses.items():
                seen = apply(np.linalg.inv(pose), world[i]) + rng.normal(0, 0.01, (25, 3))
                take.write(float(t), *client_joint_message(cid, 0, seen, np.ones(25)))
    return path


def test_a_recorded_take_drives_a_piece(tmp_path):
    """Two cameras, one person doing squats: each of the 5 squats plays one note."""
    lines = _squats(tmp_path, _two_camera_squats(tmp_path / "squats.take.jsonl", squats=5))
    triggers = [e for e in lines if e["event"] == "trigger"]
    assert len(triggers) == 5
    assert lines[-1]["reason"] == "frames" and lines[-1]["t"] > 15  # the whole 16 s take


def test_a_real_recording_drives_a_piece(tmp_path):
    """Two real Azure Kinect cameras, one person doing squats (../shared/data): the person
    squats 12 times."""
    lines = _squats(tmp_path, shared_data("takes/azure-dual-squats.take.jsonl"))
    triggers = [e for e in lines if e["event"] == "trigger"]
    assert 10 <= len(triggers) <= 13
    assert lines[-1]["reason"] == "frames" and lines[-1]["t"] > 30  # the whole 33 s take
