"""Kinect v2: body frames → SPEC.md §2 messages, and the kinect2 sensor without hardware.

PyKinect2 hands over bodies whose ``joints`` is a ctypes pointer to 25 ``_Joint`` structs; the
fakes here are built with the same ctypes layout, so the conversion code reads them exactly as
it reads a real Kinect's."""

from __future__ import annotations

import ctypes
import sys
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from bodies import body_at
from kuatro.clock import VirtualClock
from kuatro.errors import SensorUnavailable
from kuatro.plugins.sensors.kinect2 import NEEDS, Kinect2Sensor, open_runtime
from kuatro.plugins.sensors.kinect2_frames import (
    TICKS_PER_S,
    Kinect2Tracker,
    KinectBody,
    RelativeTimeMap,
    body_from_json,
    body_from_pykinect,
    hand_state,
)
from kuatro.registry import load_plugins
from kuatro.skeleton import JOINT_INDEX, N_JOINTS, HandState, body_centre
from kuatro.wire.client import ClientEncoder
from kuatro.wire.protocol import Hand, Joints, LostUser, NewUser, parse_client_message

TRACKED, INFERRED, NOT_TRACKED = 2, 1, 0
OPEN, CLOSED, LASSO, HAND_NOT_TRACKED = 2, 3, 4, 1


# The ctypes layout of PyKinect2's PyKinectV2._CameraSpacePoint and _Joint.
class CameraSpacePoint(ctypes.Structure):
    _fields_ = [("x", ctypes.c_float), ("y", ctypes.c_float), ("z", ctypes.c_float)]


class Joint(ctypes.Structure):
    _fields_ = [("JointType", ctypes.c_int), ("Position", CameraSpacePoint), ("TrackingState", ctypes.c_int)]


def pykinect_body(
    tracking_id: int, positions: np.ndarray, states: np.ndarray, left: int = OPEN, right: int = CLOSED
) -> SimpleNamespace:
    """A tracked body shaped like PyKinectRuntime.KinectBody."""
    array = (Joint * N_JOINTS)()
    for j in range(N_JOINTS):
        array[j].JointType = j
        array[j].Position = CameraSpacePoint(*positions[j])
        array[j].TrackingState = int(states[j])
    joints = ctypes.cast(array, ctypes.POINTER(Joint))  # as PyKinect2 does
    return SimpleNamespace(
        is_tracked=True,
        tracking_id=tracking_id,
        hand_left_state=left,
        hand_right_state=right,
        joints=joints,
        _keep=array,
    )


UNTRACKED = SimpleNamespace(is_tracked=False, tracking_id=0)


def body(
    tracking_id: int | str,
    slot: int,
    x: float = 0.0,
    states: np.ndarray | None = None,
    left: int = OPEN,
    right: int = CLOSED,
) -> KinectBody:
    states = np.full(N_JOINTS, TRACKED) if states is None else states
    return KinectBody.from_arrays(tracking_id, slot, body_at(x, 2.5), states, left, right)


class Kinect2Converter:
    """One Kinect's body frames as the wire sees them: ``Kinect2Tracker`` then the client
    encoder, without the ``/registerDevice`` the encoder sends first."""

    def __init__(self, client_id: str) -> None:
        self.client_id = client_id
        self.tracker = Kinect2Tracker()
        self.encoder = ClientEncoder(lambda _: "kinect2")

    @property
    def users(self) -> dict[str, int]:
        return self.tracker.users

    def convert(self, bodies: list[KinectBody]) -> list:
        messages = self.encoder.messages(self.tracker.frame(bodies, 0.0), self.client_id)
        return [m for m in messages if m[0] != "/registerDevice"]

    def lose_all(self) -> list:
        """The messages when the sensor stops: an empty frame."""
        return self.convert([])


def records(messages: list) -> list:
    return [parse_client_message(address, args) for address, args in messages]


# ------------------------------------------------------------------------------ conversion


