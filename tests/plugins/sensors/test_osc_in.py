"""The ``osc-in`` sensor: golden datagrams written from each tool's public source, the frame
assembly, bad input, and real loopback sockets with python-osc and liblo's ``oscsend`` as the
senders.

Sources of the golden messages:
- KinectV2-OSC: microcosm/KinectV2-OSC ``Model/Network/MessageBuilder.cs`` (``BuildJointMessage``:
  ``/bodies/{TrackingId}/joints/{JointType}`` x, y, z, ``TrackingState.ToString()``;
  ``BuildHandMessage``: ``/bodies/{id}/hands/{Left|Right}`` state, confidence) and
  ``Model/Network/BodySender.cs`` (every joint, then the left hand, then the right).
- OSCeleton: Sensebloom/OSCeleton ``README.md`` ("/joint" type tag "sifff", "/new_user",
  "/lost_user" "i") and ``OSCeleton/OSCeleton.cpp`` (``jointPos``: x = (1280 − X)/2560,
  y = (1280 − Y)/2560, z = Z·7.8125/10000; one bundle per user).
- OSCeleton-KinectSDK2: Zillode/OSCeleton-KinectSDK2 ``TrackingInformation.cs``
  (``/osceleton2/joint`` name, sensorId, user, x·1000, −y·1000, z·1000, confidence, time as a double).
"""

from __future__ import annotations

import shutil
import subprocess
import time

import numpy as np
import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.udp_client import SimpleUDPClient

from kuatro.clock import RealClock
from kuatro.errors import ConfigError
from kuatro.plugins.sensors.osc_in import Assembler, OscInSensor
from kuatro.skeleton import JOINT_INDEX, JOINTS, HandState
from kuatro.testing import check_sensor

J = JOINT_INDEX


def msg(address: str, *args: object) -> bytes:
    b = OscMessageBuilder(address)
    for a in args:
        b.add_arg(a)
    return b.build().dgram


def kinectv2_osc_body(tracking_id: int, offset: float = 0.0) -> list[bytes]:
    """What BodySender.Send(body) sends for one tracked body: 25 joints, then both hands."""
    out = []
    for k, name in enumerate(JOINTS):
        state = "Inferred" if name == "FootLeft" else "Tracked"
        out.append(msg(f"/bodies/{tracking_id}/joints/{name}", 0.01 * k + offset, 0.5 - 0.02 * k, 2.5, state))
    out.append(msg(f"/bodies/{tracking_id}/hands/Left", "Open", "High"))
    out.append(msg(f"/bodies/{tracking_id}/hands/Right", "Lasso", "Low"))
    return out


def test_kinectv2_osc_golden_frame():
    asm = Assembler("kinectv2-osc")
    for d in kinectv2_osc_body(72057594037929000):
        asm.feed(d, 1.0)
    assert asm.poll(1.0) == (True, False)
    frame = asm.frame(1.0)
    assert frame.ids.tolist() == [0]
    assert np.allclose(frame.positions[0, :, 0], 0.01 * np.arange(25), atol=1e-6)
    assert np.allclose(frame.positions[0, :, 2], 2.5)
    assert frame.confidence[0, J["FootLeft"]] == 0.5 and frame.confidence[0, J["Head"]] == 1.0
    assert frame.hands[0].tolist() == [HandState.OPEN, HandState.LASSO]


def test_kinectv2_osc_two_bodies_keep_their_ids_and_a_silent_one_is_lost():
    asm = Assembler("kinectv2-osc", lost_after_s=0.5)
    for t in (0.0, 0.033, 0.066):
        for d in kinectv2_osc_body(11, 0.0) + kinectv2_osc_body(22, 1.0):
            asm.feed(d, t)
        asm.poll(t)
        frame = asm.frame(t)
        assert frame.ids.tolist() == [0, 1]
        assert np.isfinite(frame.positions).all()
    for d in kinectv2_osc_body(22, 1.0):  # body 11 falls silent
        asm.feed(d, 0.4)
    asm.poll(0.4)
    assert asm.frame(0.4).ids.tolist() == [0, 1]
    for d in kinectv2_osc_body(22, 1.0):
        asm.feed(d, 0.6)
    assert asm.poll(0.6) == (True, True)
    frame = asm.frame(0.6)
    assert frame.ids.tolist() == [1]
    assert frame.positions[0, 0, 0] == pytest.approx(1.0)


def test_a_joint_sent_again_ends_the_frame_and_a_quiet_gap_ends_a_partial_one():
    asm = Assembler("kinectv2-osc", frame_gap_s=0.01)
    joints = kinectv2_osc_body(5)[:25]
    for d in joints[:10]:
        asm.feed(d, 0.0)
    assert asm.poll(0.001) == (False, False)
    assert asm.poll(0.02) == (True, False)  # the quiet gap: 10 joints make a frame
    f = asm.frame(0.02)
    assert np.isfinite(f.positions[0, :10]).all() and np.isnan(f.positions[0, 10:]).all()
    for d in joints[:3]:
        asm.feed(d, 0.03)
    asm.feed(joints[0], 0.031)  # SpineBase again: a new frame began
    assert asm.poll(0.031)[0]
    f = asm.frame(0.031)
    assert np.isfinite(f.positions[0, :3]).all() and np.isnan(f.positions[0, 3:]).all()


