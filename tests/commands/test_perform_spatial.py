"""``kuatro perform`` in space (SPEC §6): the spatial view's datagrams as a third-party receiver
sees them (python-osc decodes them), and the N-channel render's energy where the gestures were."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from pythonosc.osc_message import OscMessage
from scipy.io import wavfile

from conftest import deep_receive_buffer, needs_fluidsynth
from kuatro.cli import main

QUAD = np.array([(-3.0, 1.5, -3.0), (3.0, 1.5, -3.0), (-3.0, 1.5, 3.0), (3.0, 1.5, 3.0)])  # the documented preset

LEFT_PIECE = """
from kuatro.piece.api import *  # noqa: F403
from kuatro.sim.choreography import Choreography, raise_hand, walk_to

left_hand_rises = above("HandLeft", "Head", hysteresis=0.15, refractory_s=1.0, name="left-hand-rises")
piece = Piece(
    title="On the left", program=42,
    phrases={"chord": phrase("G2+D3+B3*2", name="chord")},
    sections=[Section("only", when(left_hand_rises, play("chord")))],
    # She walks to the left of the stage and raises her hand there, three times.
    choreography=Choreography(
        [walk_to((-2.0, 0.3), at=0.0, speed=1.0)] + [raise_hand("left", at=t, hold=1.0) for t in (3.5, 6.0, 8.5)]
    ),
)
"""


class Collector:
    """Datagrams from a loopback UDP port, on a thread, decoded by python-osc."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        deep_receive_buffer(self.sock)  # --fast sends as fast as it can
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.messages: list[tuple[str, str, list]] = []
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            msg = OscMessage(data)
            tags = data.split(b",", 1)[1].split(b"\x00", 1)[0].decode()
            self.messages.append((msg.address, tags, list(msg.params)))

    def stop(self) -> list[tuple[str, str, list]]:
        self._stop = True
        self._thread.join(2)
        self.sock.close()
        return self.messages


def dbap(points: np.ndarray, rolloff_db: float = 6.0) -> np.ndarray:
    """The DBAP equations (Lossius et al. 2009, rev. 2011), written out again for the check."""
    a = rolloff_db / (20 * math.log10(2))
    d = np.sqrt(((points[:, None, :] - QUAD[None, :, :]) ** 2).sum(axis=2))
    raw = d**-a
    return raw / np.sqrt((raw**2).sum(axis=1, keepdims=True))


def joint_centres(messages: list[tuple[str, str, list]]) -> np.ndarray:
    """Every SpineBase the osc view sent (§2 /jointCoordinates)."""
    out = []
    for address, _, args in messages:
        if address == "/jointCoordinates":
            i = args.index("SpineBase")
            out.append(args[i + 1 : i + 4])
    return np.array(out, dtype=np.float64)


def perform(tmp_path: Path, view: str, *extra: str) -> tuple[list, list, list[dict]]:
    spatial, scene = Collector(), Collector()
    events = tmp_path / "events.jsonl"
    try:
        code = main(
            [
                "--no-entry-points",
                "perform",
                "liminal",
                "--fast",
                "--duration",
                "40",
                "--midi-file",
                str(tmp_path / "x.mid"),
                "--events",
                str(events),
                "--view",
                f"{view},target=127.0.0.1:{spatial.port}",
                "--osc-view",
                f"127.0.0.1:{scene.port}",
                *extra,
            ]
        )
    finally:
        got, people = spatial.stop(), scene.stop()
    assert code == 0
    return got, people, [json.loads(line) for line in events.read_text().splitlines()]


pytestmark = pytest.mark.slow  # 40 s of Liminal Space under --fast


def test_gains_from_perform_satisfy_the_dbap_equations(tmp_path):
    got, scene, events = perform(tmp_path, "spatial:output=gains,speakers=quad")
    assert got and {(a, tags) for a, tags, _ in got} == {("/kuatro/gains", "iffff")}
    # The places a source can be: a person's SpineBase (as the osc view saw it) or a gesture's.
    at_people = dbap(joint_centres(scene))
    at_gestures = dbap(np.array([e["position"] for e in events if e["event"] == "trigger" and e["position"]]))
    people = notes = 0
    for _, _, args in got:
        assert args[0] >= 1
        g = np.array(args[1:])
        assert (g**2).sum() == pytest.approx(1.0, abs=1e-5)
        person, note = (np.abs(expected - g).max(axis=1).min() for expected in (at_people, at_gestures))
        assert min(person, note) < 2e-4, f"gains {g} fit no source's position by the DBAP equations"
        people += person < 2e-4
        notes += note < 2e-4
    assert people > 100 and notes >= 5  # the dancer every frame she moves, and each phrase


