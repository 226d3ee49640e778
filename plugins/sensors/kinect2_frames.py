"""Kinect v2 body frames → Kuatro ``BodyFrame``s.

Pure logic shared by the real Kinect (``plugins/sensors/kinect2.py``, through PyKinect2) and by
the replay of the JSON body frames that the Node ``kinect2`` module and Kinectron emit. A body
becomes a ``KinectBody`` of arrays (25 joints in ``JointType`` order, which is SPEC.md §1's
order); a ``Kinect2Tracker`` keeps the tracking id → user id map of one sensor and turns each
frame into a ``BodyFrame`` (whose wire messages ``kuatro.wire.client`` makes).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.skeleton import N_JOINTS, HandState

MAX_BODIES = 6  # the Kinect v2 tracks at most six bodies; their user ids are 0..5

# Kinect TrackingState (NotTracked 0, Inferred 1, Tracked 2) → SPEC.md §1 confidence.
TRACKING_CONFIDENCE = np.array([0.0, 0.5, 1.0])

# Kinect HandState (Unknown 0, NotTracked 1, Open 2, Closed 3, Lasso 4) → HandState. SPEC has no
# "not tracked" hand: a hand the sensor cannot see is as good as unknown.
KINECT_HAND_STATES: tuple[HandState, ...] = (
    HandState.UNKNOWN,
    HandState.UNKNOWN,
    HandState.OPEN,
    HandState.CLOSED,
    HandState.LASSO,
)

TICKS_PER_S = 10_000_000  # Kinect RelativeTime is a TimeSpan in 100 ns ticks


def hand_state(kinect_value: int) -> HandState:
    """A Kinect ``HandState`` integer (0..4) as a ``HandState``; raises ``ValueError``."""
    if (
        isinstance(kinect_value, bool)
        or not isinstance(kinect_value, (int, np.integer))
        or not 0 <= kinect_value < len(KINECT_HAND_STATES)
    ):
        raise ValueError(f"Kinect hand state {kinect_value!r} is not one of 0..{len(KINECT_HAND_STATES) - 1}")
    return KINECT_HAND_STATES[int(kinect_value)]


@dataclass(frozen=True, slots=True)
class KinectBody:
    """One tracked body of one Kinect v2 body frame.

    ``positions`` (25, 3) camera space in metres; ``confidence`` (25,) per SPEC.md §1, 0 for
    joints not tracked; ``slot`` the body's index 0..5 in the frame (``bodyIndex``).
    """

    tracking_id: str
    slot: int
    positions: np.ndarray
    confidence: np.ndarray
    hand_left: HandState = HandState.UNKNOWN
    hand_right: HandState = HandState.UNKNOWN

    @classmethod
    def from_arrays(
        cls,
        tracking_id: int | str,
        slot: int,
        positions: Any,
        tracking_state: Any,
        hand_left: int = 0,
        hand_right: int = 0,
    ) -> KinectBody:
        """From Kinect values: ``tracking_state`` (25,) of 0/1/2, hand states as Kinect ints.
        Joints not tracked, or with non-finite coordinates, get NaN and confidence 0."""
        pos = np.array(positions, dtype=np.float64).reshape(N_JOINTS, 3)
        state = np.asarray(tracking_state)
        if state.shape != (N_JOINTS,) or not np.issubdtype(state.dtype, np.integer):
            raise ValueError(f"tracking states must be {N_JOINTS} integers, got {state!r}")
        if ((state < 0) | (state > 2)).any():
            raise ValueError("tracking states must be 0 (not tracked), 1 (inferred) or 2 (tracked)")
        confidence = TRACKING_CONFIDENCE[state]
        confidence[~np.isfinite(pos).all(axis=1)] = 0.0
        pos[confidence == 0] = np.nan
        return cls(str(tracking_id), int(slot), pos, confidence, hand_state(hand_left), hand_state(hand_right))


# ------------------------------------------------------------------------------ PyKinect2


def body_from_pykinect(body: Any, slot: int) -> KinectBody:
    """A tracked PyKinect2 ``KinectBody`` (``tracking_id``, ``hand_left_state``,
    ``hand_right_state`` and ``joints``: 25 ``_Joint`` with ``Position.x/y/z`` and
    ``TrackingState``) as a ``KinectBody``.

    PyKinect2 hands ``joints`` over as a ctypes pointer to an array of ``_Joint`` structs; it is
    read as one numpy record array (no per-joint attribute access). Anything else indexable
    (a list of joint objects) is read joint by joint.
    """
    positions, states = _joint_arrays(body.joints)
    return KinectBody.from_arrays(
        body.tracking_id, slot, positions, states, int(body.hand_left_state), int(body.hand_right_state)
    )


def _joint_arrays(joints: Any) -> tuple[np.ndarray, np.ndarray]:
    try:
        records = np.ctypeslib.as_array(joints, shape=(N_JOINTS,))
        position = records["Position"]
        xyz = np.stack([position["x"], position["y"], position["z"]], axis=-1)
        return xyz.astype(np.float64), records["TrackingState"].astype(np.intp)
    except (TypeError, ValueError, KeyError, IndexError, AttributeError):
        pass
    picked = [joints[j] for j in range(N_JOINTS)]
    xyz = np.array([(p.x, p.y, p.z) for p in map(operator.attrgetter("Position"), picked)], dtype=np.float64)
    states = np.fromiter(map(int, map(operator.attrgetter("TrackingState"), picked)), dtype=np.intp, count=N_JOINTS)
    return xyz, states


# ------------------------------------------------------------------------ Kinect JSON frames

_CAMERA_XYZ = operator.itemgetter("cameraX", "cameraY", "cameraZ")


def body_from_json(obj: Mapping[str, Any]) -> KinectBody | None:
    """One body of a Node ``kinect2`` / Kinectron frame, or None when it is not tracked.

    That format has no per-joint tracking state: every joint it gives counts as tracked.
    Raises ``ValueError`` naming what is wrong.
    """
    if not isinstance(obj, Mapping):
        raise ValueError(f"a body must be an object, got {type(obj).__name__}")
    if not obj.get("tracked"):
        return None
    slot = obj.get("bodyIndex")
    if isinstance(slot, bool) or not isinstance(slot, int) or not 0 <= slot < MAX_BODIES:
        raise ValueError(f"bodyIndex must be 0..{MAX_BODIES - 1}, got {slot!r}")
    tracking_id = obj.get("trackingId")
    if not isinstance(tracking_id, (str, int)) or isinstance(tracking_id, bool):
        raise ValueError(f"body {slot}: trackingId must be a number or a string, got {tracking_id!r}")
    joints = obj.get("joints")
    if not isinstance(joints, list) or len(joints) != N_JOINTS or not all(isinstance(j, Mapping) for j in joints):
        raise ValueError(f"body {slot}: joints must be a list of {N_JOINTS} objects")
    try:
        xyz = np.array(list(map(_CAMERA_XYZ, joints)), dtype=np.float64)
    except KeyError as e:
        raise ValueError(f"body {slot}: a joint has no {e.args[0]}") from None
    except (TypeError, ValueError):
        raise ValueError(f"body {slot}: cameraX/Y/Z must be numbers") from None
    tracked = np.full(N_JOINTS, 2, dtype=np.intp)
    try:
        return KinectBody.from_arrays(
            tracking_id, slot, xyz, tracked, obj.get("leftHandState", 0), obj.get("rightHandState", 0)
        )
    except ValueError as e:
        raise ValueError(f"body {slot}: {e}") from None


def frames_from_json(data: Any) -> list[Any]:
    """The frames of a Kinect JSON document: ``[[frame, ...], ...]`` (Node ``kinect2`` module
    recordings), ``[frame, ...]`` or a single ``frame``; a frame is ``{"bodies": [...]}``."""
    if isinstance(data, Mapping) and "bodies" in data:
        return [data]
    if not isinstance(data, list):
        raise ValueError("expected a list of body frames")
    if data and all(isinstance(item, list) for item in data):
        return [frame for inner in data for frame in inner]
    return data


def bodies_from_json_frame(frame: Any) -> list[KinectBody]:
    """The tracked bodies of one JSON frame. Raises ``ValueError``."""
    if not isinstance(frame, Mapping) or not isinstance(frame.get("bodies"), list):
        raise ValueError('a frame must be an object with a "bodies" list')
    bodies = [body_from_json(b) for b in frame["bodies"]]
    return [b for b in bodies if b is not None]


def looks_like_kinect_json(head: bytes) -> bool:
    """True when a file's first bytes look like Kinect JSON body frames rather than a take
    (a take starts with its header object, Kinect frames with a list)."""
    return head.lstrip()[:1] == b"["


# ---------------------------------------------------------------------------- conversion


class Kinect2Tracker:
    """Successive body frames of one Kinect v2 → ``BodyFrame``s with stable user ids.

    Each tracking id gets a user id 0..5 for as long as it is tracked: its body slot when that
    id is free (so user id = ``bodyIndex``), else the lowest free one. A body gets its id on the
    first frame where it reports a joint; the wire's ``/newUser`` and ``/lostUser`` follow from
    the ids (``kuatro.wire.client``).
    """

    def __init__(self) -> None:
        self._users: dict[str, int] = {}  # tracking id → user id

    @property
    def users(self) -> dict[str, int]:
        """Tracking id → user id of the bodies being tracked."""
        return dict(self._users)

    def frame(self, bodies: Iterable[KinectBody], t: float, stamp: float = math.nan) -> BodyFrame:
        """The ``BodyFrame`` of one Kinect frame, bodies in frame order. A body with no tracked
        joint keeps its id if it has one (it is still there) and is not given one before it has
        a joint; bodies beyond six (not a Kinect v2 frame) are left out."""
        bodies = list(bodies)
        present = {b.tracking_id for b in bodies}
        freed = {self._users.pop(tid) for tid in [tid for tid in self._users if tid not in present]}
        reassigned: list[int] = []  # a freed id claimed again at once: lost, then new
        kept: list[tuple[int, KinectBody]] = []
        for body in bodies:
            user = self._users.get(body.tracking_id)
            if user is None:
                if not (body.confidence > 0).any():
                    continue
                user = self._claim(body.slot)
                if user is None:
                    continue
                self._users[body.tracking_id] = user
                if user in freed:
                    reassigned.append(user)
            kept.append((user, body))
        return BodyFrame.of(
            t,
            [user for user, _ in kept],
            np.array([b.positions for _, b in kept]).reshape(-1, N_JOINTS, 3),
            np.array([b.confidence for _, b in kept]).reshape(-1, N_JOINTS),
            np.array([(int(b.hand_left), int(b.hand_right)) for _, b in kept], dtype=np.int8).reshape(-1, 2),
            stamp=stamp,
            reassigned=tuple(reassigned),
        )

    def _claim(self, slot: int) -> int | None:
        taken = set(self._users.values())
        if 0 <= slot < MAX_BODIES and slot not in taken:
            return slot
        return next((u for u in range(MAX_BODIES) if u not in taken), None)


# ------------------------------------------------------------------------------- timing


class RelativeTimeMap:
    """Maps a sensor's relative frame times (Kinect ``RelativeTime``, 100 ns ticks from an
    arbitrary origin) onto the run's clock.

    A frame reaches us some time after it was captured, never before, so the offset between
    the two clocks is the smallest ``arrival - relative`` seen: delays only make that difference
    larger. The estimate may creep up by ``drift_per_s`` per second so that a slowly drifting
    sensor clock is followed. Mapped times never decrease and never lie in the future.
    """

    def __init__(self, drift_per_s: float = 1e-4) -> None:
        self.drift_per_s = drift_per_s
        self._offset = math.inf
        self._last_arrival = -math.inf
        self._last_t = -math.inf

    def map(self, relative_ticks: int | float, arrival_t: float) -> float:
        relative_s = float(relative_ticks) / TICKS_PER_S
        if math.isfinite(self._offset):
            self._offset += self.drift_per_s * max(0.0, arrival_t - self._last_arrival)
        self._offset = min(self._offset, arrival_t - relative_s)
        self._last_arrival = arrival_t
        t = min(max(relative_s + self._offset, self._last_t), arrival_t)
        self._last_t = t
        return t
