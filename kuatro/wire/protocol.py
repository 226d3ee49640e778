"""The OSC API of SPEC.md §2: Client→Server messages checked into typed records, and the
Server→View messages built from a scene."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.errors import BadInput
from kuatro.skeleton import HAND_STATE_NAMES, HANDS, JOINT_INDEX, JOINTS, N_JOINTS, HandState
from kuatro.wire.osc import encode_string

MAX_CLIENT_USER_ID = 63  # SPEC says 0..5 per Kinect; other sensors track more, so allow some room

Message = tuple[str, tuple[Any, ...]]
"""One OSC message: address and arguments exactly as SPEC.md §2 (client_id first)."""


def _joint_block() -> tuple[bytes, np.ndarray]:
    """The 25 joints of a full skeleton as a ``/jointCoordinates`` lays them out (SPEC §2:
    ``s name, f x, f y, f z, f c`` per joint, in SPEC order) with zeros for the numbers, and the
    32-bit word offsets of each joint's x, y, z, c in it, ``(25, 4)``: every OSC field is whole
    words, so a batch of skeletons is read (``kuatro.server.intake``) or written (``wire.scene``) as
    words at these offsets."""
    parts, words, at = [], [], 0
    for name in JOINTS:
        raw = encode_string(name)
        parts += [raw, b"\x00" * 16]
        at += len(raw) // 4
        words.append(range(at, at + 4))
        at += 4
    return b"".join(parts), np.array(words, dtype=np.intp)


JOINT_BLOCK, JOINT_WORDS = _joint_block()
#: a joint block's words, and the words of its numbers in order (x, y, z, c of each joint)
BLOCK_WORDS = len(JOINT_BLOCK) // 4
NUMBER_WORDS = JOINT_WORDS.ravel()


def decode_joint_blocks(raw: bytes, n: int) -> tuple[np.ndarray, bool]:
    """``n`` joint blocks joined in ``raw`` (each laid out as ``JOINT_BLOCK``, its numbers
    big-endian float32): their numbers as ``(n, 25, 4)`` float64 x, y, z, confidence, and whether
    every number is finite and every confidence in [0, 1] (the batch's test that every skeleton
    is good; a caller looks at each one only when it is not). The names are not looked at."""
    # (a sender's signalling NaN, or an infinity and its negative summed: refused, not warned of)
    with np.errstate(invalid="ignore"):
        values = (
            np.frombuffer(raw, dtype=">f4")
            .reshape(n, BLOCK_WORDS)[:, NUMBER_WORDS]
            .reshape(n, N_JOINTS, 4)
            .astype(np.float64)
        )
        conf = values[:, :, 3]
        # (a NaN or an infinity anywhere makes the sum so: float32s cannot overflow a float64 sum;
        # a NaN confidence the minimum)
        return values, bool(math.isfinite(values.sum()) and conf.min() >= 0 and conf.max() <= 1)


@dataclass(frozen=True, slots=True)
class RegisterDevice:
    client_id: str
    sensor_type: str


@dataclass(frozen=True, slots=True)
class NewUser:
    client_id: str
    user_id: int
    centre: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class LostUser:
    client_id: str
    user_id: int


@dataclass(frozen=True, slots=True)
class Joints:
    """One skeleton: ``positions`` (25, 3) NaN where unreported, ``confidence`` (25,)."""

    client_id: str
    user_id: int
    positions: np.ndarray
    confidence: np.ndarray


@dataclass(frozen=True, slots=True)
class Hand:
    client_id: str
    user_id: int
    hand: int  # 0 left, 1 right
    state: HandState


@dataclass(frozen=True, slots=True)
class ViewRegistration:
    host: str
    port: int
    register: bool


ClientRecord = RegisterDevice | NewUser | LostUser | Joints | Hand
Record = ClientRecord | ViewRegistration

_NUMBER = (int, float)
_NUMBER_TYPES = {int, float}
_STR = {str}


def _is_number(v: Any) -> bool:
    return isinstance(v, _NUMBER) and not isinstance(v, bool)


def _client_and_user(address: str, args: tuple[Any, ...]) -> tuple[str, int]:
    if len(args) < 2 or not isinstance(args[0], str) or not isinstance(args[1], int) or isinstance(args[1], bool):
        raise BadInput("wrong-types", f"{address} expects [s client_id, i user_id, ...]")
    if not args[0]:
        raise BadInput("wrong-types", f"{address}: empty client_id")
    if not 0 <= args[1] <= MAX_CLIENT_USER_ID:
        raise BadInput("bad-user-id", f"{address}: user_id {args[1]} out of range 0..{MAX_CLIENT_USER_ID}")
    return args[0], args[1]


def _finite(address: str, values: tuple[Any, ...]) -> None:
    try:
        finite = all(map(math.isfinite, values))
    except OverflowError:  # an int beyond float range (possible from JSON takes, not OSC)
        finite = False
    if not finite:
        raise BadInput("non-finite", f"{address}: NaN or infinite number")


_get_joint = JOINT_INDEX.__getitem__


def parse_joint_args(address: str, args: tuple[Any, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The joint part of ``/jointCoordinates`` (``s name, f x, f y, f z, f c`` repeated) →
    ``(positions (25, 3), confidence (25,))``. Raises ``BadInput``."""
    body = args
    if not body or len(body) % 5:
        raise BadInput(
            "wrong-types", f"{address}: joints come as 1 to 25 groups of [s name, f x, f y, f z, f confidence]"
        )
    names = body[0::5]
    numbers = body[1::5] + body[2::5] + body[3::5] + body[4::5]
    if len(names) > N_JOINTS:
        raise BadInput("wrong-types", f"{address}: {len(names)} joints, at most {N_JOINTS}")
    # type() rather than isinstance: bools are ints to isinstance, and this runs per message
    if not set(map(type, names)) <= _STR or not set(map(type, numbers)) <= _NUMBER_TYPES:
        raise BadInput("wrong-types", f"{address}: joints come as [s name, f x, f y, f z, f confidence]")
    _finite(address, numbers)
    try:
        index = np.fromiter(map(_get_joint, names), dtype=np.intp, count=len(names))
    except KeyError as e:
        raise BadInput("unknown-joint", f"{address}: unknown joint {e.args[0]!r}") from None
    if len(np.unique(index)) != len(index):
        raise BadInput("duplicate-joint", f"{address}: a joint is reported twice")
    values = np.array(numbers, dtype=np.float64).reshape(4, -1)
    positions = np.full((N_JOINTS, 3), np.nan)
    confidence = np.zeros(N_JOINTS)
    positions[index] = values[:3].T
    conf = values[3]
    if ((conf < 0) | (conf > 1)).any():
        raise BadInput("bad-confidence", f"{address}: confidence outside [0, 1]")
    confidence[index] = conf
    return positions, confidence