def test_osceleton_bundle_units_and_names():
    """One bundle per user (OSCeleton.cpp sendOSC); OpenNI millimetres via the README's ranges."""
    b = OscBundleBuilder(IMMEDIATELY)
    # X = 320 mm, Y = 640 mm, Z = 2560 mm → x = (1280 − 320)/2560, y = (1280 − 640)/2560, z = 2560·7.8125/10000
    for name in ("head", "neck", "torso", "l_shoulder", "r_hand", "l_collar", "r_foot"):
        b.add_content(_osceleton_joint(name, 3, 320, 640, 2560))
    asm = Assembler("osceleton")
    asm.feed(msg("/new_user", 3), 0.0)
    asm.feed(b.build().dgram, 0.0)
    assert asm.poll(0.0) == (True, False)
    f = asm.frame(0.0)
    for joint in ("Head", "SpineShoulder", "SpineMid", "ShoulderLeft", "HandRight", "FootRight"):
        assert np.allclose(f.positions[0, J[joint]], (0.32, 0.64, 2.56), atol=1e-5), joint
    assert int((f.confidence[0] > 0).sum()) == 6  # l_collar has no Kuatro joint: skipped, not bad input
    assert asm.bad == {}
    asm.feed(msg("/lost_user", 3), 0.1)
    asm.poll(0.1)
    assert len(asm.frame(0.1)) == 0


def _osceleton_joint(name: str, user: int, x_mm: float, y_mm: float, z_mm: float):
    b = OscMessageBuilder("/joint")
    for value in (name, user, (1280 - x_mm) / 2560, (1280 - y_mm) / 2560, z_mm * 7.8125 / 10000):
        b.add_arg(value)
    return b.build()


def test_osceleton2_millimetres_with_y_down_and_its_double_time():
    names = [
        "head",
        "neck",
        "torso",
        "waist",
        "l_shoulder",
        "l_elbow",
        "l_wrist",
        "l_hand",
        "r_shoulder",
        "r_elbow",
        "r_wrist",
        "r_hand",
        "l_hip",
        "l_knee",
        "l_ankle",
        "l_foot",
        "r_hip",
        "r_knee",
        "r_ankle",
        "r_foot",
    ]
    asm = Assembler("osceleton2")
    for name in names:  # TrackingInformation.cs: (float)(x*1000), (float)(-y*1000), (float)(z*1000), confidence, time
        asm.feed(_osceleton2(name, 0, 2, 0.1, 1.2, 2.5, 0.1 if name == "l_foot" else 1.0), 0.0)
    assert asm.poll(0.0) == (True, False)  # r_foot was last: the frame is complete without waiting
    f = asm.frame(0.0)
    assert np.allclose(f.positions[0, J["SpineBase"]], (0.1, 1.2, 2.5), atol=1e-5)
    assert f.confidence[0, J["FootLeft"]] == 0.0 and f.confidence[0, J["Head"]] == 1.0
    assert asm.bad == {}


def _osceleton2(name: str, sensor: int, user: int, x: float, y: float, z: float, confidence: float) -> bytes:
    b = OscMessageBuilder("/osceleton2/joint")
    b.add_arg(name)
    b.add_arg(sensor)
    b.add_arg(user)
    for v in (x * 1000, -y * 1000, z * 1000, confidence):
        b.add_arg(float(v), "f")
    b.add_arg(1.7e12, "d")  # getUnixEpochTime(): a C# double
    return b.build().dgram


def test_kuatro_view_stream():
    asm = Assembler("kuatro")
    asm.feed(msg("/newUser", 7, 0.0, 1.0, 2.0), 0.0)
    asm.feed(msg("/jointCoordinates", 7, "SpineBase", 0.1, 0.9, 2.0, 1.0, "Head", 0.1, 1.6, 2.0, 0.5), 0.0)
    asm.feed(msg("/handState", 7, "left", "closed"), 0.0)
    assert asm.poll(0.0) == (True, False)
    f = asm.frame(0.0)
    assert np.allclose(f.positions[0, J["Head"]], (0.1, 1.6, 2.0), atol=1e-6)
    assert f.confidence[0, J["Head"]] == 0.5 and f.hands[0, 0] == HandState.CLOSED
    asm.feed(msg("/lostUser", 7), 0.1)
    asm.poll(0.1)
    assert len(asm.frame(0.1)) == 0


