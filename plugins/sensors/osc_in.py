"""The ``osc-in`` sensor: skeletons from another tracker's OSC stream (SPEC.md §10).

``--sensor osc-in:format=NAME,listen=HOST:PORT`` listens on UDP and turns what a tracker sends
into Kuatro body frames, in SPEC §1's units and axes. Formats, each as its tool sends it:

- ``kinectv2-osc`` (microcosm/KinectV2-OSC, ``Model/Network/MessageBuilder.cs`` and
  ``BodySender.cs``): per tracked body, one datagram per joint ``/bodies/{TrackingId}/joints/
  {JointType} [f x, f y, f z, s Tracked|Inferred|NotTracked]`` then ``/bodies/{id}/hands/Left``
  and ``.../Right`` ``[s HandState, s High|Low]``; Kinect camera space, metres. Default port 12345.
- ``osceleton`` (Sensebloom/OSCeleton, ``README.md`` and ``OSCeleton.cpp``): ``/new_user [i]``,
  ``/new_skel [i]``, ``/lost_user [i]``, ``/joint [s name, i user, f x, f y, f z]`` with x and y
  ``(1280 − X_mm) / 2560`` and z ``Z_mm · 7.8125 / 10000`` (OpenNI's real-world millimetres,
  mirrored, so +X is the sensor's left as in SPEC §1); one bundle per user and frame. Port 7110.
- ``osceleton2`` (Zillode/OSCeleton-KinectSDK2, ``TrackingInformation.cs``): ``/osceleton2/joint
  [s name, i sensor, i user, f x, f y, f z, f confidence, d time_ms]``, Kinect v2 camera space in
  millimetres with y negated. Port 7110.
- ``kuatro``: a Kuatro server's Server→View stream (SPEC §2): ``/newUser``, ``/lostUser``,
  ``/jointCoordinates [i user, (s name, f x, f y, f z, f confidence)...]``, ``/handState``. So
  servers chain: a room's server is one sensor of the building's. Port 9100.

The joints of one body that arrive together make a frame: a frame ends when the tool's last
message of a body arrives (the right hand for KinectV2-OSC, the end of a bundle for OSCeleton,
the last joint for OSCeleton-KinectSDK2, every message for Kuatro), when a joint comes again, or
after ``frame_gap_s`` of quiet. A body unheard for ``lost_after_s`` (0.5 s) is lost. Everything
else on the port is bad input: counted per kind, logged once per kind, dropped.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import select
import socket
from collections.abc import Hashable, Iterator
from typing import Any

import numpy as np

from kuatro import hookimpl
from kuatro.bodyframe import BodyFrame
from kuatro.clock import Clock, RealClock
from kuatro.errors import BadInput, SensorUnavailable
from kuatro.sensor import Sensor
from kuatro.skeleton import HANDS, JOINT_INDEX, N_JOINTS, HandState
from kuatro.support.validate import host_port
from kuatro.wire.osc import OscMessage, decode_packet

log = logging.getLogger(__name__)

DEFAULT_PORTS = {"kinectv2-osc": 12345, "osceleton": 7110, "osceleton2": 7110, "kuatro": 9100}
FORMATS = tuple(DEFAULT_PORTS)
MAX_IDS = 64  # BodyFrame ids are 0..63

_TRACKING = {"Tracked": 1.0, "Inferred": 0.5, "NotTracked": 0.0}
_KINECT_HANDS = {
    "Unknown": HandState.UNKNOWN,
    "NotTracked": HandState.UNKNOWN,
    "Open": HandState.OPEN,
    "Closed": HandState.CLOSED,
    "Lasso": HandState.LASSO,
}

# OSCeleton (OpenNI/NITE) joint names → SPEC §1. OpenNI's "neck" sits where the Kinect v2's
# SpineShoulder is, its "torso" at SpineMid, its "waist" at SpineBase.
OSCELETON_JOINTS = {
    "head": "Head",
    "neck": "SpineShoulder",
    "torso": "SpineMid",
    "waist": "SpineBase",
    "l_shoulder": "ShoulderLeft",
    "l_elbow": "ElbowLeft",
    "l_wrist": "WristLeft",
    "l_hand": "HandLeft",
    "l_fingertip": "HandTipLeft",
    "r_shoulder": "ShoulderRight",
    "r_elbow": "ElbowRight",
    "r_wrist": "WristRight",
    "r_hand": "HandRight",
    "r_fingertip": "HandTipRight",
    "l_hip": "HipLeft",
    "l_knee": "KneeLeft",
    "l_ankle": "AnkleLeft",
    "l_foot": "FootLeft",
    "r_hip": "HipRight",
    "r_knee": "KneeRight",
    "r_ankle": "AnkleRight",
    "r_foot": "FootRight",
}
# OSCeleton sends these names too, for joints NITE does not track and Kuatro has no place for.
OSCELETON_IGNORED = frozenset({"l_collar", "r_collar", "l_finger", "r_finger"})
OSCELETON2_LAST = "r_foot"  # TrackingInformation.cs sends a body's joints in a fixed order, r_foot last


@dataclasses.dataclass(frozen=True)
class OscInOptions:
    """``format``: one of kinectv2-osc, osceleton, osceleton2, kuatro; ``listen``: HOST:PORT
    (default 127.0.0.1 and the format's port); ``lost_after_s``: a body unheard this long is
    lost; ``frame_gap_s``: a quiet gap that ends a body's frame."""

    format: str = "kinectv2-osc"
    listen: str = ""
    lost_after_s: float = 0.5
    frame_gap_s: float = 0.01

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {self.format!r}")
        if not (math.isfinite(self.lost_after_s) and 0 < self.lost_after_s <= 60):
            raise ValueError(f"lost_after_s must be within 0..60, got {self.lost_after_s}")
        if not (math.isfinite(self.frame_gap_s) and 0 < self.frame_gap_s < self.lost_after_s):
            raise ValueError(f"frame_gap_s must be > 0 and below lost_after_s, got {self.frame_gap_s}")


@dataclasses.dataclass
class Update:
    """What one message says about one body: joints (indices, positions, confidence), a hand,
    that the body's frame is complete (``end``), that it appeared or was lost."""

    body: Hashable
    joints: np.ndarray | None = None
    positions: np.ndarray | None = None
    confidence: np.ndarray | None = None
    hand: tuple[int, HandState] | None = None
    end: bool = False
    lost: bool = False


def _args(msg: OscMessage, tags: str, kind: str) -> tuple[Any, ...]:
    """The arguments of ``msg`` checked against OSC types (``s`` text, ``i`` int, ``f`` number)."""
    args = msg.args
    if len(args) != len(tags):
        raise BadInput(kind, f"{msg.address} needs {len(tags)} arguments, got {len(args)}")
    for value, tag in zip(args, tags):
        ok = (
            isinstance(value, str)
            if tag == "s"
            else isinstance(value, int) and not isinstance(value, bool)
            if tag == "i"
            else isinstance(value, (int, float)) and not isinstance(value, bool)
        )
        if not ok:
            raise BadInput(kind, f"{msg.address}: wrong argument types {[type(a).__name__ for a in args]}")
        if tag == "f" and not math.isfinite(value):
            raise BadInput("non-finite", f"{msg.address}: {value}")
    return args


def _one(body: Hashable, name: str, xyz: tuple[float, float, float], confidence: float, **kw: Any) -> Update:
    return Update(body, np.array([JOINT_INDEX[name]]), np.array([xyz], dtype=float), np.array([confidence]), **kw)


def decode_kinectv2_osc(msg: OscMessage) -> Update:
    """One KinectV2-OSC message → an update of body ``TrackingId``."""
    parts = msg.address.split("/")
    if len(parts) != 5 or parts[0] or parts[1] != "bodies" or not parts[2].isdigit():
        raise BadInput("unknown-address", msg.address)
    body = int(parts[2])
    if parts[3] == "joints":
        x, y, z, state = _args(msg, "fffs", "wrong-types")
        if parts[4] not in JOINT_INDEX:
            raise BadInput("unknown-joint", parts[4])
        if state not in _TRACKING:
            raise BadInput("wrong-types", f"{msg.address}: tracking state {state!r}")
        return _one(body, parts[4], (x, y, z), _TRACKING[state])
    if parts[3] == "hands" and parts[4] in ("Left", "Right"):
        state, _confidence = _args(msg, "ss", "wrong-types")
        if state not in _KINECT_HANDS:
            raise BadInput("wrong-types", f"{msg.address}: hand state {state!r}")
        # BodySender.cs sends the right hand last: the body's frame is complete.
        return Update(body, hand=(0 if parts[4] == "Left" else 1, _KINECT_HANDS[state]), end=parts[4] == "Right")
    raise BadInput("unknown-address", msg.address)


def decode_osceleton(msg: OscMessage) -> Update | None:
    if msg.address == "/joint":
        name, user, x, y, z = _args(msg, "sifff", "wrong-types")
        if name in OSCELETON_IGNORED:
            return None
        if name not in OSCELETON_JOINTS:
            raise BadInput("unknown-joint", name)
        # OSCeleton.cpp: x = (1280 − X) / 2560, y = (1280 − Y) / 2560, z = Z · 7.8125 / 10000 (mm).
        xyz = ((1280.0 - 2560.0 * x) / 1000.0, (1280.0 - 2560.0 * y) / 1000.0, z * 1.28)
        return _one(user, OSCELETON_JOINTS[name], xyz, 1.0)  # OSCeleton sends only joints of confidence ≥ 0.5
    if msg.address in ("/new_user", "/new_skel", "/lost_user"):
        (user,) = _args(msg, "i", "wrong-types")
        return Update(user, lost=msg.address == "/lost_user")
    raise BadInput("unknown-address", msg.address)


def decode_osceleton2(msg: OscMessage) -> Update | None:
    if msg.address != "/osceleton2/joint":
        if msg.address in ("/osceleton2/face_rotation", "/osceleton2/face_property"):
            return None  # face tracking: nothing for a skeleton
        raise BadInput("unknown-address", msg.address)
    if len(msg.args) != 8:
        raise BadInput("wrong-types", f"{msg.address} needs 8 arguments, got {len(msg.args)}")
    name, sensor, user, x, y, z, confidence = _args(OscMessage(msg.address, msg.args[:7]), "siiffff", "wrong-types")
    if name not in OSCELETON_JOINTS:
        raise BadInput("unknown-joint", name)
    # TrackingInformation.cs: x·1000, −y·1000, z·1000 (pointScale); NotTracked is sent as 0.1.
    conf = 0.0 if confidence < 0.25 else min(float(confidence), 1.0)
    return _one(
        (sensor, user), OSCELETON_JOINTS[name], (x / 1000.0, -y / 1000.0, z / 1000.0), conf, end=name == OSCELETON2_LAST
    )


def decode_kuatro(msg: OscMessage) -> Update | None:
    """A Kuatro server's Server→View message (SPEC §2)."""
    if msg.address == "/jointCoordinates":
        args = msg.args
        if len(args) < 6 or (len(args) - 1) % 5 or not isinstance(args[0], int):
            raise BadInput("wrong-types", f"/jointCoordinates with {len(args)} arguments")
        names = args[1::5]
        if not all(isinstance(n, str) for n in names):
            raise BadInput("wrong-types", "/jointCoordinates: a joint name is not text")
        try:
            idx = np.array([JOINT_INDEX[n] for n in names])
        except KeyError as e:
            raise BadInput("unknown-joint", str(e.args[0])) from None
        try:
            values = np.array([args[2 + 5 * k : 6 + 5 * k] for k in range(len(names))], dtype=float)
        except (TypeError, ValueError):
            raise BadInput("wrong-types", "/jointCoordinates: a coordinate is not a number") from None
        if not np.isfinite(values).all():
            raise BadInput("non-finite", "/jointCoordinates")
        return Update(args[0], idx, values[:, :3], np.clip(values[:, 3], 0.0, 1.0), end=True)
    if msg.address == "/handState":
        user, hand, state = _args(msg, "iss", "wrong-types")
        if hand not in HANDS:
            raise BadInput("wrong-types", f"/handState hand {hand!r}")
        try:
            return Update(user, hand=(HANDS.index(hand), HandState.parse(state)))
        except ValueError as e:
            raise BadInput("wrong-types", str(e)) from None
    if msg.address == "/newUser":
        _args(msg, "ifff", "wrong-types")
        return Update(msg.args[0])
    if msg.address == "/lostUser":
        (user,) = _args(msg, "i", "wrong-types")
        return Update(user, lost=True)
    raise BadInput("unknown-address", msg.address)


DECODERS = {
    "kinectv2-osc": decode_kinectv2_osc,
    "osceleton": decode_osceleton,
    "osceleton2": decode_osceleton2,
    "kuatro": decode_kuatro,
}
BUNDLE_FRAMES = {"osceleton"}  # formats whose tool sends one bundle per body and frame


class _Body:
    __slots__ = ("uid", "positions", "confidence", "hands", "seen", "pending", "last_heard", "reported")

    def __init__(self, uid: int, now: float) -> None:
        self.uid = uid
        self.positions = np.full((N_JOINTS, 3), np.nan)
        self.confidence = np.zeros(N_JOINTS)
        self.hands = np.zeros(2, dtype=np.int8)
        self.seen = np.zeros(N_JOINTS, dtype=bool)
        self.pending = False
        self.last_heard = now
        self.reported = False


class Assembler:
    """Updates → body frames: frames per body, ids 0..63 for the tool's body keys, bodies lost
    after ``lost_after_s``, bad input counted. Pure logic with times passed in (tested without
    a socket)."""

    def __init__(self, fmt: str, lost_after_s: float = 0.5, frame_gap_s: float = 0.01, max_bodies: int = 6) -> None:
        self.decode = DECODERS[fmt]
        self.fmt = fmt
        self.lost_after_s = lost_after_s
        self.frame_gap_s = frame_gap_s
        self.max_bodies = max_bodies
        self.bodies: dict[Hashable, _Body] = {}
        self.bad: dict[str, int] = {}
        self._next_id = 0
        self._complete: list[_Body] = []
        self.joint_messages = 0

    def feed(self, data: bytes, now: float, sender: str = "?") -> None:
        """One datagram received at ``now``."""
        try:
            messages = decode_packet(data)
        except BadInput as e:
            self._bad(e, sender)
            return
        touched: dict[Hashable, _Body] = {}
        for msg in messages:
            assert isinstance(msg, OscMessage)
            try:
                update = self.decode(msg)
            except BadInput as e:
                self._bad(e, sender)
                continue
            if update is not None:
                body = self._apply(update, now)
                if body is not None:
                    touched[update.body] = body
        if self.fmt in BUNDLE_FRAMES:
            for body in touched.values():
                self._finish(body)

    def _bad(self, e: BadInput, sender: str) -> None:
        count = self.bad.get(e.kind, 0)
        self.bad[e.kind] = count + 1
        if count == 0:
            log.warning("osc-in (%s): bad input from %s: %s (counted; logged once per kind)", self.fmt, sender, e)

    def _apply(self, u: Update, now: float) -> _Body | None:
        body = self.bodies.get(u.body)
        if u.lost:
            if body is not None:
                del self.bodies[u.body]
            return None
        if body is None:
            if len(self.bodies) >= self.max_bodies:
                self._bad(BadInput("too-many-bodies", f"more than {self.max_bodies} at once"), "?")
                return None
            body = self.bodies[u.body] = _Body(self._allocate(), now)
        body.last_heard = now
        if u.joints is not None:
            self.joint_messages += 1
            if body.seen[u.joints].any():  # a joint again: the previous frame is over
                self._finish(body)
            body.positions[u.joints] = u.positions
            body.confidence[u.joints] = u.confidence
            body.seen[u.joints] = True
            body.pending = True
        if u.hand is not None:
            body.hands[u.hand[0]] = int(u.hand[1])
        if u.end:
            self._finish(body)
        return body

    def _allocate(self) -> int:
        used = {b.uid for b in self.bodies.values()}
        for k in range(MAX_IDS):
            uid = (self._next_id + k) % MAX_IDS
            if uid not in used:
                self._next_id = (uid + 1) % MAX_IDS
                return uid
        raise AssertionError("more bodies than ids")  # max_bodies ≤ 64

    def _finish(self, body: _Body) -> None:
        if body.pending:
            body.pending = False
            self._complete.append(body)

    def poll(self, now: float) -> tuple[bool, bool]:
        """End quiet frames and lose silent bodies: ``(a frame is complete, a body was lost)``."""
        lost = False
        for key, body in list(self.bodies.items()):
            if body.pending and now - body.last_heard >= self.frame_gap_s:
                self._finish(body)
            if now - body.last_heard >= self.lost_after_s:
                del self.bodies[key]
                lost = True
        return bool(self._complete), lost

    def frame(self, t: float) -> BodyFrame:
        """Every live body: the completed ones with their joints, the others with none."""
        complete = {id(b) for b in self._complete}
        self._complete = []
        bodies = sorted(self.bodies.values(), key=lambda b: b.uid)
        n = len(bodies)
        positions = np.full((n, N_JOINTS, 3), np.nan)
        confidence = np.zeros((n, N_JOINTS))
        hands = np.zeros((n, 2), dtype=np.int8)
        for row, b in enumerate(bodies):
            hands[row] = b.hands
            if id(b) in complete:
                positions[row, b.seen] = b.positions[b.seen]
                confidence[row, b.seen] = b.confidence[b.seen]
                b.seen[:] = False
                b.positions[:] = np.nan
        return BodyFrame.of(t, [b.uid for b in bodies], positions, confidence, hands, stamp=t)


class OscInSensor(Sensor):
    """Skeletons from another tracker's OSC (``--sensor osc-in:format=kinectv2-osc``)."""

    name = "osc-in"
    description = "skeletons from a tracker's OSC: kinectv2-osc, osceleton, osceleton2, or another kuatro server"
    sensor_type = "osc-in"
    Options = OscInOptions
    realtime_only = True

    _sock: socket.socket | None = None
    assembler: Assembler | None = None

    def __init__(
        self, argument: str | None = None, options: Any = None, *, client_id: str | None = None, seed: int = 0
    ) -> None:
        super().__init__(argument, options, client_id=client_id, seed=seed)
        o = self.options
        self.listen = (
            host_port(o.listen, "osc-in listen", listen=True) if o.listen else ("127.0.0.1", DEFAULT_PORTS[o.format])
        )
        if client_id is None:
            self.client_id = o.format

    def device_type(self, client_id: str) -> str:
        return self.sensor_type

    def bind(self) -> tuple[str, int]:
        """Open the socket (at once, so that a sender may start); the address it listens on."""
        if self._sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(self.listen)
            except OSError as e:
                sock.close()
                raise SensorUnavailable(
                    f"osc-in: cannot listen on {self.listen[0]}:{self.listen[1]}: {e.strerror or e}"
                ) from e
            sock.setblocking(False)
            self._sock = sock
        return self._sock.getsockname()[:2]

    def _frames(self, clock: Clock) -> Iterator[BodyFrame]:
        self.bind()
        sock = self._sock
        assert sock is not None
        o = self.options
        asm = self.assembler = Assembler(o.format, o.lost_after_s, o.frame_gap_s, self.max_bodies)
        real = isinstance(clock, RealClock)
        start = last_yield = clock.now()
        yield BodyFrame.empty(start, stamp=start)  # listening: the client registers at once
        while True:
            if real:
                # Wake for a datagram, or when the oldest pending frame's quiet gap ends.
                select.select([sock], [], [], o.frame_gap_s)
            got = False
            while True:
                try:
                    data, sender = sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                got = True
                asm.feed(data, clock.now(), f"{sender[0]}:{sender[1]}")
            now = clock.now()
            complete, lost = asm.poll(now)
            if complete or lost or now - last_yield >= o.lost_after_s:
                last_yield = now
                yield asm.frame(now)
            if not real and not got:
                clock.sleep_until(now + o.frame_gap_s)  # a virtual clock moves only when someone sleeps

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()


@hookimpl
def register_sensors(register: Any) -> None:
    register(OscInSensor)


__all__ = ["Assembler", "DECODERS", "FORMATS", "OSCELETON_JOINTS", "OscInOptions", "OscInSensor", "Update"]
