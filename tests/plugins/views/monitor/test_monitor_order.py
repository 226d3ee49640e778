"""The monitor numbers people left to right as the audience sees them, as the terminal display
does (issue 19): ``/api/state``'s ``left_to_right``, against the simulator's truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kuatro.clock import VirtualClock
from kuatro.commands.perform import simulated_scene
from kuatro.fusion.core import FusionCore
from kuatro.piece.loader import load_piece
from kuatro.piece.performance import Performance
from kuatro.plugins.views.monitor import MonitorView
from kuatro.plugins.views.monitor.state import left_to_right
from kuatro.registry import load_plugins
from kuatro.server.pipeline import Pipeline
from kuatro.sim.sensor import scene_sensors
from kuatro.skeleton import JOINT_INDEX
from kuatro.viewhost import Show
from tests.plugins.views.monitor.test_monitor_perform import get_state

# Two dancers who change sides: the audience's left (+x) is dancer 1's at first, then dancer 0's.
SIDES = Path(__file__).with_name("sides_piece.py")


def test_left_to_right_is_the_audiences_order():
    people = [
        {"id": 0, "position": [-0.5, 1.0, 0.0]},
        {"id": 4, "position": None},
        {"id": 2, "position": [1.2, 1.0, 0.3]},
        {"id": 3, "position": [1.2, 0.9, -0.3]},
    ]
    assert left_to_right(people) == [2, 3, 0]  # larger x first, ties as listed, no position left out
    assert left_to_right([]) == []


def test_the_monitor_shows_the_order_the_terminal_shows():
    plugins = load_plugins(entry_points=False)
    piece = load_piece(str(SIDES), plugins)
    scene = simulated_scene(piece, seed=2)
    clock = VirtualClock(0.0)
    core = FusionCore(scene.true_calibration())
    core.identity.cast(2)  # as kuatro perform casts the parts: part k is person(k)
    monitor = MonitorView("127.0.0.1:0", monotonic=clock.now)
    performance = Performance(piece, views=[monitor], strict=True, show=Show(core=core, clock=clock))
    performance.tracker.cast(2)
    frames = Pipeline(core, scene_sensors(scene, duration_s=14.0), clock, frame_hz=30.0).frames(14.0)
    orders: list[list[int]] = []
    performance.begin(clock.now())
    try:
        for k, frame in enumerate(frames):
            performance.step(frame)
            if k % 10 or len(frame.user_ids) < 2:
                continue
            state = get_state(monitor)
            shown = state["left_to_right"]
            assert shown == left_to_right(state["people"])
            truth = scene.truth(state["t"])[:, JOINT_INDEX["SpineBase"], 0]
            if abs(truth[0] - truth[1]) < 0.3:
                continue  # side by side: either order is right
            assert shown == performance.status.left_to_right  # the terminal's "left to right: ..."
            assert shown == [int(i) for i in np.argsort(-truth)]  # part k is person k: the truth's order
            orders.append(shown)
    finally:
        performance.finish(clock.now(), "frames")
    assert [1, 0] in orders and [0, 1] in orders  # both orders were seen, and shown
    assert orders.index([0, 1]) > orders.index([1, 0])  # dancer 0 crossed to the audience's left