def test_tracking_states_become_confidences_and_untracked_joints_are_omitted() -> None:
    states = np.full(N_JOINTS, TRACKED)
    states[JOINT_INDEX["HandLeft"]] = INFERRED
    states[JOINT_INDEX["FootRight"]] = NOT_TRACKED
    converter = Kinect2Converter("k1")
    (_, joints, *_) = records(converter.convert([body(72057594037945757, 0, states=states)]))
    assert isinstance(joints, Joints)
    assert joints.confidence[JOINT_INDEX["HandLeft"]] == 0.5
    assert joints.confidence[JOINT_INDEX["Head"]] == 1.0
    assert joints.confidence[JOINT_INDEX["FootRight"]] == 0.0
    assert np.isnan(joints.positions[JOINT_INDEX["FootRight"]]).all()
    message = converter.convert([body(72057594037945757, 0, states=states)])[0]
    assert message[0] == "/jointCoordinates" and "FootRight" not in message[1]
    assert len(message[1]) == 2 + 5 * 24


@pytest.mark.parametrize(
    ("kinect", "state"),
    [(0, HandState.UNKNOWN), (1, HandState.UNKNOWN), (2, HandState.OPEN), (3, HandState.CLOSED), (4, HandState.LASSO)],
)
def test_kinect_hand_states(kinect: int, state: HandState) -> None:
    assert hand_state(kinect) is state
    messages = Kinect2Converter("k1").convert([body(5, 0, left=kinect, right=OPEN)])
    hands = [r for r in records(messages) if isinstance(r, Hand)]
    assert [(h.hand, h.state) for h in hands] == [(0, state), (1, HandState.OPEN)]


@pytest.mark.parametrize("bad", [-1, 5, 2.0, True, "open"])
def test_impossible_hand_states_are_refused(bad: Any) -> None:
    with pytest.raises(ValueError, match="hand state"):
        hand_state(bad)


def test_tracking_ids_get_user_ids_with_new_and_lost_users() -> None:
    converter = Kinect2Converter("k1")
    first = records(converter.convert([body(1001, 3), body(2002, 0, x=1.0)]))
    assert [type(r).__name__ for r in first] == ["NewUser", "Joints", "Hand", "Hand"] * 2
    assert [(r.user_id) for r in first if isinstance(r, NewUser)] == [3, 0]  # user id = body slot
    centre = first[0].centre
    assert centre == pytest.approx(body_centre(body(1001, 3).positions, body(1001, 3).confidence))

    # The same people next frame: no announcements, the same ids.
    again = records(converter.convert([body(2002, 0, x=1.1), body(1001, 3, x=0.1)]))
    assert not any(isinstance(r, (NewUser, LostUser)) for r in again)
    assert [r.user_id for r in again if isinstance(r, Joints)] == [0, 3]

    # 1001 leaves; a new person takes slot 3 in the same frame: lost first, then new, id reused.
    swap = records(converter.convert([body(2002, 0), body(3003, 3)]))
    assert isinstance(swap[0], LostUser) and swap[0].user_id == 3
    assert [r.user_id for r in swap if isinstance(r, NewUser)] == [3]
    assert converter.users == {"2002": 0, "3003": 3}

    # A slot whose id is taken by someone else gives the lowest free id.
    clash = records(converter.convert([body(2002, 0), body(3003, 3), body(4004, 0)]))
    assert [r.user_id for r in clash if isinstance(r, NewUser)] == [1]

    gone = records(converter.convert([]))
    assert sorted(r.user_id for r in gone) == [0, 1, 3] and all(isinstance(r, LostUser) for r in gone)
    assert converter.lose_all() == []


def test_a_body_without_tracked_joints_sends_nothing_until_it_has_one() -> None:
    converter = Kinect2Converter("k1")
    assert converter.convert([body(9, 2, states=np.zeros(N_JOINTS, dtype=int))]) == []
    assert [a for a, _ in converter.convert([body(9, 2)])] == [
        "/newUser",
        "/jointCoordinates",
        "/handState",
        "/handState",
    ]
    assert converter.lose_all() == [("/lostUser", ("k1", 2))]


def test_non_finite_coordinates_count_as_not_tracked() -> None:
    positions = body_at(0.0, 2.0)
    positions[JOINT_INDEX["Head"]] = np.inf
    b = KinectBody.from_arrays(1, 0, positions, np.full(N_JOINTS, TRACKED))
    assert b.confidence[JOINT_INDEX["Head"]] == 0.0
    records(Kinect2Converter("k1").convert([b]))  # all valid SPEC messages


