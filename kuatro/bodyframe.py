"""``BodyFrame``: what a sensor yields — every body it tracks at one instant, as arrays.

A frame is the sensor's whole view at ``t``: a body id that was in an earlier frame and is
absent now has been lost; a body with no reported joint (all NaN) is still tracked but has
nothing to say this frame. From frames, ``kuatro.wire.client`` makes the Client→Server messages
of SPEC.md §2 (``/newUser`` when an id first reports, ``/lostUser`` when it goes), and the
fusion core takes them as they are in-process (``kuatro.server.pipeline.deliver``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kuatro.skeleton import N_JOINTS, HandState


@dataclass(frozen=True, slots=True, eq=False)
class BodyFrame:
    """The bodies one sensor tracks at one instant, in camera space (SPEC.md §1).

    ``t`` is when the frame happens on the clock that drives the run (a scheduler sleeps until
    then); ``stamp`` is the capture time as the sensor's own clock reads it (it may be skewed),
    sent as the bundle's timetag (NaN: the same as ``t``). ``ids`` ``(n,)`` are the sensor's
    user ids (0..63, unique); ``positions`` ``(n, 25, 3)`` metres, NaN for a joint not reported;
    ``confidence`` ``(n, 25)`` within [0, 1]; ``hands`` ``(n, 2)`` ``HandState`` values (left,
    right). ``client_id`` is None for the sensor's own client; a sensor that speaks for several
    (a replayed take of many cameras) names the one this frame is from. ``reassigned`` names the
    ids of this frame that the sensor handed to a new body at this very instant (a Kinect reuses
    a slot at once): the body that had the id is lost, and the one that has it now is new.
    ``parts`` ``(n,)``: which part of a choreography each body dances, when the sensor knows it
    (a simulation does; a real sensor does not: None). Under ``kuatro perform`` part k is cast
    as ``person(k)`` (``IdentityTracker.cast``).
    """

    t: float
    ids: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray
    hands: np.ndarray
    stamp: float = field(default=math.nan)
    client_id: str | None = None
    reassigned: tuple[int, ...] = ()
    parts: np.ndarray | None = None

    @classmethod
    def of(
        cls,
        t: float,
        ids: object,
        positions: object,
        confidence: object,
        hands: object = None,
        *,
        stamp: float = math.nan,
        client_id: str | None = None,
        reassigned: tuple[int, ...] = (),
    ) -> BodyFrame:
        """A frame from anything array-like; ``hands`` default to unknown."""
        ids_a = np.asarray(ids, dtype=np.int64).reshape(-1)
        n = len(ids_a)
        pos = np.asarray(positions, dtype=np.float64).reshape(n, N_JOINTS, 3)
        conf = np.asarray(confidence, dtype=np.float64).reshape(n, N_JOINTS)
        hands_a = (
            np.full((n, 2), int(HandState.UNKNOWN), dtype=np.int8)
            if hands is None
            else np.asarray(hands, dtype=np.int8).reshape(n, 2)
        )
        return cls(float(t), ids_a, pos, conf, hands_a, float(stamp), client_id, tuple(int(u) for u in reassigned))

    @classmethod
    def empty(cls, t: float, *, stamp: float = math.nan, client_id: str | None = None) -> BodyFrame:
        """No body in view (every body seen before is lost)."""
        return cls.of(t, (), np.zeros((0, N_JOINTS, 3)), np.zeros((0, N_JOINTS)), stamp=stamp, client_id=client_id)

    @property
    def timetag(self) -> float:
        return self.t if math.isnan(self.stamp) else self.stamp

    def __len__(self) -> int:
        return len(self.ids)


__all__ = ["BodyFrame"]
