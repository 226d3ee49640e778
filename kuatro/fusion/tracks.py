"""The fusion core's tracks (one client's view of one body) as one table of preallocated arrays.

A track is a row: its newest skeleton in the client's own camera space, its capture time on
the server clock, when the core first saw that frame, its hand states and the matrix that takes
it into the output frame. Receiving writes into the row; a step selects the fresh rows with
array operations instead of gathering 48 objects into arrays (issue 10: the gathering cost more
than the fusion). The key → row dict keeps the order in which tracks appeared, which the
identity assignment follows (a new person's id depends on it).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from kuatro.skeleton import N_JOINTS

TrackKey = tuple[str, int]  # (client_id, client user id)
ESTIMATE = 15  # numbers per joint of a track's filter (``TrackTable.estimate``)


@dataclass
class Track:
    """One client's view of one body, in the client's own camera space (a copy of a row)."""

    positions: np.ndarray  # (25, 3)
    confidence: np.ndarray  # (25,)
    t: float  # capture time on the server clock
    hands: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int8))


class TrackTable:
    """Rows of tracks. Arrays are indexed by row; ``row`` maps a key to its row in the order the
    tracks appeared; ``version`` changes whenever a track is added or removed."""

    def __init__(self, capacity: int = 64) -> None:
        self.row: dict[TrackKey, int] = {}
        self.per_client: dict[str, int] = {}  # tracks of each client (the too-many-bodies check)
        self.version = 0
        #: the step fuses ``instant`` (each frame brought to the step's time) instead of ``positions``
        self.brought_forward = False
        self._order: tuple[int, list[TrackKey], np.ndarray] | None = None
        self._allocate(capacity)
        self._free = list(range(capacity - 1, -1, -1))

    def _allocate(self, capacity: int) -> None:
        self.positions = np.full((capacity, N_JOINTS, 3), np.nan)
        self.confidence = np.zeros((capacity, N_JOINTS))
        self.t = np.full(capacity, np.nan)  # capture time of the newest frame, server clock
        self.stamp = np.full(capacity, np.nan)  # the same on the client's clock (its timetag; NaN: none)
        self.seen_t = np.full(capacity, np.nan)  # the capture time the last step saw
        self.arrived = np.full(capacity, np.nan)  # the step time by which that frame had come
        self.hands = np.zeros((capacity, 2), dtype=np.int8)
        self.matrix = np.tile(np.eye(4), (capacity, 1, 1))  # sensor space → output frame
        # One instant (kuatro.fusion.instant): each row's filter in one array, component by
        # component over the joints (``estimate[row, k, joint]``: the compiled view of a row runs
        # over its joints through contiguous memory, four at a time), read through named views.
        self.estimate = np.zeros((capacity, ESTIMATE, N_JOINTS))  # per joint: v, P, r, outlier, frames, acceleration, x
        # (the same memory as the compiled kernel takes it: component k of joint j at k · 25 + j)
        self.est_flat = self.estimate.reshape(capacity, ESTIMATE * N_JOINTS)
        self.est_row = np.zeros((capacity, 2))  # per row: the capture time last taken in, the frame interval
        self.est_t = self.est_row[:, 0]  # the capture time its filter last took in (NaN: none yet)
        self.est_dt = self.est_row[:, 1]  # the interval between its last two frames (0: just started)
        # (n, 25, 3) and (n, 25) views, as the numpy form reads them
        self.est_v = self.estimate[:, 0:3].transpose(0, 2, 1)  # filtered velocities (0: not carried forward)
        self.est_p = self.estimate[:, 3:6].transpose(0, 2, 1)  # the covariance (position, cross, velocity)
        self.est_r = self.estimate[:, 6]  # the noise (variance per axis) its frames show
        self.est_miss = self.estimate[:, 7]  # 1: the last frame's joint was taken for an outlier
        self.est_n = self.estimate[:, 8]  # the frames its filter took in since it started over
        # the change of its velocity over the last interval, per second
        self.est_a = self.estimate[:, 9:12].transpose(0, 2, 1)
        self.est_x = self.estimate[:, 12:15].transpose(0, 2, 1)  # filtered positions
        self.est_x[:] = np.nan
        self.est_t[:] = np.nan
        self.instant = np.full((capacity, N_JOINTS, 3), np.nan)  # the newest frame brought to the step's time
        # each view's joint's fusion weight (the inverse of its predicted variance; ones when not weighted)
        self.instant_w = np.ones((capacity, N_JOINTS))

    _ARRAYS = (
        "positions",
        "confidence",
        "t",
        "stamp",
        "seen_t",
        "arrived",
        "hands",
        "matrix",
        "estimate",
        "est_row",
        "instant",
        "instant_w",
    )

    def _grow(self) -> None:
        old = self.positions.shape[0]
        arrays = [getattr(self, name) for name in self._ARRAYS]
        self._allocate(2 * old)
        for name, kept in zip(self._ARRAYS, arrays):
            getattr(self, name)[:old] = kept
        self._free = list(range(2 * old - 1, old - 1, -1))

    @property
    def view_positions(self) -> np.ndarray:
        """What the step fuses: ``instant`` when the frames are brought forward, else ``positions``."""
        return self.instant if self.brought_forward else self.positions

    def add(self, key: TrackKey, matrix: np.ndarray) -> int:
        """A new, empty row for ``key`` (which has none), with its output ``matrix``."""
        if not self._free:
            self._grow()
        r = self._free.pop()
        self.row[key] = r
        self.per_client[key[0]] = self.per_client.get(key[0], 0) + 1
        self.positions[r] = np.nan
        self.confidence[r] = 0.0
        self.t[r] = self.stamp[r] = self.seen_t[r] = self.arrived[r] = np.nan
        self.hands[r] = 0
        self.matrix[r] = matrix
        self.est_t[r] = np.nan  # (its filter starts over with its first frame)
        self.instant[r] = np.nan
        self.instant_w[r] = 1.0
        self.version += 1
        return r

    def remove(self, key: TrackKey) -> bool:
        """Drop ``key``'s row; False when it has none."""
        r = self.row.pop(key, None)
        if r is None:
            return False
        left = self.per_client[key[0]] - 1
        if left:
            self.per_client[key[0]] = left
        else:
            del self.per_client[key[0]]
        self._free.append(r)
        self.version += 1
        return True

    def order(self) -> tuple[list[TrackKey], np.ndarray]:
        """The keys in the order they appeared and their rows ``(n,)``; kept while no track
        comes or goes."""
        cached = self._order
        if cached is None or cached[0] != self.version:
            keys = list(self.row)
            cached = self._order = (self.version, keys, np.fromiter(self.row.values(), dtype=np.intp, count=len(keys)))
        return cached[1], cached[2]

    def track(self, key: TrackKey) -> Track:
        """A copy of ``key``'s row (``KeyError`` when it has none); its hands are the row's."""
        r = self.row[key]
        return Track(self.positions[r].copy(), self.confidence[r].copy(), float(self.t[r]), self.hands[r])


class TrackView(Mapping[TrackKey, Track]):
    """``core.tracks``: the table read as a mapping of keys to (copied) ``Track``s."""

    def __init__(self, table: TrackTable) -> None:
        self._table = table

    def __getitem__(self, key: TrackKey) -> Track:
        return self._table.track(key)

    def __contains__(self, key: object) -> bool:
        return key in self._table.row

    def __iter__(self) -> Iterator[TrackKey]:
        return iter(list(self._table.row))

    def __len__(self) -> int:
        return len(self._table.row)


__all__ = ["Track", "TrackKey", "TrackTable", "TrackView"]
