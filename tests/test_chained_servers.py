"""Servers that chain (SPEC §10): two room servers, each with its own sensor, send their views to
``osc-in:format=kuatro`` clients of a building server. One dancer walks the corridor where the
rooms' views overlap, and stays one person at the building level. Real processes, real loopback
sockets, real time."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import UdpPeer, free_udp_port, wait_until_listening
from kuatro.calibration.file import CalibrationSet, SensorCalibration
from kuatro.sim.scene import SimScene


def _server(port: int, calibration, view_port: int, seconds: float) -> subprocess.Popen[str]:
    p = subprocess.Popen(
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
            f"127.0.0.1:{view_port}",
            "--duration",
            str(seconds),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_until_listening(p, "a server")
    return p


@pytest.mark.slow
def test_one_dancer_is_one_building_person_across_two_rooms(tmp_path):
    seed = 4
    scene = SimScene.corridor(2, 3.2, 1, seed)
    truth = scene.true_calibration("sim0")
    rooms = {}
    for room, sensor in (("room-a", "sim0"), ("room-b", "sim1")):
        path = tmp_path / f"{room}.yaml"
        CalibrationSet(reference=sensor, sensors={sensor: SensorCalibration(np.eye(4))}).save(path)
        rooms[room] = path
    building = tmp_path / "building.yaml"
    CalibrationSet(
        reference="room-a",
        sensors={"room-a": SensorCalibration(np.eye(4)), "room-b": SensorCalibration(truth.matrix("sim1"))},
    ).save(building)
    view = UdpPeer()
    b_port, a_port, r_port = free_udp_port(), free_udp_port(), free_udp_port()
    bridge = {"room-a": free_udp_port(), "room-b": free_udp_port()}
    procs: list[subprocess.Popen] = []
    try:
        procs.append(_server(b_port, building, view.address[1], 60))
        for room, port in (("room-a", a_port), ("room-b", r_port)):
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "kuatro",
                        "client",
                        "--id",
                        room,
                        "--server",
                        f"127.0.0.1:{b_port}",
                        "--duration",
                        "50",
                        "--sensor",
                        f"osc-in:format=kuatro,listen=127.0.0.1:{bridge[room]}",
                    ],
                    stderr=subprocess.DEVNULL,
                )
            )
            procs.append(_server(port, rooms[room], bridge[room], 50))
        time.sleep(1.0)  # the bridges listen
        start = time.time() + 1.0
        sims = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "kuatro",
                    "client",
                    "--server",
                    f"127.0.0.1:{port}",
                    "--sensor",
                    f"simulated:sensors=2,index={i},layout=corridor,dancers=1,seed={seed},start={start},duration_s=8",
                ],
                stderr=subprocess.DEVNULL,
            )
            for i, port in enumerate((a_port, r_port))
        ]
        messages = []
        while any(p.poll() is None for p in sims):
            messages += view.messages(timeout=0.2)
        deadline = time.time() + 2.0
        while time.time() < deadline:
            messages += view.messages(timeout=0.2)
        assert [p.returncode for p in sims] == [0, 0]
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)
        view.close()
    new = [m.args[0] for m in messages if m.address == "/newUser"]
    joints = [m for m in messages if m.address == "/jointCoordinates"]
    assert len(joints) > 30, "the building server fused (almost) nothing"
    assert len(new) == 1, f"one dancer became {len(new)} building-level people: {new}"
    assert {m.args[0] for m in joints} == set(new)
