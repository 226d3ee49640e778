"""The monitor's timeline (issue 22): the planned and the actual section starts, the triggers,
the mappings' values and the parts' moves of a real ``--fast`` performance, in ``/api/state``."""

from __future__ import annotations

from pathlib import Path

from commands.test_perform_timeline import PLANNED
from kuatro.clock import VirtualClock
from kuatro.commands.perform import simulated_scene
from kuatro.fusion.core import FusionCore
from kuatro.piece.loader import load_piece
from kuatro.piece.performance import Performance
from kuatro.plugins.views.monitor import MonitorView
from kuatro.plugins.views.monitor.timeline import MAX_POINTS, MAX_TRIGGERS, LiveTimeline, timeline_state
from kuatro.registry import load_plugins
from kuatro.server.pipeline import Pipeline
from kuatro.sim.sensor import scene_sensors
from kuatro.viewhost import Show
from tests.plugins.views.monitor.test_monitor_perform import get_state


def perform_with_the_monitor(script: Path, seconds: float, **options) -> list[dict]:
    """A ``--fast`` rehearsal of ``script`` with the monitor hosted; the page's state at every
    trigger and at the end."""
    plugins = load_plugins(entry_points=False)
    piece = load_piece(str(script), plugins)
    scene = simulated_scene(piece, seed=0)
    clock = VirtualClock(0.0)
    core = FusionCore(scene.true_calibration())
    monitor = MonitorView("127.0.0.1:0", options=options, monotonic=clock.now)
    states: list[dict] = []

    def on_event(t: float, kind: str, fields: dict) -> None:
        if kind in ("trigger", "end"):  # the loop is in here: what the page would read right now
            monitor._publish(force=True)
            states.append(get_state(monitor))

    performance = Performance(
        piece, views=[monitor], listeners=[on_event], strict=True, show=Show(core=core, clock=clock)
    )
    sensors = scene_sensors(scene, duration_s=seconds)
    performance.run(Pipeline(core, sensors, clock, frame_hz=30.0).frames(seconds), clock, duration_s=seconds)
    return states


def test_the_timeline_of_a_fast_performance_reaches_the_page(tmp_path: Path) -> None:
    script = tmp_path / "planned.py"
    script.write_text(PLANNED)
    states = perform_with_the_monitor(script, 16.0)
    assert len(states) >= 3
    last = states[-1]["timeline"]
    assert last["sections"] == ["one", "two"]
    planned = [p["section"] for p in last["planned"]]
    assert planned == ["one", "two"] and last["planned"][0]["t"] == 0.0
    assert [p["section"] for p in last["played"]] == ["one", "two"]
    assert last["played"][1]["t"] > last["played"][0]["t"]
    assert last["triggers"] and all(tr["gesture"] == "left-up" and tr["phrase"] == "a" for tr in last["triggers"])
    assert {tr["section"] for tr in last["triggers"]} == {"one", "two"}
    assert all(isinstance(tr["person"], (int, type(None))) for tr in last["triggers"])
    (reach,) = last["controls"].values()
    assert set(last["controls"]) == {"reach"} and 2 <= len(reach) <= MAX_POINTS + 1
    assert all(0 <= level <= 1 for _, level in reach) and reach[-1][0] <= last["t"]
    (moves,) = last["parts"]
    assert [m["move"] for m in moves] == ["raise hand"] * 3 and moves[0]["at"] == 1.0
    # the timeline grows with the show: an earlier snapshot saw fewer triggers
    first = states[0]["timeline"]
    assert len(first["triggers"]) < len(last["triggers"]) and first["t"] < last["t"]


def test_the_monitor_under_the_server_has_no_timeline() -> None:
    clock = VirtualClock(0.0)
    monitor = MonitorView("127.0.0.1:0", monotonic=clock.now)
    from kuatro.viewhost import ViewHost

    with ViewHost([monitor], strict=True, show=Show(core=FusionCore(), clock=clock)) as host:
        host.tick(0.1)
        assert get_state(monitor)["timeline"] is None


def test_the_live_timeline_keeps_bounded_memory() -> None:
    record = LiveTimeline(window_s=10.0)
    for k in range(20_000):
        t = k / 30.0
        record(t, "control", {"name": "reach", "level": (k % 100) / 100})
        if k % 7 == 0:
            record(t, "trigger", {"section": "one", "gesture": "g", "phrase": f"p{k}", "person": 1})
    values = record.controls["reach"]
    assert values[0][0] >= values[-1][0] - 10.0 * 1.25 - 1e-9
    assert len(record.triggers) == len(record.phrases) <= MAX_TRIGGERS
    assert record.phrases[-1] == f"p{19999 - 19999 % 7}"  # the newest kept, in step with its trigger
    plan = {"sections": [], "planned": [], "planned_end": None, "parts": []}
    state = timeline_state(record, plan, now=values[-1][0])
    (line,) = state["controls"].values()
    assert len(line) <= MAX_POINTS + 1 and line[0][0] >= values[-1][0] - 10.0 - 0.1
    assert line[-1] == [round(values[-1][0], 2), round(values[-1][1], 3)]
    assert len(state["triggers"]) == len(record.triggers) and state["triggers"][-1]["phrase"] == record.phrases[-1]


def test_a_bad_timeline_window_is_named() -> None:
    import pytest

    from kuatro.errors import ConfigError

    with pytest.raises(ConfigError, match="timeline_s: between 5 and 600 seconds"):
        MonitorView("127.0.0.1:0,timeline_s=1")
