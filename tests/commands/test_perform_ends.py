"""``kuatro perform``'s end summary gives the right reason for every way a performance ends
(issue 18: ``--duration 70`` said "the choreography (or the sensors) ended"): its last section
ended, ``--duration`` was reached (on a fixed tick that does not divide it, and with network
clients, whose frames follow the datagrams), the choreography ended, Ctrl-C, SIGTERM, an error.
The events file's ``end`` says the same."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import free_udp_port
from kuatro.cli import main

ROOT = Path(__file__).resolve().parents[2]
MINIMAL = ROOT / "examples" / "minimal_piece.py"
BASE = ["--no-entry-points", "perform", str(MINIMAL), "--sound", "off"]


def end_event(path: Path) -> dict:
    return [json.loads(line) for line in path.read_text().splitlines()][-1]


def test_duration_on_a_tick_that_does_not_divide_it(tmp_path, capsys):
    ev = tmp_path / "ev.jsonl"
    assert (
        main([*BASE, "--fast", "--duration", "3.01", "--events", str(ev), "--midi-file", str(tmp_path / "m.mid")]) == 0
    )
    assert "because --duration was reached;" in capsys.readouterr().out
    assert end_event(ev)["reason"] == "duration"


def test_duration_with_network_clients_and_no_input_is_an_outage_to_the_end(tmp_path, capsys):
    """The builder's case: real clients (none came), ``--duration``: the duration ended it,
    and the summary says that no input ever came."""
    ev = tmp_path / "ev.jsonl"
    argv = [*BASE, "--listen", f"127.0.0.1:{free_udp_port()}", "--duration", "1.5", "--events", str(ev)]
    assert main([*argv, "--midi-file", str(tmp_path / "m.mid")]) == 0
    out = capsys.readouterr().out
    assert "because --duration was reached;" in out
    assert "no input from the start to the end (1.5 s)" in out
    lines = [json.loads(line) for line in ev.read_text().splitlines()]
    outage = [e for e in lines if e["event"] == "outage"]
    assert len(outage) == 1 and outage[0]["client"] is None and outage[0]["to_end"] is True
    assert lines[-1]["reason"] == "duration"


def test_the_choreography_ended(tmp_path, capsys):
    ev = tmp_path / "ev.jsonl"
    assert main([*BASE, "--fast", "--events", str(ev), "--midi-file", str(tmp_path / "m.mid")]) == 0
    assert "because the choreography ended (the simulated dancers stopped);" in capsys.readouterr().out
    end = end_event(ev)
    assert end["reason"] == "frames" and end["why"] == "the choreography ended (the simulated dancers stopped)"


def test_the_last_section_ended(tmp_path, capsys):
    script = tmp_path / "short.py"
    script.write_text(
        "from kuatro.piece.api import *\n"
        "from kuatro.sim.choreography import Choreography, raise_hand\n"
        "hand = above('HandLeft', 'Head', hysteresis=0.15, name='hand')\n"
        "piece = Piece(title='Short', phrases={'a': phrase('C4')},\n"
        "    sections=[Section('one', when(hand, play('a')), until=hand)],\n"
        "    choreography=Choreography([raise_hand('left', at=0.5, hold=1.0)]))\n"
    )
    assert main([*BASE[:2], str(script), "--sound", "off", "--fast", "--midi-file", str(tmp_path / "m.mid")]) == 0
    assert "because the last section ended;" in capsys.readouterr().out


class Broken:
    """A sensor plugin whose camera fails a second into the show."""

    SOURCE = """
import kuatro
from kuatro.sensor import Sensor
from kuatro.sim.sensor import SimulatedSensor


class Falls(Sensor):
    name = "falls"

    def _frames(self, clock):
        inner = SimulatedSensor("sensors=1,index=0,dancers=1", client_id=self.client_id, seed=self.seed)
        for frame in inner.frames(clock):
            if frame.t > 1.0:
                raise RuntimeError("the camera fell off its stand")
            yield frame


@kuatro.hookimpl
def register_sensors(register):
    register(Falls)
"""


def test_an_error_ends_it_and_the_summary_still_comes_naming_it(tmp_path, capsys):
    (tmp_path / "falls.py").write_text(Broken.SOURCE)
    ev = tmp_path / "ev.jsonl"
    argv = ["--no-entry-points", "--plugins-dir", str(tmp_path), "perform", str(MINIMAL), "--sound", "off"]
    argv += ["--fast", "--sensor", "falls", "--calibration", "none", "--events", str(ev)]
    with pytest.raises(RuntimeError, match="fell off"):
        main([*argv, "--midi-file", str(tmp_path / "m.mid")])
    out = capsys.readouterr().out
    assert "because of an error: RuntimeError: the camera fell off its stand;" in out
    kept = list(tmp_path.glob("ev*.jsonl*"))  # a failed show leaves its events beside the file
    assert kept and any('"reason": "error"' in p.read_text() for p in kept)


def test_ctrl_c(tmp_path):
    _stopped(tmp_path, signal.SIGINT, "it was interrupted (Ctrl-C)", 130)


def test_sigterm(tmp_path):
    _stopped(tmp_path, signal.SIGTERM, "it was stopped by SIGTERM", 130)


def _stopped(tmp_path: Path, sig: int, words: str, status: int) -> None:
    """The command as a process, in real time, stopped by ``sig`` once it performs."""
    ev = tmp_path / "ev.jsonl"
    err = tmp_path / "err.txt"
    argv = [sys.executable, "-m", "kuatro", *BASE, "--events", str(ev), "--midi-file", str(tmp_path / "m.mid")]
    with open(err, "w") as stderr:
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=stderr, text=True, env={**os.environ})
    try:
        deadline = time.monotonic() + 60
        while "performing Minimal" not in err.read_text():
            assert proc.poll() is None and time.monotonic() < deadline, err.read_text()
            time.sleep(0.05)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == status, err.read_text()
    assert f"because {words};" in out
    end = end_event(ev)
    assert end["reason"] == "interrupted" and end["why"] == words
