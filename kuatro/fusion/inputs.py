"""What the fusion core's skeleton doors take (``FusionCore.receive_skeleton`` and its batch twin
``receive_skeletons``): one checked skeleton, or a run of them as columns. The server's intake
(``kuatro.server.intake``) and the in-process sensors make them; ``kuatro.fusion.core`` re-exports
both."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kuatro.skeleton import N_JOINTS


@dataclass(slots=True)
class SkeletonIn:
    """One body's skeleton for ``FusionCore.receive_skeleton``, its message checks done (types,
    ranges, finite numbers, confidences: ``wire.protocol.joints_from_values``, the server's batch
    in ``kuatro.server.intake``, ``check_body_frame``); the sender's checks are the core's."""

    client_id: str
    user_id: int
    positions: np.ndarray  # (25, 3) in the client's camera space, NaN where not reported
    confidence: np.ndarray  # (25,) 0 where not reported
    timetag: float | None  # capture time on the client's clock; None: none came with it
    arrival_t: float  # when it arrived, server clock
    sender: str = "local"  # "host:port"; in-process sensors are "local"
    hands: np.ndarray | None = None  # (2,) the hand states sent with it (in-process); kept even when it is late
    superseded: bool = False  # a newer frame of its track came in the same batch: counted, not used
    part: int = -1  # the part of the choreography this body dances, when a simulation knows it; -1: unknown


@dataclass(slots=True)
class SkeletonBatch:
    """Checked skeletons for ``FusionCore.receive_skeletons``, in arrival order: what a list of
    ``SkeletonIn`` says, as columns, the joints as arrays (one write into the track table per
    batch, issue 19). ``with_hands`` says which skeletons came with hand states (None: none did);
    ``hand_states`` are ``/handState`` messages that came between them (a client's bundle: each
    body's skeleton, then its hands), each as ``(k, user, hand, state)``: it came right after
    skeleton ``k``, in the same datagram, from the same client; checked (the user id in range,
    the hand 0 left or 1 right, the state a ``HandState``), in order. A batch has one kind of
    hands or the other, not both."""

    client_ids: list[str]
    user_ids: list[int]
    positions: np.ndarray  # (n, 25, 3) in each client's camera space, NaN where not reported
    confidence: np.ndarray  # (n, 25)
    timetags: list[float | None]
    arrivals: list[float]
    senders: list[str]
    superseded: list[bool]
    hands: np.ndarray | None = None  # (n, 2) where ``with_hands``
    with_hands: np.ndarray | None = None  # (n,) bool
    parts: list[int] | None = None  # (the simulation's casting; None: all unknown)
    hand_states: list[tuple[int, int, int, int]] | None = None
    #: the groups ``FusionCore.receive_skeletons`` takes as one (consecutive skeletons of one client,
    #: sender, timetag and arrival: a datagram's), when the batch's maker knows them (the server's
    #: intake, issue 19): where each one's skeletons and hand states end. None: the core finds them.
    groups: list[tuple[int, int]] | None = None

    def __len__(self) -> int:
        return len(self.client_ids)

    @classmethod
    def of(cls, skeletons: Sequence[SkeletonIn]) -> SkeletonBatch:
        """The batch of ``skeletons`` (in their order)."""
        n = len(skeletons)
        given = [s.hands is not None for s in skeletons]
        hands = with_hands = None
        if any(given):
            with_hands = np.array(given, dtype=bool)
            hands = np.zeros((n, 2), dtype=np.int8)
            for k, s in enumerate(skeletons):
                if s.hands is not None:
                    hands[k] = s.hands
        parts = [s.part for s in skeletons]
        return cls(
            [s.client_id for s in skeletons],
            [s.user_id for s in skeletons],
            np.array([s.positions for s in skeletons], dtype=np.float64).reshape(n, N_JOINTS, 3),
            np.array([s.confidence for s in skeletons], dtype=np.float64).reshape(n, N_JOINTS),
            [s.timetag for s in skeletons],
            [s.arrival_t for s in skeletons],
            [s.sender for s in skeletons],
            [s.superseded for s in skeletons],
            hands,
            with_hands,
            parts if any(p >= 0 for p in parts) else None,
        )

    def skeleton(self, k: int) -> SkeletonIn:
        """The ``k``-th skeleton, as the one-skeleton door takes it."""
        hands = None if self.with_hands is None or not self.with_hands[k] else self.hands[k]  # type: ignore[index]
        return SkeletonIn(
            self.client_ids[k],
            self.user_ids[k],
            self.positions[k],
            self.confidence[k],
            self.timetags[k],
            self.arrivals[k],
            self.senders[k],
            hands,
            self.superseded[k],
            -1 if self.parts is None else self.parts[k],
        )


__all__ = ["SkeletonBatch", "SkeletonIn"]