def test_bad_tracking_states_are_refused() -> None:
    with pytest.raises(ValueError, match="tracking states"):
        KinectBody.from_arrays(1, 0, body_at(0, 2), np.full(N_JOINTS, 3))
    with pytest.raises(ValueError, match="25 integers"):
        KinectBody.from_arrays(1, 0, body_at(0, 2), np.full(N_JOINTS, 1.0))


# ------------------------------------------------------------------- PyKinect2-shaped bodies


def test_pykinect_bodies_are_read_from_their_ctypes_joints() -> None:
    positions = body_at(0.3, 2.2)
    states = np.full(N_JOINTS, TRACKED)
    states[[4, 9]] = [INFERRED, NOT_TRACKED]
    b = body_from_pykinect(
        pykinect_body(72057594037945757, positions, states, left=LASSO, right=HAND_NOT_TRACKED), slot=4
    )
    assert b.tracking_id == "72057594037945757" and b.slot == 4
    expected = positions.astype(np.float32).astype(np.float64)
    tracked = states > 0
    np.testing.assert_array_equal(b.positions[tracked], expected[tracked])
    assert np.isnan(b.positions[9]).all()
    assert b.confidence[4] == 0.5 and b.confidence[0] == 1.0 and b.confidence[9] == 0.0
    assert (b.hand_left, b.hand_right) == (HandState.LASSO, HandState.UNKNOWN)


def test_joint_objects_without_ctypes_are_read_too() -> None:
    positions = body_at(-0.5, 3.0)
    joints = [
        SimpleNamespace(Position=SimpleNamespace(x=p[0], y=p[1], z=p[2]), TrackingState=TRACKED) for p in positions
    ]
    fake = SimpleNamespace(tracking_id=7, hand_left_state=0, hand_right_state=2, joints=joints)
    b = body_from_pykinect(fake, slot=1)
    np.testing.assert_allclose(b.positions, positions)
    assert b.hand_right is HandState.OPEN


def test_json_bodies() -> None:
    joints = [{"cameraX": x, "cameraY": y, "cameraZ": z, "depthX": 0.5} for x, y, z in body_at(0, 2)]
    b = body_from_json(
        {
            "bodyIndex": 2,
            "tracked": True,
            "trackingId": "72057594037945757",
            "leftHandState": 3,
            "rightHandState": 1,
            "joints": joints,
        }
    )
    assert b is not None and b.slot == 2 and (b.confidence == 1.0).all()
    assert (b.hand_left, b.hand_right) == (HandState.CLOSED, HandState.UNKNOWN)
    assert body_from_json({"bodyIndex": 1, "tracked": False}) is None
    with pytest.raises(ValueError, match="bodyIndex"):
        body_from_json({"bodyIndex": 9, "tracked": True})
    with pytest.raises(ValueError, match="cameraZ"):
        body_from_json(
            {"bodyIndex": 0, "tracked": True, "trackingId": 1, "joints": [{"cameraX": 0, "cameraY": 0}] * 25}
        )
    with pytest.raises(ValueError, match="hand state 7"):
        body_from_json({"bodyIndex": 0, "tracked": True, "trackingId": 1, "leftHandState": 7, "joints": joints})


# ------------------------------------------------------------------------------- timing


def test_relative_times_map_onto_the_clock_by_the_smallest_delay() -> None:
    rng = np.random.default_rng(3)
    base, sensor_origin = 5_000.0, 123.456  # the Kinect counts from its own origin
    mapper = RelativeTimeMap()
    mapped = []
    for k in range(300):
        captured = base + k / 30
        delay = 0.004 + rng.exponential(0.01)
        rel_ticks = round((captured - base + sensor_origin) * TICKS_PER_S)
        t = mapper.map(rel_ticks, captured + delay)
        assert t <= captured + delay
        mapped.append((t, captured))
    ts = np.array(mapped)
    assert (np.diff(ts[:, 0]) >= 0).all()
    error = ts[50:, 0] - ts[50:, 1]  # once the smallest delay has been seen
    assert error.max() < 0.01 and error.min() > 0.0


# ----------------------------------------------------------------------------- the sensor


