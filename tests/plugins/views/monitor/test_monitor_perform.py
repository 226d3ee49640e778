"""The monitor under a performance (the piece's title, section, triggers; the rehearsal's three
simulated sensors and the dancer) and the ``--monitor`` option of both commands."""

from __future__ import annotations

import http.client
import json
import logging

import pytest

from kuatro.cli import main
from kuatro.clock import VirtualClock
from kuatro.commands.perform import simulated_scene
from kuatro.fusion.core import FusionCore
from kuatro.piece.loader import load_piece
from kuatro.piece.performance import Performance
from kuatro.plugins.views.monitor import MonitorView
from kuatro.registry import load_plugins
from kuatro.server.pipeline import Pipeline
from kuatro.sim.sensor import scene_sensors
from kuatro.viewhost import Show, ViewHost


def get_state(view: MonitorView) -> dict:
    conn = http.client.HTTPConnection(*view.httpd.server_address[:2], timeout=10)
    try:
        conn.request("GET", "/api/state")
        response = conn.getresponse()
        assert response.status == 200
        return json.loads(response.read())
    finally:
        conn.close()


def test_the_rehearsal_of_liminal_on_the_monitor():
    plugins = load_plugins(entry_points=False)
    piece = load_piece("liminal", plugins)
    scene = simulated_scene(piece, seed=0)
    clock = VirtualClock(0.0)
    core = FusionCore(scene.true_calibration())
    monitor = MonitorView("127.0.0.1:0", monotonic=clock.now)
    states: list[dict] = []

    def on_event(t: float, kind: str, fields: dict) -> None:
        if kind == "trigger":  # the loop is in here: what the page would read right now
            states.append(get_state(monitor))

    sensors = scene_sensors(scene, duration_s=40.0)
    performance = Performance(
        piece, views=[monitor], listeners=[on_event], strict=True, show=Show(core=core, clock=clock)
    )
    performance.run(Pipeline(core, sensors, clock, frame_hz=30.0).frames(40.0), clock, duration_s=40.0)
    assert len(states) >= 3
    last = states[-1]
    assert last["piece"]["title"] == "Liminal Space"
    assert last["piece"]["section"] and last["piece"]["t"] > 0
    assert last["piece"]["triggers"] and all(tr["gesture"] and tr["phrase"] for tr in last["piece"]["triggers"])
    assert [c["state"] for c in last["clients"]] == ["receiving"] * 3
    assert last["headline"] == {"online": 3, "registered": 3, "people": 1}
    (dancer,) = last["skeletons"]["fused"]
    joints = [j for j in dancer["joints"] if j is not None]
    assert len(joints) >= 20
    head = dancer["joints"][3]
    assert head is not None and 1.3 < head[1] < 2.0  # the head, above the stage floor (y up)
    assert last["stage"]["floor"] and {z["name"] for z in last["stage"]["zones"]} >= {"walks-to-the-threshold"}
    assert {v["client"] for v in last["skeletons"]["sensors"]} == {"sim0", "sim1", "sim2"}
    assert last["piece"]["last_notes"], "the notes the piece played reach the monitor"
    # the snapshots follow the show: later states have later times and more triggers
    assert states[0]["t"] < last["t"] and len(states[0]["piece"]["triggers"]) <= len(last["piece"]["triggers"])


def test_server_with_the_monitor_runs_and_stops(caplog):
    with caplog.at_level(logging.INFO, logger="kuatro.plugins.views.monitor"):
        assert main(["server", "--listen", "127.0.0.1:0", "--duration", "0.5", "--monitor", "127.0.0.1:0"]) == 0
    assert "monitor on http://127.0.0.1:" in caplog.text


@pytest.mark.parametrize(
    "address, message",
    [
        ("0.0.0.0:0", "beyond loopback"),
        ("127.0.0.1:http", "expected HOST:PORT"),
        ("70000", "port out of range"),
    ],
)
def test_bad_monitor_options_are_one_line(capsys, address, message):
    assert main(["server", "--listen", "127.0.0.1:0", "--duration", "0.2", "--monitor", address]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]


def test_perform_with_the_monitor(tmp_path, caplog):
    argv = [
        "perform",
        "liminal",
        "--fast",
        "--duration",
        "3",
        "--monitor",
        "127.0.0.1:0",
        "--midi-file",
        str(tmp_path / "m.mid"),
    ]
    with caplog.at_level(logging.INFO, logger="kuatro.plugins.views.monitor"):
        assert main(argv) == 0
    assert "monitor on http://127.0.0.1:" in caplog.text


def test_a_spatial_views_speakers_and_sources_reach_the_monitor(udp_peer):
    from kuatro.testing.frames import FrameBuilder

    plugins = load_plugins(entry_points=False)
    spatial = plugins.view("spatial")(
        options={"speakers": "quad", "output": "gains", "target": f"127.0.0.1:{udp_peer.address[1]}"}
    )
    clock = VirtualClock(0.0)
    monitor = MonitorView("127.0.0.1:0", monotonic=clock.now)
    with ViewHost([spatial, monitor], strict=True, show=Show(core=FusionCore(), clock=clock)) as host:
        for frame in FrameBuilder(seed=2).scene(1.0, people=2):
            clock.sleep_until(frame.t)
            host.update(frame)
            host.tick(frame.t)
        state = get_state(monitor)
    names = [s["name"] for s in state["stage"]["speakers"]]
    assert len(names) == 4 and all(len(s["position"]) == 3 for s in state["stage"]["speakers"])
    assert names == list(spatial.layout.names)
    people = [s for s in state["sound_sources"] if s["kind"] == "person"]
    assert people and all(len(s["position"]) == 3 for s in people)


def test_the_monitor_names_the_views_in_process_where_they_send_the_notes_and_a_simulated_residual():
    """Issue 20: ``/api/state`` lists the in-process views (with the MIDI destination), notes
    are names, and a simulated sensor's residual is the scene's truth, not a measured 0 mm."""
    from kuatro.music.pitch import parse_pitch
    from kuatro.plugins.views.midi import MidiView
    from kuatro.plugins.views.monitor.state import residual_words

    plugins = load_plugins(entry_points=False)
    piece = load_piece("liminal", plugins)
    scene = simulated_scene(piece, seed=0)
    clock = VirtualClock(0.0)
    core = FusionCore(scene.true_calibration())
    monitor = MonitorView("127.0.0.1:0", monotonic=clock.now)
    midi = MidiView(options={"file": "unused.mid"})
    midi.close = lambda: None  # type: ignore[method-assign]  # nothing to write for this test
    states: list[dict] = []
    performance = Performance(
        piece,
        views=[midi, monitor],
        strict=True,
        show=Show(core=core, clock=clock),
        listeners=[lambda t, kind, f: states.append(get_state(monitor)) if kind == "trigger" else None],
    )
    performance.run(
        Pipeline(core, scene_sensors(scene, duration_s=12.0), clock, frame_hz=30.0).frames(12.0), clock, duration_s=12.0
    )
    last = states[-1]
    (listed,) = [v for v in last["views"] if v["address"] == "in-process"]
    assert listed["name"] == "midi" and listed["destination"] == "file unused.mid"
    assert all(c["rms_note"] == "exact (simulated)" for c in last["clients"] if not c["reference"])
    notes = last["piece"]["last_notes"]
    assert notes and all(parse_pitch(n["name"]) == n["pitch"] for n in notes)
    assert residual_words("kabsch", 0.0451) == {"rms_before_m": 0.0451}  # after a calibration: the same data, before
