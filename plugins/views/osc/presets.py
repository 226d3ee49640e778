"""The OSC presets of SPEC.md §7: the fused scene in the messages that tools artists already own
expect — Wekinator, TouchDesigner's Kinect CHOP, KinectV2-OSC and OSCeleton.

Every message is built with the preset's own type tags (``kuatro.osc.encode_typed`` through a
``MessageTable``), so a receiver that wants floats never gets an int, whatever Python's types.

Who is "first", and who is ``p1``: ``Arrivals`` keeps the people in their order of arrival
(a person leaves that order only when the server reports them lost). Wekinator's inputs follow
the earliest arrival still in the frame. TouchDesigner's ``p1``…``p6`` are player slots, as in
the Kinect CHOP: a newcomer takes the lowest free slot and keeps it until lost, so a network
that follows ``p2`` keeps following the same person when ``p1`` leaves.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import ClassVar

import numpy as np

from kuatro import encode_typed
from kuatro.plugins.views.osc.table import Arg, Message, MessageTable
from kuatro.scene import SceneFrame
from kuatro.skeleton import JOINT_INDEX, JOINTS, N_JOINTS

# ------------------------------------------------------------------------------ joint names

#: TouchDesigner's Kinect CHOP (Kinect 2) channel base names, in SPEC.md §1 joint order, as the
#: CHOP writes them (``p1/hip:tx`` ... ``p1/thumb_r:tz``; a recorded CHOP export lists exactly
#: these 25, with SpineBase as ``hip``, SpineMid as ``spine``, SpineShoulder as ``shoulder_c``).
TOUCHDESIGNER_JOINTS: tuple[str, ...] = (
    "hip",
    "spine",
    "neck",
    "head",
    "shoulder_l",
    "elbow_l",
    "wrist_l",
    "hand_l",
    "shoulder_r",
    "elbow_r",
    "wrist_r",
    "hand_r",
    "hip_l",
    "knee_l",
    "ankle_l",
    "foot_l",
    "hip_r",
    "knee_r",
    "ankle_r",
    "foot_r",
    "shoulder_c",
    "handtip_l",
    "thumb_l",
    "handtip_r",
    "thumb_r",
)

#: OSCeleton's (OpenNI/NITE) joint names for the Kinect v2 joints that have one: the names both
#: its README lists and its code sends (Sensebloom/OSCeleton). OpenNI has no thumbs, no pelvis
#: joint that NITE tracks (the code's ``waist`` is never sent by NITE and not documented), no
#: point between the shoulders distinct from its ``neck``, and its finger joint is spelt
#: ``l_finger`` in the README but ``l_fingertip`` in the code, so SpineBase, SpineShoulder, the
#: hand tips and the thumbs are not sent. SpineMid is NITE's ``torso``. Sides are the person's
#: own, as in Kinect v2 (OSCeleton's mirror mode is a display choice, not a renaming).
OSCELETON_JOINTS: dict[str, str] = {
    "Head": "head",
    "Neck": "neck",
    "SpineMid": "torso",
    "ShoulderLeft": "l_shoulder",
    "ElbowLeft": "l_elbow",
    "WristLeft": "l_wrist",
    "HandLeft": "l_hand",
    "ShoulderRight": "r_shoulder",
    "ElbowRight": "r_elbow",
    "WristRight": "r_wrist",
    "HandRight": "r_hand",
    "HipLeft": "l_hip",
    "KneeLeft": "l_knee",
    "AnkleLeft": "l_ankle",
    "FootLeft": "l_foot",
    "HipRight": "r_hip",
    "KneeRight": "r_knee",
    "AnkleRight": "r_ankle",
    "FootRight": "r_foot",
}
OSCELETON_UNMAPPED: tuple[str, ...] = tuple(j for j in JOINTS if j not in OSCELETON_JOINTS)

#: KinectV2-OSC sends ``TrackingState.ToString()`` and ``HandState``/``TrackingConfidence``
#: names of the Kinect SDK 2.0 (microcosm/KinectV2-OSC, Model/Network/MessageBuilder.cs).
TRACKING_STATES = ("Tracked", "Inferred", "NotTracked")
KINECT_HAND_STATES = ("Unknown", "NotTracked", "Open", "Closed", "Lasso")
KINECT_CONFIDENCES = ("High", "Low")
#: Kuatro's HandState (unknown, open, closed, lasso) → index into KINECT_HAND_STATES
_HAND_TO_KINECT = np.array([0, 2, 3, 4], dtype=np.int64)


def tracking_codes(positions: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Index into ``TRACKING_STATES`` per joint: SPEC.md §1 confidences 1.0 / 0.5 / 0.0 (other
    sensors' values split halfway between), NotTracked also for an unreported joint."""
    code = np.where(confidence >= 0.75, 0, np.where(confidence > 0.25, 1, 2))
    return np.where(np.isfinite(positions).all(axis=-1), code, 2).astype(np.int64)


