"""The whole data path over real UDP sockets on loopback: simulated sensors → clients → server →
a view, checked against the simulator's ground truth."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import UdpPeer, free_udp_port, wait_until_listening
from kuatro.calibration.file import CalibrationSet
from kuatro.client import SensorClient
from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.server.pipeline import TimeMerger
from kuatro.server.server import FusionServer
from kuatro.sim.choreography import Choreography, leave, raise_hand, walk_to
from kuatro.sim.scene import SimScene
from kuatro.sim.sensor import SimulatedSensor
from kuatro.skeleton import JOINT_INDEX

LEAVE_AT = 6.0


def two_dancers_two_sensors(seed: int = 3) -> SimScene:
    a = Choreography([raise_hand("left", at=1.0, hold=1.0), walk_to((-0.6, 0.3), at=2.5), leave(at=LEAVE_AT)])
    b = Choreography([walk_to((0.7, -0.2), at=1.0), raise_hand("right", at=3.0), leave(at=LEAVE_AT + 0.5)])
    return SimScene.around(2, radius_m=3.0, dancers=[a, b], seed=seed)


def run_over_loopback(scene: SimScene, calibration: CalibrationSet, view: UdpPeer, seconds: float):
    """Drive clients, server and view on one virtual clock; the datagrams cross real sockets."""
    clock = VirtualClock(1_000.0)
    server = FusionServer(FusionCore(calibration), ("127.0.0.1", 0), views=[view.address], clock=clock)
    clients = [SensorClient(SimulatedSensor.from_scene(scene, pose.client_id), server.address) for pose in scene.poses]
    merger = TimeMerger([c.sensor.captures(clock) for c in clients])
    start = clock.now()
    received: list[tuple[float, object]] = []
    truth_at: dict[float, np.ndarray] = {}
    try:
        for k in range(1, int(seconds * 60)):
            t = start + k / 60
            clock.sleep_until(t)
            for i, capture in merger.pop_due_indexed(t):
                clients[i].send(capture)  # arrives "at once", as on a quiet network
                sent = sum(c.sender.sent for c in clients)
                deadline = time.monotonic() + 2.0
                while server.datagrams < sent and time.monotonic() < deadline:
                    server.drain(now=capture.t)
            frame = server.step()
            truth_at[frame.t] = scene.truth(frame.t - start)
            received += [(frame.t, m) for m in view.messages(timeout=0.05 if len(frame) else 0.0)]
    finally:
        server.close()
        for c in clients:
            c.close()
    return received, truth_at, server


@pytest.fixture(scope="module")
def performance():
    scene = two_dancers_two_sensors()
    view = UdpPeer()
    try:
        yield scene, *run_over_loopback(scene, scene.true_calibration("sim0"), view, seconds=LEAVE_AT + 6.0)
    finally:
        view.close()


def test_the_view_sees_exactly_two_users_each_announced_once(performance):
    _, received, _, server = performance
    new = [m.args[0] for _, m in received if m.address == "/newUser"]
    assert sorted(new) == [0, 1]
    ids = {m.args[0] for _, m in received if m.address == "/jointCoordinates"}
    assert ids == {0, 1}
    assert sum(server.core.stats.bad.values()) == 0


def test_fused_joints_are_within_noise_of_the_ground_truth(performance):
    _, received, truth_at, _ = performance
    errors = []
    for t, m in received:
        if m.address != "/jointCoordinates" or t - 1_000.0 > LEAVE_AT - 0.5:
            continue
        args = m.args[1:]
        names = args[0::5]
        xyz = np.array([args[1::5], args[2::5], args[3::5]]).T
        conf = np.array(args[4::5])
        truth = truth_at[t]
        joint = np.array([JOINT_INDEX[n] for n in names])
        # which dancer this user is: the nearest in the trunk
        d = [np.linalg.norm(xyz - truth[i][joint], axis=1).mean() for i in range(len(truth))]
        err = np.linalg.norm(xyz - truth[int(np.argmin(d))][joint], axis=1)
        errors.append(err[conf == 1.0])
    errors = np.concatenate(errors)
    # sensors report 1 cm noise per axis, inferred joints and gross outliers now and then
    assert np.median(errors) < 0.03, np.median(errors)
    assert np.percentile(errors, 90) < 0.08, np.percentile(errors, 90)


def test_lost_user_once_each_after_the_dancers_leave(performance):
    _, received, _, _ = performance
    lost = [(t - 1_000.0, m.args[0]) for t, m in received if m.address == "/lostUser"]
    assert sorted(uid for _, uid in lost) == [0, 1]
    assert all(t > LEAVE_AT for t, _ in lost)
    for t, uid in lost:  # after the grace period (1 s) without any sensor seeing them
        last_seen = max(tj for tj, m in received if m.address == "/jointCoordinates" and m.args[0] == uid)
        assert t >= last_seen - 1_000.0 + 0.9


@pytest.mark.slow
def test_kuatro_client_processes_and_server_process(tmp_path):
    """The commands themselves in real time: two `kuatro client` processes watching two dancers,
    `kuatro server` with the true calibration, a loopback view."""
    scene = SimScene.around(2, 3.0, 2, 5)
    calibration = tmp_path / "room.yaml"
    scene.true_calibration("sim0").save(calibration)
    port = free_udp_port()
    view = UdpPeer()
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "kuatro",
            "server",
            "--listen",
            f"127.0.0.1:{port}",
            "--calibration",
            str(calibration),
            "--view",
            f"127.0.0.1:{view.address[1]}",
            "--duration",
            "9",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until_listening(server)
        start = time.time() + 1.5  # scene time 0 for both clients, once they have started
        clients = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "kuatro",
                    "client",
                    "--server",
                    f"127.0.0.1:{port}",
                    "--sensor",
                    f"simulated:sensors=2,index={i},dancers=2,seed=5,start={start},duration_s=4",
                ],
                stderr=subprocess.DEVNULL,
            )
            for i in range(2)
        ]
        for c in clients:
            assert c.wait(30) == 0
        messages = []
        deadline = time.time() + 3.0  # grace period after the clients stop
        while time.time() < deadline:
            messages += view.messages(timeout=0.2)
    finally:
        server.terminate()
        server.wait(10)
        view.close()
    new = [m.args[0] for m in messages if m.address == "/newUser"]
    lost = [m.args[0] for m in messages if m.address == "/lostUser"]
    assert sorted(new) == [0, 1], new
    assert sorted(lost) == [0, 1], lost