def test_adm_osc_from_perform_follows_the_rules(tmp_path):
    got, _, _ = perform(tmp_path, "spatial:output=adm-osc,speakers=quad")
    assert got
    objects: dict[int, list[tuple[str, list]]] = {}
    for address, tags, args in got:
        parts = address.split("/")
        assert parts[:3] == ["", "adm", "obj"] and len(parts) == 5 and parts[3].isdigit(), address
        n, kind = int(parts[3]), parts[4]
        assert n >= 1
        assert (kind, tags) in {("xyz", "fff"), ("gain", "f"), ("mute", "i")}, (address, tags)
        if kind == "xyz":
            assert all(-1.0 <= v <= 1.0 for v in args)
        elif kind == "mute":
            assert args == [0] or args == [1]
        objects.setdefault(n, []).append((kind, args))
    assert 1 in objects and len(objects) >= 2  # the dancer and the phrases
    for n, seq in objects.items():
        # Every life of an object starts with its gain and unmute and ends with its mute.
        assert seq[0] == ("gain", [1.0]) and seq[1] == ("mute", [0]) and seq[-1] == ("mute", [1]), n
    # 40 s at 30 frames a second: the dancer's object moves ~1200 times, never beyond 50 per second.
    assert 600 < sum(1 for kind, _ in objects[1] if kind == "xyz") <= 40 * 50


def test_a_piece_played_on_the_left_renders_louder_on_the_left_speakers(tmp_path):
    needs_fluidsynth()
    script = tmp_path / "left.py"
    script.write_text(LEFT_PIECE)
    out = tmp_path / "left.wav"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "kuatro",
            "--no-entry-points",
            "perform",
            str(script),
            "--fast",
            "--duration",
            "12",
            "--speakers",
            "quad",
            "--audio",
            str(out),
            "--events",
            str(tmp_path / "ev.jsonl"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    triggers = [json.loads(line) for line in (tmp_path / "ev.jsonl").read_text().splitlines() if '"trigger"' in line]
    assert len(triggers) >= 2 and all(t["position"][0] < -1.5 for t in triggers)
    rate, data = wavfile.read(out)
    assert data.ndim == 2 and data.shape[1] == 4
    energy = (data.astype(np.float64) ** 2).sum(axis=0)  # FL FR RL RR
    assert energy[0] > 2 * energy[1] and energy[2] > 2 * energy[3]
    assert "energy: FL" in done.stderr


def test_speakers_without_audio_is_a_clear_error(capsys):
    assert main(["--no-entry-points", "perform", "liminal", "--fast", "--speakers", "quad"]) == 2
    assert "--speakers" in capsys.readouterr().err
    assert main(["--no-entry-points", "perform", "liminal", "--fast", "--speakers", "hexa", "--audio", "x.wav"]) == 2
    assert "not a preset" in capsys.readouterr().err


def test_the_server_hosts_the_spatial_view_from_an_installation_file(tmp_path):
    spatial = Collector()
    config = tmp_path / "room.yaml"
    config.write_text(
        f"sensors:\n  - simulated: {{}}\nviews:\n  - spatial: "
        f'{{speakers: ring8, output: gains, target: "127.0.0.1:{spatial.port}"}}\n'
    )
    try:
        code = main(
            ["--no-entry-points", "server", "--listen", "127.0.0.1:0", "--config", str(config), "--duration", "1.5"]
        )
    finally:
        got = spatial.stop()
    assert code == 0
    assert len(got) > 5 and {(a, tags) for a, tags, _ in got} == {("/kuatro/gains", "i" + "f" * 8)}
    assert all(sum(g * g for g in args[1:]) == pytest.approx(1.0, abs=1e-5) for _, _, args in got)