# ------------------------------------------------------------------------------ arrivals


class Arrivals:
    """People in order of arrival, and stable slots 1, 2, ... (lowest free on arrival)."""

    def __init__(self) -> None:
        self.order: list[int] = []
        self.slot: dict[int, int] = {}

    def update(self, frame: SceneFrame) -> None:
        for pid in frame.lost_users:
            if pid in self.slot:
                self.order.remove(pid)
                del self.slot[pid]
        taken = set(self.slot.values())
        for pid in frame.user_ids.tolist():
            if pid not in self.slot:
                n = 1
                while n in taken:
                    n += 1
                taken.add(n)
                self.slot[pid] = n
                self.order.append(pid)

    def first_row(self, frame: SceneFrame) -> int | None:
        """Row in ``frame`` of the earliest arrival who is in it, or None."""
        present = {pid: i for i, pid in enumerate(frame.user_ids.tolist())}
        for pid in self.order:
            if pid in present:
                return present[pid]
        return None


# ------------------------------------------------------------------------------ presets


class Preset:
    """Turns successive frames into datagrams. ``encode`` is called once per frame."""

    name: ClassVar[str] = ""
    default_port: ClassVar[int] = 7001

    def __init__(self, *, coordinates: str = "metres") -> None:
        self.arrivals = Arrivals()
        self.coordinates = coordinates
        self._tables: dict[object, MessageTable] = {}
        self.lost_slots: dict[int, int] = {}

    def encode(self, frame: SceneFrame) -> list[bytes]:
        #: the slots of the people lost in this frame, read before ``arrivals`` forgets them
        self.lost_slots = {pid: self.arrivals.slot[pid] for pid in frame.lost_users if pid in self.arrivals.slot}
        self.arrivals.update(frame)
        out = self._encode(frame)
        for pid in frame.lost_users:
            self._tables.pop(pid, None)
        return out

    def _encode(self, frame: SceneFrame) -> list[bytes]:
        raise NotImplementedError

    def _table(self, key: object, build: Callable[[], Iterable[Message]]) -> MessageTable:
        """The table of ``key`` (a person, a slot), built by ``build()`` the first time."""
        table = self._tables.get(key)
        if table is None:
            if len(self._tables) > 256:  # bounded: people come and go for hours
                self._tables.clear()
            table = self._tables[key] = MessageTable(list(build()))
        return table

    def _people(
        self, keys: list[object], build: Callable[[object], Iterable[Message]], float_stride: int, int_stride: int = 0
    ) -> MessageTable:
        """One table for the people ``keys`` of a frame, in order, each reading ``float_stride``
        floats and ``int_stride`` ints; rebuilt (from the cached per-person tables) only when
        who is there changes."""
        stacked = self._tables.get(("stack", tuple(keys)))
        if stacked is None:
            tables = [self._table(k, lambda k=k: build(k)) for k in keys]  # type: ignore[misc]
            n = len(tables)
            stacked = MessageTable.stack(tables, [float_stride] * n, [int_stride] * n)
            self._tables = {
                k: v for k, v in self._tables.items() if not (isinstance(k, tuple) and k and k[0] == "stack")
            }
            self._tables[("stack", tuple(keys))] = stacked
        return stacked