def test_kinect2_is_unavailable_here_with_a_clear_message() -> None:
    sensor = load_plugins(entry_points=False).make_sensor("kinect2", client_id="front")
    with pytest.raises(SensorUnavailable) as info:
        next(sensor.captures(VirtualClock()))
    assert NEEDS in str(info.value)
    assert "kinect2 needs Windows with the Kinect for Windows SDK 2.0 and `pip install kuatro[kinect2]`" in str(
        info.value
    )
    sensor.close()  # safe when never started


@pytest.mark.skipif(sys.platform == "win32", reason="on Windows PyKinect2 may be installed")
def test_without_pykinect2_even_windows_is_unavailable() -> None:
    with pytest.raises(SensorUnavailable, match="PyKinect2 is not importable"):
        open_runtime(platform="win32")


@dataclass
class FakeRuntime:
    """Serves body frames like PyKinectRuntime: one every 1/30 s, arriving 20 ms after capture,
    each the newest frame until the next one arrives."""

    clock: VirtualClock
    frames: list[list[Any]]  # the six body slots of each frame
    start: float = 0.0
    read: int = -1
    closed: bool = False
    origin_ticks: int = 987_654_321_000

    def _newest(self) -> int:
        k = int((self.clock.now() - self.start - 0.02) * 30 + 1e-9)
        return min(k, len(self.frames) - 1)

    def has_new_body_frame(self) -> bool:
        return self._newest() > self.read

    def get_last_body_frame(self) -> Any:
        k = self.read = self._newest()
        return SimpleNamespace(
            bodies=np.array(self.frames[k], dtype=object),
            relative_time=self.origin_ticks + k * TICKS_PER_S // 30,
            floor_clip_plane=None,
        )

    def close(self) -> None:
        self.closed = True


class ScriptedKinect(Kinect2Sensor):
    """The kinect2 sensor with its PyKinect2 runtime replaced by a FakeRuntime."""

    def __init__(self, runtime: FakeRuntime, **kwargs: Any) -> None:
        super().__init__(None, kwargs.pop("options", None), client_id="front")
        self.runtime = runtime

    def _open_runtime(self) -> Any:
        return self.runtime


def test_the_sensor_loop_turns_body_frames_into_timed_captures() -> None:
    clock = VirtualClock(100.0)
    person = lambda k: pykinect_body(555, body_at(0.01 * k, 2.5), np.full(N_JOINTS, TRACKED))  # noqa: E731
    frames = [[UNTRACKED, person(k), UNTRACKED, UNTRACKED, UNTRACKED, UNTRACKED] for k in range(10)]
    frames += [[UNTRACKED] * 6] * 3
    runtime = FakeRuntime(clock, frames, start=100.0)
    sensor = ScriptedKinect(runtime)
    captures = []
    for capture in sensor.captures(clock):
        clock.sleep_until(capture.t)
        captures.append(capture)
        if len(captures) == 12:
            break
    sensor.close()
    assert runtime.closed
    assert captures[0].messages == (("/registerDevice", ("front", "kinect2")),)
    addresses = [[a for a, _ in c.messages] for c in captures[1:]]
    assert addresses[0] == ["/newUser", "/jointCoordinates", "/handState", "/handState"]
    assert all(a == ["/jointCoordinates", "/handState", "/handState"] for a in addresses[1:10])
    assert captures[11].messages == (("/lostUser", ("front", 1)),)  # user id = body slot 1
    times = np.array([c.t for c in captures[1:11]])
    # The sensor's own timing (to within the 100 ppm drift the time map allows), not the polling.
    assert np.diff(times) == pytest.approx(np.full(9, 1 / 30), abs=1e-4)
    assert all(c.stamp == c.t for c in captures)
    for c in captures:
        records(list(c.messages))


def test_no_frames_at_all_is_unavailable_after_the_timeout() -> None:
    clock = VirtualClock()
    sensor = ScriptedKinect(FakeRuntime(clock, [], start=1e9), options={"first_frame_timeout_s": 2.0})
    captures = sensor.captures(clock)
    next(captures)  # /registerDevice
    with pytest.raises(SensorUnavailable, match="no body frame within 2 s"):
        next(captures)
    assert 2.0 <= clock.now() <= 2.1
