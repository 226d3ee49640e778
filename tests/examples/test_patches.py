"""examples/patches/ in the real programs: Pd (Debian's puredata-core) receives the
kinectv2-osc preset and /kuatro/control from ``kuatro server``; SuperCollider (sclang +
scsynth in non-real-time mode) plays the notes of ``kuatro perform`` with the spatial gains,
and the test measures the audio it renders. Each skips with the reason when its program is
absent (``.ci/run`` installs both)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from kuatro.cli import main

PATCHES = Path(__file__).resolve().parents[2] / "examples" / "patches"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(path: Path, text: str, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        time.sleep(0.1)
    return False


def stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.skipif(shutil.which("pd") is None, reason="Pure Data is not installed (apt-get install puredata-core)")
def test_the_pd_patch_receives_the_preset_and_the_mappings_control(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "pd.txt"
    with out.open("wb") as sink:
        pd = subprocess.Popen(
            [
                "pd",
                "-nogui",
                "-nosound",
                "-nomidi",
                "-stderr",
                "-open",
                str(PATCHES / "kuatro-receive.pd"),
                "-send",
                f"kuatro-port {port}",
            ],
            stdout=sink,
            stderr=subprocess.STDOUT,
        )
    try:
        time.sleep(1.0)  # pd loads the patch and listens (no output says when)
        assert pd.poll() is None, out.read_text()
        room = tmp_path / "room.yaml"
        room.write_text(
            "sensors:\n  - simulated: {seed: 3}\n"
            f"views:\n  - osc: {{host: 127.0.0.1, port: {port}, preset: kinectv2-osc}}\n"
            'mappings:\n  - {source: "height(HandRight, who=0)", range: [-1.0, 1.5], osc: hand}\n'
        )
        assert main(["server", "--config", str(room), "--listen", "127.0.0.1:0", "--duration", "2"]) == 0
        time.sleep(0.5)
    finally:
        stop(pd)
    lines = out.read_text(errors="replace").splitlines()
    assert not [line for line in lines if "error" in line.lower()], lines[:20]
    controls = [float(line.split()[-1]) for line in lines if line.startswith("kuatro-control: hand ")]
    ys = [float(line.split()[-1]) for line in lines if line.startswith("kuatro-hand-y: ")]
    cms = [int(line.split()[-1]) for line in lines if line.startswith("kuatro-hand-cm: ")]
    assert len(controls) > 5 and all(0.0 <= c <= 1.0 for c in controls)
    assert len(ys) > 20 and len(cms) == len(ys)
    # The patch acted on what it got: the hand's height in whole centimetres (Pd's [i] truncates).
    assert all(abs(cm - int(y * 100)) <= 1 for y, cm in zip(ys, cms))


@pytest.mark.skipif(
    shutil.which("sclang") is None or shutil.which("scsynth") is None,
    reason="SuperCollider is not installed (apt-get install supercollider-language supercollider-server)",
)
def test_the_supercollider_file_plays_the_notes_through_the_spatial_gains(tmp_path: Path) -> None:
    port = free_port()
    wav, log, out = tmp_path / "sc.wav", tmp_path / "sc.log", tmp_path / "sclang.txt"
    env = dict(
        os.environ,
        QT_QPA_PLATFORM="offscreen",
        QTWEBENGINE_DISABLE_SANDBOX="1",
        KUATRO_SC_PORT=str(port),
        KUATRO_SC_NRT=str(wav),
        KUATRO_SC_LOG=str(log),
        KUATRO_SC_SECONDS="90",
        KUATRO_SC_SPEAKERS="4",
    )
    with out.open("wb") as sink:
        sclang = subprocess.Popen(
            ["sclang", "-D", str(PATCHES / "kuatro-events.scd")],
            stdout=sink,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=tmp_path,
        )
    try:
        assert wait_for(out, "kuatro-events: listening"), out.read_text(errors="replace")[-2000:]
        argv = [
            "perform",
            "liminal",
            "--fast",
            "--duration",
            "40",
            "--midi-file",
            str(tmp_path / "m.mid"),
            "--view",
            f"spatial:speakers=quad,output=gains,announce=1,target=127.0.0.1:{port}",
            "--view",
            f"osc:127.0.0.1:{port},events=1,scene=0",
        ]
        assert main(argv) == 0
        # /kuatro/end makes the file render what it heard and exit.
        sclang.wait(timeout=60)
    finally:
        stop(sclang)
    text = out.read_text(errors="replace")
    assert "the performance ended" in text and "rendered" in text, text[-2000:]
    heard = [line.split() for line in log.read_text().splitlines()]
    assert len(heard) > 10 and all(h[0] == "note" for h in heard)
    assert sum(h[3] == "spatial" for h in heard) > len(heard) / 2  # most notes found their place's gains
    velocity = np.array([float(h[2]) for h in heard])
    gains = np.array([[float(g) for g in h[4:]] for h in heard])
    # Every note has the same envelope and length, so a speaker's energy is Σ amp² g² (sine
    # power is the same at every pitch): the shares the render must show.
    expected = ((velocity / 127) ** 2)[:, None] * gains**2
    expected = expected.sum(axis=0) / expected.sum()
    from scipy.io import wavfile

    rate, audio = wavfile.read(wav)
    assert rate == 48000 and audio.ndim == 2 and audio.shape[1] == 4
    energy = (audio.astype(np.float64) ** 2).sum(axis=0)
    assert energy.sum() > 0
    measured = energy / energy.sum()
    assert measured == pytest.approx(expected, abs=0.01), (measured, expected)
    # ... and it is sound: about one note per quarter second, near the level the file sets.
    peak = np.abs(audio).max() / 32768
    assert 0.05 < peak < 1.0