def joints_from_values(client_id: str, user_id: int, values: np.ndarray) -> Joints:
    """A full skeleton from the fast decoder (``(25, 4)`` x, y, z, confidence) with the same
    checks as ``parse_client_message``. Raises ``BadInput``."""
    address = "/jointCoordinates"
    _client_and_user(address, (client_id, user_id))
    if not np.isfinite(values).all():
        raise BadInput("non-finite", f"{address}: NaN or infinite number")
    conf = values[:, 3]
    if ((conf < 0) | (conf > 1)).any():
        raise BadInput("bad-confidence", f"{address}: confidence outside [0, 1]")
    return Joints(client_id, user_id, values[:, :3].copy(), conf.copy())


_HAND_RANGE = (min(HandState), max(HandState))


def check_body_frame(frame: BodyFrame) -> np.ndarray:
    """Check an in-process body frame as the wire checks messages: its shapes, user ids
    (0..MAX_CLIENT_USER_ID, unique, so at most that many bodies), coordinates (finite, or NaN
    for a joint not reported), confidences (within [0, 1]) and hand states. Returns which joints
    are reported ``(n, 25)``. Raises ``BadInput``."""
    what = "body frame"
    ids, pos, conf, hands = frame.ids, frame.positions, frame.confidence, frame.hands
    n = len(ids)
    if ids.ndim != 1 or pos.shape != (n, N_JOINTS, 3) or conf.shape != (n, N_JOINTS) or hands.shape != (n, 2):
        raise BadInput(
            "wrong-types", f"{what}: expected ids (n,), positions (n, 25, 3), confidence (n, 25), hands (n, 2)"
        )
    if n == 0:
        return np.zeros((0, N_JOINTS), dtype=bool)
    # A frame holds a handful of bodies: their ids and hands are checked as Python ints, the
    # joints with a few whole-array reductions (this runs per frame of every sensor).
    id_list = ids.tolist()
    if not all(type(u) is int and 0 <= u <= MAX_CLIENT_USER_ID for u in id_list):
        raise BadInput("bad-user-id", f"{what}: user ids must be whole numbers 0..{MAX_CLIENT_USER_ID}")
    if len(set(id_list)) != n:
        raise BadInput("bad-user-id", f"{what}: a user id is given twice")
    reported = np.isfinite(pos).all(axis=2)
    if not reported.all() and np.isinf(pos).any():
        raise BadInput("non-finite", f"{what}: infinite coordinate")
    low, high = conf.min(), conf.max()
    if not (0.0 <= low and high <= 1.0):  # False for NaN too
        if not np.isfinite(conf).all():
            raise BadInput("non-finite", f"{what}: NaN or infinite confidence")
        raise BadInput("bad-confidence", f"{what}: confidence outside [0, 1]")
    hand_list = hands.ravel().tolist()
    if min(hand_list) < _HAND_RANGE[0] or max(hand_list) > _HAND_RANGE[1]:
        raise BadInput("bad-hand-state", f"{what}: hand states must be HandState values")
    return reported