@pytest.mark.parametrize(
    ("fmt", "datagram", "kind"),
    [
        ("kinectv2-osc", b"garbage", "malformed-packet"),
        ("kinectv2-osc", msg("/bodies/1/joints/Elbow", 0.0, 0.0, 1.0, "Tracked"), "unknown-joint"),
        ("kinectv2-osc", msg("/bodies/1/joints/Head", "x", 0.0, 1.0, "Tracked"), "wrong-types"),
        ("kinectv2-osc", msg("/bodies/1/joints/Head", float("nan"), 0.0, 1.0, "Tracked"), "non-finite"),
        ("kinectv2-osc", msg("/something/else", 1), "unknown-address"),
        ("osceleton", msg("/joint", "l_tail", 1, 0.5, 0.5, 1.0), "unknown-joint"),
        ("osceleton2", msg("/osceleton2/joint", "head", 0, 1), "wrong-types"),
        ("kuatro", msg("/jointCoordinates", 1, "Head", 0.0, 0.0), "wrong-types"),
    ],
)
def test_bad_input_is_counted_per_kind_and_good_traffic_keeps_flowing(fmt, datagram, kind, caplog):
    asm = Assembler(fmt)
    for _ in range(3):
        asm.feed(datagram, 0.0, "127.0.0.1:5555")
    assert sum(asm.bad.values()) == 3 and len(asm.bad) == 1, asm.bad
    assert list(asm.bad) == [kind], asm.bad
    assert sum("bad input" in r.getMessage() for r in caplog.records) == 1  # logged once per kind


def test_options_are_checked():
    with pytest.raises(ConfigError, match="format must be one of"):
        OscInSensor("format=tuio")
    with pytest.raises(ConfigError, match="lost_after_s"):
        OscInSensor("format=kuatro,lost_after_s=0")
    assert OscInSensor("format=osceleton").listen == ("127.0.0.1", 7110)
    assert OscInSensor("format=kinectv2-osc,listen=0.0.0.0:12345").listen == ("0.0.0.0", 12345)


def test_it_keeps_the_sensor_contract():
    check_sensor(OscInSensor, "format=kinectv2-osc,listen=127.0.0.1:0")


def _first_body_frame(sensor: OscInSensor, send, timeout_s: float = 5.0):
    frames = sensor.frames(RealClock())
    next(frames)  # listening
    send()
    deadline = time.monotonic() + timeout_s
    for frame in frames:
        if len(frame) and np.isfinite(frame.positions).any():
            return frame
        assert time.monotonic() < deadline, "no body frame arrived"
    raise AssertionError("the sensor stopped")


def test_python_osc_sender_over_loopback():
    sensor = OscInSensor("format=kinectv2-osc,listen=127.0.0.1:0")
    try:
        port = sensor.bind()[1]
        client = SimpleUDPClient("127.0.0.1", port)

        def send() -> None:
            for name in JOINTS:  # as KinectV2-OSC does, one datagram per joint, then the hands
                client.send_message(f"/bodies/4242/joints/{name}", [0.25, 0.5, 2.0, "Tracked"])
            client.send_message("/bodies/4242/hands/Left", ["Closed", "High"])
            client.send_message("/bodies/4242/hands/Right", ["Open", "High"])

        frame = _first_body_frame(sensor, send)
        assert np.allclose(frame.positions[0], (0.25, 0.5, 2.0), atol=1e-6)
        assert frame.hands[0].tolist() == [HandState.CLOSED, HandState.OPEN]
    finally:
        sensor.close()


@pytest.mark.skipif(
    shutil.which("oscsend") is None, reason="liblo-tools (oscsend) not installed: apt-get install liblo-tools"
)
@pytest.mark.parametrize("fmt", ["kinectv2-osc", "osceleton", "osceleton2"])
def test_liblo_oscsend_sender_over_loopback(fmt):
    sensor = OscInSensor(f"format={fmt},listen=127.0.0.1:0")
    try:
        port = str(sensor.bind()[1])

        def oscsend(address: str, tags: str, *args: object) -> None:
            subprocess.run(["oscsend", "127.0.0.1", port, address, tags, *map(str, args)], check=True)

        def send() -> None:
            if fmt == "kinectv2-osc":
                for name in ("SpineBase", "SpineMid", "Head"):
                    oscsend(f"/bodies/9/joints/{name}", "fffs", 0.1, 1.0, 2.0, "Tracked")
                oscsend("/bodies/9/hands/Left", "ss", "Open", "High")
                oscsend("/bodies/9/hands/Right", "ss", "Closed", "High")
            elif fmt == "osceleton":
                oscsend("/new_user", "i", 1)
                oscsend("/joint", "sifff", "torso", 1, (1280 - 100) / 2560, (1280 - 1000) / 2560, 2000 * 7.8125 / 10000)
            else:
                oscsend("/osceleton2/joint", "siiffffd", "waist", 0, 1, 100.0, -1000.0, 2000.0, 1.0, 1.7e12)
                oscsend("/osceleton2/joint", "siiffffd", "r_foot", 0, 1, 100.0, -100.0, 2000.0, 1.0, 1.7e12)

        frame = _first_body_frame(sensor, send)
        reported = np.flatnonzero(frame.confidence[0] > 0)
        assert len(reported) >= 1
        first = frame.positions[0, reported[0]]
        assert np.allclose(first, (0.1, 1.0, 2.0), atol=1e-4), first
    finally:
        sensor.close()
