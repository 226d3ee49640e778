"""A sensor's body frames → the Client→Server messages of SPEC.md §2.

This is the one place where frames become the wire, used by ``kuatro client`` (through
``Sensor.captures``) and by whatever records or sends a sensor's output: each client is
announced with ``/registerDevice`` on its first frame; a body id gets ``/newUser`` (with its
centre) on the first frame where it reports a joint, ``/jointCoordinates`` and both
``/handState`` on every frame where it reports one, and ``/lostUser`` on the first frame it is
absent from (or ``reassigned`` in: the id's new body is then announced afresh). ``/lostUser``
comes first in a frame, so an id that is lost and handed to someone else at the same instant is
never mistaken for the same person.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.skeleton import HandState, body_centre
from kuatro.wire.protocol import Message, client_hand_messages, client_joint_message


@dataclass(frozen=True, slots=True)
class Capture:
    """One captured frame as wire messages: ``t`` on the run's clock, ``stamp`` on the
    sensor's (the bundle's timetag; NaN: the same as ``t``), ``messages`` in sending order."""

    t: float
    messages: tuple[Message, ...]
    stamp: float = field(default=math.nan)

    @property
    def timetag(self) -> float:
        return self.t if math.isnan(self.stamp) else self.stamp


def announce_centre(positions: np.ndarray, confidence: np.ndarray) -> tuple[float, float, float]:
    """The centre sent with ``/newUser``: ``body_centre``, or the mean of the reported joints
    when every one of them has confidence 0."""
    centre = body_centre(positions, confidence)
    if not np.isfinite(centre).all():
        centre = np.nanmean(positions, axis=0)
    return (float(centre[0]), float(centre[1]), float(centre[2]))


class ClientEncoder:
    """Successive body frames of one sensor → SPEC.md §2 messages, with the user-id lifecycle.

    :param device_type: the ``sensor_type`` sent with ``/registerDevice`` for a client id.
    """

    def __init__(self, device_type: Callable[[str], str]) -> None:
        self._device_type = device_type
        self._announced: dict[str, dict[int, None]] = {}  # client → ids sent with /newUser, in order

    def announced(self, client_id: str) -> list[int]:
        """The user ids of ``client_id`` announced and not yet lost."""
        return list(self._announced.get(client_id, {}))

    def messages(self, frame: BodyFrame, client_id: str) -> list[Message]:
        """The messages of one frame; ``client_id`` speaks unless the frame names its own."""
        cid = frame.client_id or client_id
        out: list[Message] = []
        announced = self._announced.get(cid)
        if announced is None:
            announced = self._announced[cid] = {}
            out.append(("/registerDevice", (cid, self._device_type(cid))))
        ids = frame.ids.tolist()
        present = set(ids)
        for uid in [u for u in announced if u not in present or u in frame.reassigned]:
            del announced[uid]
            out.append(("/lostUser", (cid, uid)))
        reports = np.isfinite(frame.positions).all(axis=2).any(axis=1)
        hands = frame.hands.tolist()
        for i in np.flatnonzero(reports).tolist():
            uid = ids[i]
            positions, confidence = frame.positions[i], frame.confidence[i]
            if uid not in announced:
                announced[uid] = None
                out.append(("/newUser", (cid, uid, *announce_centre(positions, confidence))))
            out.append(client_joint_message(cid, uid, positions, confidence))
            left, right = hands[i]
            out.extend(client_hand_messages(cid, uid, HandState(left), HandState(right)))
        return out

    def capture(self, frame: BodyFrame, client_id: str) -> Capture:
        """The frame as one ``Capture`` (possibly with no messages)."""
        return Capture(frame.t, tuple(self.messages(frame, client_id)), frame.stamp)


__all__ = ["Capture", "ClientEncoder", "announce_centre"]
