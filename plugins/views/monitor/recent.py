"""The last seconds of every sensor's raw tracks, kept by the monitor from the fusion core's
tracks so that "Calibrate from the last N seconds" has live data without stopping the show.

Only the loop thread touches a ``RecentTracks``; ``observations`` returns copies that a
background calibration may read while the loop keeps recording.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from kuatro.calibration.pairing import Observations, Track

RATE_S = 5.0  # how far back a client's rate and loss look
MAX_GAP_S = 0.5  # a body unseen for this long starts a new track (as observations_from_records)


class _Ring:
    """One (client, user) body: capture times and joints, oldest first."""

    __slots__ = ("t", "positions", "confidence")

    def __init__(self, maxlen: int) -> None:
        self.t: deque[float] = deque(maxlen=maxlen)
        self.positions: deque[np.ndarray] = deque(maxlen=maxlen)
        self.confidence: deque[np.ndarray] = deque(maxlen=maxlen)


class RecentTracks:
    """Rings of the newest ``seconds`` of each sensor body, at most ``max_hz`` frames a second.

    :param seconds: how far back "Calibrate from the last N seconds" can reach.
    """

    def __init__(self, seconds: float = 60.0, max_hz: float = 60.0) -> None:
        self.seconds = float(seconds)
        self._maxlen = max(1, int(seconds * max_hz))
        self._rings: dict[tuple[str, int], _Ring] = {}
        # distinct capture times per client over the last RATE_S, for its rate and loss
        self._times: dict[str, deque[float]] = {}

    def record(self, tracks: Mapping[tuple[str, int], Any], now: float) -> None:
        """Append every track whose capture is newer than the last one kept (the core replaces
        a track's arrays on each frame, so a copy is cheap and safe), and forget old bodies."""
        for key, tr in tracks.items():
            ring = self._rings.get(key)
            if ring is None:
                ring = self._rings[key] = _Ring(self._maxlen)
            if ring.t and tr.t <= ring.t[-1]:
                continue
            t = float(tr.t)
            ring.t.append(t)
            ring.positions.append(np.array(tr.positions, dtype=np.float64))
            ring.confidence.append(np.array(tr.confidence, dtype=np.float64))
            times = self._times.get(key[0])
            if times is None:
                times = self._times[key[0]] = deque()
            if not times or t > times[-1]:  # the other bodies of one capture share its time
                times.append(t)
        horizon = now - self.seconds
        for key in [k for k, r in self._rings.items() if not r.t or r.t[-1] < horizon]:
            del self._rings[key]
        for times in self._times.values():
            while times and times[0] < now - RATE_S:
                times.popleft()

    def times(self, client_id: str, since: float) -> np.ndarray:
        """Distinct capture times (with a body) of ``client_id`` at or after ``since`` (at most
        ``RATE_S`` ago), oldest first."""
        t = np.fromiter(self._times.get(client_id, ()), float)
        return t[t >= since]

    def observations(self, since: float) -> Observations:
        """The kept data from ``since`` on as calibration ``Observations`` (sensor space), a
        body split into tracks where it went unseen for more than ``MAX_GAP_S``."""
        obs = Observations()
        for (cid, uid), ring in sorted(self._rings.items()):
            t = np.fromiter(ring.t, float)
            keep = t >= since
            if not keep.any():
                continue
            first = int(np.argmax(keep))
            t = t[first:]
            pos = np.array(list(ring.positions)[first:])
            conf = np.array(list(ring.confidence)[first:])
            cuts = np.flatnonzero(np.diff(t) > MAX_GAP_S) + 1
            for lo, hi in zip([0, *cuts], [*cuts, len(t)]):
                obs.tracks.setdefault(cid, []).append(Track(cid, uid, t[lo:hi], pos[lo:hi], conf[lo:hi]))
        return obs


def loss_fraction(times: np.ndarray) -> float | None:
    """Estimated share of frames lost, from the gaps between capture times: a gap of ``k``
    typical intervals (the median) hides ``k − 1`` frames. None with too few frames to say."""
    if len(times) < 5:
        return None
    dt = np.diff(times)
    typical = float(np.median(dt))
    if typical <= 0:
        return None
    missing = float(np.maximum(np.rint(dt / typical) - 1.0, 0.0).sum())
    return missing / (len(times) + missing)
