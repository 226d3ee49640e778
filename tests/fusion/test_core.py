"""The fusion core: identity across sensors, grace periods, calibration, time alignment."""

from __future__ import annotations

import numpy as np

from bodies import body_at, joints, transform, yaw_matrix
from kuatro.calibration.file import CalibrationSet, SensorCalibration
from kuatro.fusion.core import CLOCK_DRIFT_ALLOWANCE, FusionCore


def feed(
    core: FusionCore, t: float, client: str, user: int, positions: np.ndarray, timetag: float | None = None
) -> None:
    core.receive(*joints(client, user, positions), timetag=timetag, arrival_t=t, sender="test")


def register(core: FusionCore, *clients: str) -> None:
    for c in clients:
        core.receive("/registerDevice", (c, "test"), timetag=None, arrival_t=0.0, sender="test")


def test_one_person_seen_by_two_sensors_is_one_user():
    core = FusionCore()
    register(core, "k1", "k2")
    rng = np.random.default_rng(0)
    news = []
    for i in range(60):
        t = i / 30
        body = body_at(0.02 * i, 2.0)
        feed(core, t, "k1", 0, body + rng.normal(scale=0.01, size=body.shape))
        feed(core, t, "k2", 4, body + rng.normal(scale=0.01, size=body.shape))
        frame = core.step(t)
        news += frame.new_users
        assert list(frame.user_ids) == [0]
        assert np.abs(frame.positions[0] - body).max() < 0.05
    assert news == [0]


def test_two_people_keep_their_ids_and_ids_are_never_reused():
    core = FusionCore(grace_s=1.0)
    register(core, "k1", "k2")
    events = []
    t = 0.0
    for i in range(90):  # two people walk towards each other and pass 0.7 m apart
        t = i / 30
        a, b = body_at(-1.5 + i / 30, 2.0), body_at(1.5 - i / 30, 2.7)
        feed(core, t, "k1", 0, a)
        feed(core, t, "k1", 1, b)
        feed(core, t, "k2", 1, a + 0.02)
        feed(core, t, "k2", 0, b - 0.02)
        f = core.step(t)
        events += [("new", u) for u in f.new_users] + [("lost", u) for u in f.lost_users]
        rows = {int(u): f.positions[i] for i, u in enumerate(f.user_ids)}
        assert np.abs(rows[0] - a).max() < 0.05 and np.abs(rows[1] - b).max() < 0.05
    assert events == [("new", 0), ("new", 1)]
    # person 1 drops out for half a second: same id when they come back
    for _ in range(15):
        t += 1 / 30
        feed(core, t, "k1", 0, a)
        f = core.step(t)
        assert set(f.lost_users) == set()
    t += 1 / 30
    feed(core, t, "k1", 0, a)
    feed(core, t, "k2", 5, b)  # a new client user id for the same body
    f = core.step(t)
    assert sorted(f.user_ids) == [0, 1] and not f.new_users
    # person 1 leaves for good: /lostUser once after the grace period, and a newcomer gets id 2
    lost = []
    for _ in range(45):
        t += 1 / 30
        feed(core, t, "k1", 0, a)
        lost += core.step(t).lost_users
    assert lost == [1]
    t += 1 / 30
    feed(core, t, "k1", 3, b)
    assert core.step(t).new_users == (2,)


def test_calibration_brings_sensors_into_the_reference_frame():
    m2 = yaw_matrix(120, (2.0, 0.1, 3.5))  # k2 → k1
    cal = CalibrationSet("k1", {"k1": SensorCalibration(np.eye(4)), "k2": SensorCalibration(m2)})
    core = FusionCore(cal)
    register(core, "k1", "k2")
    body = body_at(0.3, 2.5)
    seen_by_k2 = transform(body, np.linalg.inv(m2))
    feed(core, 0.0, "k1", 0, body)
    feed(core, 0.0, "k2", 0, seen_by_k2)
    f = core.step(0.0)
    assert len(f) == 1
    np.testing.assert_allclose(f.positions[0], body, atol=1e-9)


