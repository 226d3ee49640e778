"""The in-process pipeline (``kuatro.server.pipeline``): sensors' body frames through the core's
doors to scene frames under a virtual clock — against the simulator's ground truth, with a
sensor that ends, one that sends a bad frame and one that speaks for several clients."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np

from bodies import body_at
from kuatro.bodyframe import BodyFrame
from kuatro.clock import Clock, VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.sensor import Sensor
from kuatro.server.pipeline import Pipeline, TimeMerger, deliver, register
from kuatro.sim import SimScene, scene_sensors
from kuatro.skeleton import N_JOINTS


def test_the_fused_scene_follows_the_dancers():
    scene = SimScene.around(4, 3.0, 3, seed=2)
    core = FusionCore(scene.true_calibration("sim0"))
    frames = list(Pipeline(core, scene_sensors(scene, duration_s=4.0), VirtualClock(0.0)).frames(4.0))
    assert len(frames) == 120 and [f.t for f in frames[:2]] == [1 / 30, 2 / 30]
    errors = []
    for f in frames[30:]:  # once everyone is in
        assert len(f) == 3
        truth = scene.truth(f.t)
        for pos, conf in zip(f.positions, f.confidence):
            tracked = conf == 1.0
            d = np.linalg.norm(pos[None, tracked] - truth[:, tracked], axis=2)  # (dancers, joints)
            errors.append(d[np.argmin(d.mean(axis=1))])
    assert {pid for f in frames for pid in f.new_users} == {0, 1, 2}
    assert np.median(np.concatenate(errors)) < 0.05  # metres
    assert core.stats.frames_in == core.clients["sim0"].frames + sum(core.clients[f"sim{i}"].frames for i in (1, 2, 3))
    assert not core.stats.bad


class Scripted(Sensor):
    """A sensor that yields the frames it is given, and counts its closes."""

    name = "scripted"

    def __init__(self, client_id: str, frames: list[BodyFrame], *, fail_close: bool = False) -> None:
        super().__init__(client_id=client_id)
        self.script, self.fail_close, self.closed = frames, fail_close, 0

    def _frames(self, clock: Clock) -> Iterator[BodyFrame]:
        yield from self.script

    def close(self) -> None:
        self.closed += 1
        if self.fail_close:
            raise RuntimeError("the cable is out")


def one(t: float, x: float, uid: int = 0) -> BodyFrame:
    return BodyFrame.of(t, [uid], body_at(x, 2.0)[None], np.ones((1, N_JOINTS)))


def test_the_pipeline_ends_with_its_sensors_and_closes_every_one():
    a = Scripted("a", [one(k / 30, 0.0) for k in range(1, 11)], fail_close=True)
    b = Scripted("b", [one(k / 30, 1.5) for k in range(1, 21)])
    frames = list(Pipeline(FusionCore(), [a, b], VirtualClock(0.0)).frames(10.0))
    assert len(frames) == 20  # the last sensor's last frame, then the end: not ten seconds
    assert a.closed == b.closed == 1  # one failing close does not skip the others
    assert [len(f) for f in frames[:10]] == [2] * 10


def test_a_bad_frame_is_refused_and_the_show_goes_on():
    good = [one(k / 30, 0.0) for k in range(1, 31)]
    bad = dataclasses.replace(good[9], confidence=np.full((1, N_JOINTS), 2.0))
    core = FusionCore()
    frames = list(Pipeline(core, [Scripted("a", good[:9] + [bad] + good[10:])], VirtualClock(0.0)).frames(1.0))
    assert core.stats.bad == {"bad-confidence": 1}
    assert all(len(f) == 1 for f in frames) and {pid for f in frames for pid in f.new_users} == {0}
    assert core.clients["a"].frames == 29


def test_frames_that_name_their_client_register_each_client():
    frames = [dataclasses.replace(one(k / 30, 1.5 * (k % 2), uid=0), client_id=f"cam{k % 2}") for k in range(1, 31)]
    core = FusionCore()
    out = list(Pipeline(core, [Scripted("master", frames)], VirtualClock(0.0)).frames(1.0))
    assert set(core.clients) == {"cam0", "cam1"} and {c.sensor_type for c in core.clients.values()} == {"scripted"}
    assert len(out[-1]) == 2


def test_delivering_a_frame_is_sending_its_messages():
    """``deliver`` and the messages ``kuatro.wire.client`` makes of the same frames give the core
    the same tracks and the same counts: the in-process door is the wire's."""
    scene = SimScene.around(3, 3.0, 2, seed=4)
    direct, wire = FusionCore(scene.true_calibration()), FusionCore(scene.true_calibration())
    clock = VirtualClock(0.0)
    sensors = scene_sensors(scene, duration_s=2.0)
    for sensor in sensors:
        register(direct, sensor.client_id, sensor.device_type(sensor.client_id))
    encoders = TimeMerger([s.captures(VirtualClock(0.0)) for s in scene_sensors(scene, duration_s=2.0)])
    merger = TimeMerger([s.frames(clock) for s in sensors])
    for k in range(1, 60):
        t = k / 30
        clock.sleep_until(t)
        for i, f in merger.pop_due_indexed(t):
            deliver(direct, sensors[i].client_id, f)
        for capture in encoders.pop_due(t):
            for address, args in capture.messages:
                wire.receive(address, args, timetag=capture.timetag, arrival_t=capture.t)
        assert set(direct.tracks) == set(wire.tracks)
        a, b = direct.step(t), wire.step(t)
        assert list(a.user_ids) == list(b.user_ids)
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-5)  # OSC floats are 32-bit
    assert direct.stats.frames_in == wire.stats.frames_in > 0
    assert {c: s.frames for c, s in direct.clients.items()} == {c: s.frames for c, s in wire.clients.items()}
