"""The ``simulated`` sensor plugin: SPEC messages, 30 fps with skew, determinism, options."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from kuatro.clock import RealClock, VirtualClock
from kuatro.errors import ConfigError
from kuatro.registry import load_plugins
from kuatro.sim import SensorFaults, SimScene
from kuatro.sim.sensor import SimulatedSensor, scene_sensors
from kuatro.wire.osc import encode_message
from kuatro.wire.protocol import Hand, Joints, LostUser, NewUser, RegisterDevice, parse_client_message
from sim.sim_helpers import J


def _take(sensor: SimulatedSensor, frames: int, clock=None):
    return list(itertools.islice(sensor.captures(clock or VirtualClock(0.0)), frames))


def test_registered_as_a_plugin():
    plugins = load_plugins(entry_points=False)
    assert plugins.sensor("simulated") is SimulatedSensor
    assert SimulatedSensor.description


def test_options_from_the_command_line():
    sensor = SimulatedSensor("sensors=2,index=1,dancers=2,seed=3,noise_m=0.02,outlier_rate=0")
    assert sensor.client_id == "sim1"
    assert len(sensor.scene.poses) == 2 and sensor.scene.n_dancers == 2 and sensor.scene.seed == 3
    assert sensor.scene.faults.noise_m == 0.02 and sensor.scene.faults.outlier_rate == 0.0
    assert SimulatedSensor("layout=corridor,sensors=3,index=2").pose.position[0] > 6.0
    assert SimulatedSensor(client_id="stage-left").client_id == "stage-left"
    assert SimulatedSensor(seed=9).scene.seed == 9  # the run's --seed when the options give none


@pytest.mark.parametrize(
    "argument, message",
    [
        ("sensor=2", "did you mean 'sensors'"),
        ("sensors=2,index=2", "index 2"),
        ("dancers=many", "whole number"),
        ("layout=ring", "layout"),
        ("sensors", "key=value"),
    ],
)
def test_bad_options_name_the_problem(argument, message):
    with pytest.raises(ConfigError, match=message):
        SimulatedSensor(argument)


def test_captures_conform_to_the_spec():
    scene = SimScene.around(2, dancers=2, seed=3)
    captures = _take(SimulatedSensor.from_scene(scene, "sim1"), 30 * 40)
    first = captures[0].messages[0]
    assert first == ("/registerDevice", ("sim1", "simulated"))
    known: set[int] = set()
    kinds = set()
    for capture in captures:
        for address, args in capture.messages[1:] if capture is captures[0] else capture.messages:
            record = parse_client_message(address, args)  # raises on anything off-SPEC
            encode_message(address, args)
            assert not isinstance(record, RegisterDevice)
            assert record.client_id == "sim1"
            kinds.add(type(record))
            if isinstance(record, NewUser):
                assert record.user_id not in known and 0 <= record.user_id <= 5
                known.add(record.user_id)
            elif isinstance(record, LostUser):
                known.remove(record.user_id)
            else:
                assert record.user_id in known  # only users announced with /newUser
            if isinstance(record, Joints):
                assert 1 <= (record.confidence > 0).sum() <= 25
                assert set(np.unique(record.confidence[record.confidence > 0])) <= {0.5, 1.0}
    assert {NewUser, Joints, Hand} <= kinds


def test_same_seed_same_bytes_other_seed_other_bytes():
    def wire(seed: int, index: int = 0) -> list[bytes]:
        sensor = SimulatedSensor(f"sensors=2,index={index},dancers=2,seed={seed}")
        return [encode_message(a, args) for c in _take(sensor, 300) for a, args in c.messages]

    assert wire(4) == wire(4)
    assert wire(4) != wire(5)
    assert wire(4, 1) != wire(4, 0)


def test_separate_clients_see_the_same_dancers():
    a = SimulatedSensor("sensors=3,index=0,dancers=2,seed=7,noise_m=0.005,outlier_rate=0")
    b = SimulatedSensor("sensors=3,index=2,dancers=2,seed=7,noise_m=0.005,outlier_rate=0")
    np.testing.assert_array_equal(a.scene.truth(12.3), b.scene.truth(12.3))
    calibration = a.scene.true_calibration("sim0")
    # Both sensors' views of the same dancer land on the same stage point.
    spots = {}
    for sensor in (a, b):
        for capture in _take(sensor, 60):
            for address, args in capture.messages:
                record = parse_client_message(address, args)
                if isinstance(record, Joints) and record.confidence[J["SpineMid"]] == 1.0:
                    m = calibration.output_matrix(record.client_id)
                    spots.setdefault(record.client_id, []).append(
                        m[:3, :3] @ record.positions[J["SpineMid"]] + m[:3, 3]
                    )
    assert set(spots) == {"sim0", "sim2"}
    truth = a.scene.truth(1.5)[:, J["SpineMid"]]
    for points in spots.values():
        assert min(np.linalg.norm(truth - points[-1], axis=1)) < 0.15


def test_thirty_frames_a_second_with_skew_and_phase():
    scene = SimScene.around(3, dancers=1, seed=2)
    runs = {
        p.client_id: _take(SimulatedSensor.from_scene(scene, p.client_id), 300, VirtualClock(100.0))
        for p in scene.poses
    }
    phases = []
    for cid, caps in runs.items():
        sensor = SimulatedSensor.from_scene(scene, cid)
        t = np.array([c.t for c in caps])
        stamp = np.array([c.stamp for c in caps])
        assert t[0] >= 100.0 and np.all(np.diff(t) > 0)
        np.testing.assert_allclose(np.diff(stamp), 1 / 30, rtol=1e-9)  # periodic on the sensor's clock
        np.testing.assert_allclose(np.diff(t), 1 / 30 / (1 + sensor.clock_drift), rtol=1e-9)
        skew = stamp - t
        assert np.abs(skew).max() <= scene.faults.clock_offset_s + 1e-3
        assert np.ptp(skew) > 0  # it drifts
        phases.append(t[0] - 100.0)
    assert len(set(np.round(phases, 6))) == 3 and max(phases) < 1 / 30  # unsynchronised


def test_scene_time_starts_with_the_captures_under_any_clock():
    def messages(clock) -> list:
        return [c.messages for c in _take(SimulatedSensor("seed=3"), 45, clock)]

    assert messages(VirtualClock(0.0)) == messages(VirtualClock(12345.0)) == messages(RealClock())


def test_start_option_aligns_processes():
    # Started ten seconds after the agreed start, a client joins the performance in progress.
    late = _take(SimulatedSensor("seed=3,start=-10"), 45, VirtualClock(0.0))
    on_time = _take(SimulatedSensor("seed=3,start=0"), 45, VirtualClock(10.0))
    assert 0.0 <= late[0].t < 1 / 30
    assert [c.messages for c in late] == [c.messages for c in on_time]


def test_duration_ends_the_stream_and_says_goodbye():
    scene = SimScene.around(1, dancers=1, seed=1, faults=SensorFaults.perfect())
    captures = list(SimulatedSensor.from_scene(scene, "sim0", duration_s=2.0).captures(VirtualClock(0.0)))
    assert 59 <= len(captures) <= 62
    assert captures[-1].messages == (("/lostUser", ("sim0", 0)),)


def test_in_process_sensors_of_one_scene():
    scene = SimScene.corridor(3, dancers=1, seed=0)
    sensors = scene_sensors(scene)
    assert [s.client_id for s in sensors] == ["sim0", "sim1", "sim2"]
    assert SimulatedSensor.from_scene(scene, "sim1").pose == scene.pose("sim1")
    with pytest.raises(ConfigError, match="no simulated sensor 'k9'"):
        SimulatedSensor.from_scene(scene, "k9")
    calibration = scene.true_calibration("sim1")
    assert calibration.reference == "sim1"
    np.testing.assert_allclose(calibration.matrix("sim1"), np.eye(4))
    stage = calibration.stage
    assert stage is not None and math.isclose(stage[1, 3], scene.pose("sim1").height_m)


def test_corridor_neighbours_overlap_but_the_ends_never_do():
    scene = SimScene.corridor(3, dancers=2, seed=4)
    sees = []
    for t in np.arange(0.0, 600.0, 0.5):
        trunk = scene.truth(float(t))[:, [J["SpineBase"], J["SpineMid"], J["SpineShoulder"], J["Neck"], J["Head"]]]
        sees.append([scene.visible(p.client_id, trunk).sum(-1) >= 3 for p in scene.poses])
    sees = np.array(sees)  # (times, sensors, dancers)
    assert not (sees[:, 0] & sees[:, 2]).any()
    assert (sees[:, 0] & sees[:, 1]).any() and (sees[:, 1] & sees[:, 2]).any()
