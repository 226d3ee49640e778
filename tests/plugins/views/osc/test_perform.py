"""``kuatro perform`` with the ``osc`` view's presets and events: the whole command, a real socket
on loopback, python-osc and liblo's oscdump as the receivers."""

from __future__ import annotations

import json
import shutil
import socket
import time

import pytest
from pythonosc.osc_message import OscMessage
from pythonosc.parsing import osc_types

from conftest import deep_receive_buffer, free_udp_port, start_oscdump
from kuatro.cli import main


def receiver() -> socket.socket:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    deep_receive_buffer(rx)  # --fast sends as fast as it can
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.3)
    return rx


def drain(rx: socket.socket) -> list[tuple[str, str, list]]:
    out = []
    while True:
        try:
            data = rx.recv(65536)
        except TimeoutError:
            return out
        address, i = osc_types.get_string(data, 0)
        tags, _ = osc_types.get_string(data, i)
        out.append((address, tags.lstrip(","), OscMessage(data).params))


def test_perform_liminal_sends_wekinator_75_floats_every_frame(tmp_path):
    """The done-when of the presets: ``kuatro perform liminal --fast --view
    osc:127.0.0.1:PORT,preset=wekinator``."""
    rx = receiver()
    try:
        port = rx.getsockname()[1]
        argv = [
            "--no-entry-points",
            "perform",
            "liminal",
            "--fast",
            "--duration",
            "20",
            "--view",
            f"osc:127.0.0.1:{port},preset=wekinator",
            "--midi-file",
            str(tmp_path / "m.mid"),
        ]
        assert main(argv) == 0
        got = drain(rx)
    finally:
        rx.close()
    assert len(got) >= 20 * 30 * 0.9  # one message per frame (30 Hz), nearly all received
    assert {(a, t) for a, t, _ in got} == {("/wek/inputs", "f" * 75)}
    moving = [v for _, _, v in got if any(v)]
    assert len(moving) > 0.9 * len(got)  # the dancer is on stage nearly all the time
    # A standing dancer's Head (inputs 9..11) is above the SpineBase (inputs 0..2).
    assert sum(v[10] > v[1] for v in moving) > 0.9 * len(moving)


@pytest.mark.skipif(
    shutil.which("oscdump") is None, reason="liblo's oscdump is not installed (apt install liblo-tools)"
)
def test_perform_events_reach_oscdump_as_the_events_file_says(tmp_path):
    port = free_udp_port()
    events = tmp_path / "ev.jsonl"
    dumped = tmp_path / "oscdump.txt"
    dump = start_oscdump(port, dumped)
    try:
        argv = [
            "--no-entry-points",
            "perform",
            "liminal",
            "--fast",
            "--duration",
            "60",
            "--events",
            str(events),
            "--view",
            f"osc:127.0.0.1:{port},events=1,scene=0",
            "--midi-file",
            str(tmp_path / "m.mid"),
        ]
        assert main(argv) == 0
        time.sleep(0.5)
    finally:
        dump.terminate()
        dump.wait(timeout=5)
    lines = [line.split(" ", 1)[1] if not line.startswith("/") else line for line in dumped.read_text().splitlines()]
    expected = [json.loads(line) for line in events.read_text().splitlines()]
    sections = [f'/kuatro/section s "{e["section"]}"' for e in expected if e["event"] == "section"]
    assert [line for line in lines if line.startswith("/kuatro/section")] == sections
    triggers = [line for line in lines if line.startswith("/kuatro/trigger sssifff ")]
    assert len(triggers) == sum(e["event"] == "trigger" for e in expected) > 0
    notes = [line for line in lines if line.startswith("/kuatro/note iififff ")]
    assert len(notes) == sum(e["event"] == "note" for e in expected) > 0
    assert all(
        line.split()[0]
        in (
            "/kuatro/section",
            "/kuatro/trigger",
            "/kuatro/note",
            "/kuatro/control",
            "/kuatro/transition",
            "/kuatro/end",
        )
        for line in lines
    )
    transitions = [line for line in lines if line.startswith("/kuatro/transition sss ")]
    assert len(transitions) == sum(e["event"] == "transition" for e in expected)
    ends = [line for line in lines if line.startswith("/kuatro/end ssi ")]
    assert len(ends) == 1 and lines[-1] == ends[0]  # the last word: a patch releases its voices