class Wekinator(Preset):
    """``/wek/inputs`` with 75 float32: the first person's joints, x y z each, in SPEC.md §1
    order; zeros for unreported joints and when nobody is there. One message per frame."""

    name = "wekinator"
    default_port = 6448
    ADDRESS = "/wek/inputs"
    N_INPUTS = 3 * N_JOINTS

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.table = MessageTable([Message(self.ADDRESS, tuple(Arg("f", slot=i) for i in range(self.N_INPUTS)))])

    def _encode(self, frame: SceneFrame) -> list[bytes]:
        row = self.arrivals.first_row(frame)
        values = np.zeros(self.N_INPUTS) if row is None else frame.positions[row].reshape(-1)
        return self.table.datagrams(values)


class TouchDesigner(Preset):
    """The Kinect CHOP's channels as OSC, one float message each: ``/p{n}/id`` (the person's id
    + 1, so that 0 means nobody, as the CHOP's channel reads with no player) and
    ``/p{n}/{joint}:tx|ty|tz`` in metres, n = 1…6 (player slots, see the module docstring).
    Unreported joints are left out (an OSC In CHOP holds the last value). When a person is lost,
    ``/p{n}/id 0``."""

    name = "touchdesigner"
    PLAYERS = 6

    @staticmethod
    def messages(n: int) -> list[Message]:
        out = [Message(f"/p{n}/id", (Arg("f", slot=3 * N_JOINTS),))]
        for j, joint in enumerate(TOUCHDESIGNER_JOINTS):
            for a, axis in enumerate("xyz"):
                out.append(Message(f"/p{n}/{joint}:t{axis}", (Arg("f", slot=3 * j + a),)))
        return out

    def _encode(self, frame: SceneFrame) -> list[bytes]:
        out: list[bytes] = []
        rows = [i for i, pid in enumerate(frame.user_ids.tolist()) if self.arrivals.slot[pid] <= self.PLAYERS]
        if rows:
            slots = [self.arrivals.slot[int(frame.user_ids[i])] for i in rows]
            keys = [("p", n) for n in slots]
            table = self._people(keys, lambda key: self.messages(key[1]), 3 * N_JOINTS + 1)  # type: ignore[index]
            ids = frame.user_ids[rows].astype(float) + 1.0
            values = np.concatenate([frame.positions[rows].reshape(len(rows), -1), ids[:, None]], axis=1)
            send = np.concatenate(
                [np.ones((len(rows), 1), dtype=bool), np.isfinite(frame.positions[rows]).reshape(len(rows), -1)], axis=1
            )
            out.extend(table.datagrams(values.reshape(-1), send=send.reshape(-1)))
        for pid in frame.lost_users:
            n = self.lost_slots.get(pid)
            if n is not None and n <= self.PLAYERS:
                out.append(encode_typed(f"/p{n}/id", "f", [0.0]))
        return out


class KinectV2Osc(Preset):
    """microcosm/KinectV2-OSC's messages, every frame, per person:
    ``/bodies/{id}/joints/{JointType} [f x, f y, f z, s Tracked|Inferred|NotTracked]`` for all 25
    joints (an unreported joint: 0, 0, 0, NotTracked) and ``/bodies/{id}/hands/{Left|Right}
    [s Unknown|NotTracked|Open|Closed|Lasso, s High|Low]`` (NotTracked when the hand joint is
    not reported; confidence High when the state is known). ``{id}`` is Kuatro's person id."""

    name = "kinectv2-osc"
    default_port = 12345

    @staticmethod
    def messages(pid: int) -> list[Message]:
        out = []
        for j, joint in enumerate(JOINTS):
            args = tuple(Arg("f", slot=3 * j + a) for a in range(3)) + (Arg("s", slot=j, options=TRACKING_STATES),)
            out.append(Message(f"/bodies/{pid}/joints/{joint}", args))
        for h, hand in enumerate(("Left", "Right")):
            state = Arg("s", slot=N_JOINTS + h, options=KINECT_HAND_STATES)
            conf = Arg("s", slot=N_JOINTS + 2 + h, options=KINECT_CONFIDENCES)
            out.append(Message(f"/bodies/{pid}/hands/{hand}", (state, conf)))
        return out

    _HAND_JOINTS = np.array([JOINT_INDEX["HandLeft"], JOINT_INDEX["HandRight"]])

    def _encode(self, frame: SceneFrame) -> list[bytes]:
        if not len(frame):
            return []
        codes = tracking_codes(frame.positions, frame.confidence)  # (n, 25)
        hands = frame.hands.astype(np.int64)  # (n, 2) HandState
        state = np.where(codes[:, self._HAND_JOINTS] == 2, 1, _HAND_TO_KINECT[np.clip(hands, 0, 3)])
        confidence = np.where(hands == 0, 1, 0)
        ints = np.concatenate([codes, state, confidence], axis=1)
        ids = frame.user_ids.tolist()
        table = self._people(ids, self.messages, 3 * N_JOINTS, ints.shape[1])  # type: ignore[arg-type]
        return table.datagrams(frame.positions.reshape(-1), ints.reshape(-1))


