"""What the server knows of the scene at one instant, as views receive it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kuatro.skeleton import N_JOINTS


@dataclass(frozen=True, slots=True)
class SceneFrame:
    """The fused, identified people at time ``t`` (server clock, seconds), in the output frame
    (the calibration's ``stage`` frame when it has one, else the reference sensor's).

    Row ``i`` of every array is person ``user_ids[i]``. Unreported joints are NaN with
    confidence 0. ``hands`` holds ``HandState`` values, columns left and right.
    """

    t: float
    user_ids: np.ndarray  # (n,) int64
    positions: np.ndarray  # (n, 25, 3) float64, metres
    confidence: np.ndarray  # (n, 25) float64 in [0, 1]
    hands: np.ndarray  # (n, 2) int8
    new_users: tuple[int, ...] = ()
    lost_users: tuple[int, ...] = ()
    #: centre of each new user, in the same order as ``new_users``
    new_user_centres: tuple[tuple[float, float, float], ...] = field(default=())
    #: users lost for the grace period who came back within ``reenter_s`` and have their id
    #: again (no ``/newUser``: receivers see her joints under her old id once more)
    returned_users: tuple[int, ...] = ()

    @classmethod
    def empty(cls, t: float) -> SceneFrame:
        return cls(
            t=t,
            user_ids=np.zeros(0, dtype=np.int64),
            positions=np.zeros((0, N_JOINTS, 3)),
            confidence=np.zeros((0, N_JOINTS)),
            hands=np.zeros((0, 2), dtype=np.int8),
        )

    def __len__(self) -> int:
        return len(self.user_ids)

    def index(self, user_id: int) -> int | None:
        """Row of ``user_id``, or None when that person is not in this frame."""
        rows = np.flatnonzero(self.user_ids == user_id)
        return int(rows[0]) if len(rows) else None
