"""The fusion core's track table (``kuatro.fusion.tracks``): rows come and go, grow past their first
capacity."""

from __future__ import annotations

import numpy as np

from bodies import body_at
from kuatro.calibration.file import CalibrationSet, SensorCalibration
from kuatro.fusion.core import FusionCore, SkeletonIn
from kuatro.fusion.tracks import TrackTable

SENDER = "127.0.0.1:9000"


def _core(clients: int = 3) -> FusionCore:
    cal = CalibrationSet("k0", {f"k{c}": SensorCalibration(np.eye(4)) for c in range(clients)})
    core = FusionCore(cal, max_bodies={"test": 3})
    for c in range(clients):
        core.receive("/registerDevice", (f"k{c}", "test"), timetag=None, arrival_t=float("nan"), sender=SENDER)
    return core


def test_rows_are_reused_and_the_table_grows_keeping_its_rows_and_order():
    table = TrackTable(capacity=2)
    rows = [table.add(("a", u), np.eye(4)) for u in range(3)]  # the third grows the table
    table.positions[rows[0]] = 1.0
    assert table.positions.shape[0] >= 3 and len(set(rows)) == 3
    assert (table.positions[rows[0]] == 1.0).all()
    assert table.remove(("a", 1)) and not table.remove(("a", 1))
    again = table.add(("a", 1), np.eye(4))
    assert np.isnan(table.positions[again]).all() and np.isnan(table.t[again])  # a fresh row
    keys, order = table.order()
    assert keys == [("a", 0), ("a", 2), ("a", 1)]  # the order the tracks appeared in
    assert order.tolist() == [table.row[k] for k in keys]
    assert table.per_client == {"a": 3}


def test_more_tracks_than_the_first_capacity_are_all_fused():
    core = _core(0)
    cal = {f"k{c}": SensorCalibration(np.eye(4)) for c in range(30)}
    core.set_calibration(CalibrationSet("k0", cal))
    for c in range(30):
        core.receive("/registerDevice", (f"k{c}", "test"), timetag=None, arrival_t=float("nan"), sender=SENDER)
    for c in range(30):
        for u in range(3):  # 90 tracks of 3 people far apart
            body = body_at(3.0 * u, 2.0)
            core.receive_skeleton(SkeletonIn(f"k{c}", u, body, np.ones(25), None, 0.0, SENDER))
    frame = core.step(0.0)
    assert len(core.tracks) == 90 and len(frame) == 3
    for u in range(3):
        np.testing.assert_allclose(frame.positions[u], body_at(3.0 * u, 2.0), atol=1e-12)