class Osceleton(Preset):
    """Sensebloom/OSCeleton's messages: ``/joint [s name, i user, f x, f y, f z]`` for each
    mapped joint with confidence ≥ 0.5 (OSCeleton leaves out the others), ``/new_user [i]`` and
    ``/new_skel [i]`` when a person arrives, ``/lost_user [i]`` when lost.

    ``coordinates=osceleton`` (the default) applies OSCeleton's own scaling, so that its
    patches work unchanged: x = (1.28 − x_m) / 2.56 and y = (1.28 − y_m) / 2.56 (about 0…1 across
    the view, mirrored), z = 0.78125 · z_m. That scaling is for a Kinect's camera space; when
    the output is a stage frame (``stage`` true: the calibration has one; y is the height above
    the floor), the positions are first seen from a virtual Kinect on the audience's side,
    ``VIRTUAL_KINECT`` (1 m up, 3 m in front of the stage's origin, looking along +z, so its axes
    are the stage's), so the ranges stay OSCeleton's 0…1 whatever the frame.
    ``coordinates=metres`` sends the output frame as is.
    """

    name = "osceleton"
    default_port = 7110
    _ROWS = np.array([JOINT_INDEX[j] for j in OSCELETON_JOINTS])

    #: Where the virtual Kinect of a stage frame is: (x, y, z) metres in the stage frame.
    VIRTUAL_KINECT = np.array([0.0, 1.0, -3.0])

    def __init__(self, *, coordinates: str = "osceleton", stage: bool = False) -> None:
        super().__init__(coordinates=coordinates)
        self.stage = stage

    @staticmethod
    def messages(pid: int) -> list[Message]:
        return [
            Message(
                "/joint", (Arg("s", value=name), Arg("i", value=pid), *(Arg("f", slot=3 * k + a) for a in range(3)))
            )
            for k, name in enumerate(OSCELETON_JOINTS.values())
        ]

    def scale(self, positions: np.ndarray) -> np.ndarray:
        if self.coordinates == "metres":
            return positions
        if self.stage:
            positions = positions - self.VIRTUAL_KINECT
        out = np.empty_like(positions)
        out[..., 0] = (1.28 - positions[..., 0]) / 2.56
        out[..., 1] = (1.28 - positions[..., 1]) / 2.56
        out[..., 2] = positions[..., 2] * 0.78125
        return out

    def _encode(self, frame: SceneFrame) -> list[bytes]:
        out: list[bytes] = []
        for pid in frame.new_users:
            out.append(encode_typed("/new_user", "i", [int(pid)]))
            out.append(encode_typed("/new_skel", "i", [int(pid)]))
        if len(frame):
            pos = self.scale(frame.positions[:, self._ROWS])  # (n, 22, 3)
            send = (frame.confidence[:, self._ROWS] >= 0.5) & np.isfinite(pos).all(axis=-1)
            table = self._people(frame.user_ids.tolist(), self.messages, 3 * len(self._ROWS))  # type: ignore[arg-type]
            out.extend(table.datagrams(pos.reshape(-1), send=send.reshape(-1)))
        for pid in frame.lost_users:
            out.append(encode_typed("/lost_user", "i", [int(pid)]))
        return out


PRESETS: dict[str, type[Preset]] = {p.name: p for p in (Wekinator, TouchDesigner, KinectV2Osc, Osceleton)}