def test_stage_frame_is_applied_to_the_output():
    stage = np.eye(4)
    stage[1, 3] = 1.2  # the reference sensor stands 1.2 m above the floor
    core = FusionCore(CalibrationSet("k1", {"k1": SensorCalibration(np.eye(4))}, stage=stage))
    register(core, "k1")
    feed(core, 0.0, "k1", 0, body_at(0, 2) - [0, 1.2, 0])
    np.testing.assert_allclose(core.step(0.0).positions[0], body_at(0, 2))


def test_skewed_client_clocks_are_aligned_to_the_server_clock():
    core = FusionCore()
    register(core, "k1")
    for i in range(10):  # the client's clock is 1000 s behind; frames arrive 3-8 ms late
        t = i / 30
        feed(core, t + 0.003 + 0.005 * (i % 2), "k1", 0, body_at(0, 2), timetag=t - 1000.0)
    track = core.tracks[("k1", 0)]
    # the smallest delay seen (3 ms) is taken as the offset, allowed to drift 1 ms per second
    assert abs(track.t - (9 / 30 + 0.003)) < 5e-4
    assert len(core.step(9 / 30 + 0.01)) == 1


def test_unregistered_clients_and_bad_input_are_counted_not_fatal():
    core = FusionCore()
    feed(core, 0.0, "ghost", 0, body_at(0, 2))
    core.receive("/jointCoordinates", ("k1", 0, "Head", float("nan"), 0, 0, 1), timetag=None, arrival_t=0, sender="x")
    core.receive("/nonsense", (), timetag=None, arrival_t=0, sender="x")
    assert core.stats.bad == {"unregistered-client": 1, "non-finite": 1, "unknown-address": 1}
    register(core, "k1")
    feed(core, 0.0, "k1", 0, body_at(0, 2))
    assert len(core.step(0.0)) == 1


def test_view_registration_is_the_servers_business_not_the_cores():
    core = FusionCore()
    core.receive("/registerView", ("127.0.0.1", 9000), timetag=None, arrival_t=0.0, sender="127.0.0.1:5")
    assert core.stats.bad["view-message"] == 1
    assert not hasattr(core, "on_view_registration")


def test_the_clock_drift_allowance_is_per_second_not_per_skeleton():
    core = FusionCore()
    register(core, "k1")
    # Six bodies per frame at 30 Hz; the client's clock loses 2 ms per second, so every frame
    # arrives a little later than the offset says. The offset may follow by CLOCK_DRIFT_ALLOWANCE
    # (1 ms) per second of arrivals, whatever the number of skeletons in a frame.
    for i in range(8 * 30 + 1):
        t = i / 30
        for user in range(6):
            feed(core, t + 0.003, "k1", user, body_at(user, 2), timetag=t * (1 - 2e-3) - 1000.0)
    offset = core.clients["k1"].offset_s
    assert abs(offset - (1000.003 + CLOCK_DRIFT_ALLOWANCE * 8.0)) < 2e-4


def test_live_recalibration_is_stashed_and_restored():
    from kuatro.calibration.live import DriftMonitor

    calibration = CalibrationSet(sensors={"k1": SensorCalibration(np.eye(4))})
    monitor = DriftMonitor(calibration)
    core = FusionCore(calibration, monitor=monitor)
    register(core, "k1", "k2")
    assert core.live_recalibration
    core.live_recalibration = False
    assert not core.live_recalibration and core.monitor is None
    feed(core, 0.0, "k1", 0, body_at(0.0, 2.0))
    feed(core, 0.0, "k2", 0, body_at(0.0, 2.0))
    assert len(core.step(0.0)) == 1  # the step goes on without it
    moved = CalibrationSet(sensors={"k1": SensorCalibration(yaw_matrix(1.0, (0.0, 0.0, 0.0)))})
    core.set_calibration(moved)
    core.live_recalibration = True
    assert core.monitor is monitor and monitor.calibration is moved  # the same one, against what is in use
    assert len(core.step(0.1)) == 1
    bare = FusionCore(calibration)
    assert not bare.live_recalibration
    bare.live_recalibration = True  # none to restore: one of its own
    assert isinstance(bare.monitor, DriftMonitor) and bare.live_recalibration
    bare.live_recalibration = False
    assert bare.monitor is None