def parse_client_message(address: str, args: tuple[Any, ...]) -> Record:
    """Check one Client→Server or View→Server message (SPEC.md §2). Raises ``BadInput``."""
    if address == "/jointCoordinates":
        client_id, user_id = _client_and_user(address, args)
        positions, confidence = parse_joint_args(address, args[2:])
        return Joints(client_id, user_id, positions, confidence)
    if address == "/handState":
        client_id, user_id = _client_and_user(address, args)
        if len(args) != 4 or not isinstance(args[2], str) or not isinstance(args[3], str):
            raise BadInput("wrong-types", "/handState expects [s client_id, i user_id, s hand, s state]")
        if args[2] not in HANDS:
            raise BadInput("bad-hand-state", f"/handState: hand {args[2]!r} is not 'left' or 'right'")
        try:
            state = HandState.parse(args[3])
        except ValueError:
            raise BadInput(
                "bad-hand-state", f"/handState: state {args[3]!r} is not one of {', '.join(HAND_STATE_NAMES)}"
            ) from None
        return Hand(client_id, user_id, HANDS.index(args[2]), state)
    if address == "/newUser":
        client_id, user_id = _client_and_user(address, args)
        if len(args) != 5 or not all(map(_is_number, args[2:])):
            raise BadInput("wrong-types", "/newUser expects [s client_id, i user_id, f x, f y, f z]")
        _finite(address, args[2:])
        return NewUser(client_id, user_id, (float(args[2]), float(args[3]), float(args[4])))
    if address == "/lostUser":
        client_id, user_id = _client_and_user(address, args)
        if len(args) != 2:
            raise BadInput("wrong-types", "/lostUser expects [s client_id, i user_id]")
        return LostUser(client_id, user_id)
    if address == "/registerDevice":
        if len(args) != 2 or not all(isinstance(a, str) for a in args) or not args[0]:
            raise BadInput("wrong-types", "/registerDevice expects [s client_id, s sensor_type]")
        return RegisterDevice(args[0], args[1])
    if address in ("/registerView", "/unregisterView"):
        if len(args) != 2 or not isinstance(args[0], str) or not isinstance(args[1], int) or isinstance(args[1], bool):
            raise BadInput("wrong-types", f"{address} expects [s ip, i port]")
        if not 0 < args[1] < 65536:
            raise BadInput("wrong-types", f"{address}: port {args[1]} out of range")
        return ViewRegistration(args[0], args[1], address == "/registerView")
    raise BadInput("unknown-address", f"unknown address {address!r}")


# ------------------------------------------------------------------------- building messages

_JOINT_NAMES = np.array(JOINTS, dtype=object)


def joint_args(positions: np.ndarray, confidence: np.ndarray) -> list[Any]:
    """``[name, x, y, z, c, ...]`` for the reported joints (confidence > 0 or finite position)
    of one body, in joint order: the tail of a ``/jointCoordinates`` message."""
    reported = np.isfinite(positions).all(axis=1)
    idx = np.flatnonzero(reported)
    table = np.empty((len(idx), 5), dtype=object)
    table[:, 0] = _JOINT_NAMES[idx]
    table[:, 1:4] = positions[idx].astype(np.float64)
    table[:, 4] = np.clip(confidence[idx], 0.0, 1.0).astype(np.float64)
    return table.ravel().tolist()


def client_joint_message(client_id: str, user_id: int, positions: np.ndarray, confidence: np.ndarray) -> Message:
    return ("/jointCoordinates", (client_id, int(user_id), *joint_args(positions, confidence)))


def client_hand_messages(client_id: str, user_id: int, left: HandState, right: HandState) -> list[Message]:
    return [
        ("/handState", (client_id, int(user_id), "left", HandState(left).label)),
        ("/handState", (client_id, int(user_id), "right", HandState(right).label)),
    ]
