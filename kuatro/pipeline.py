"""The in-process pipeline: sensors → fusion core → scene frames, under any clock.

Used by ``kuatro perform`` and by tests. Sensors' captures go through the same message checks as
network input (``FusionCore.receive_message``); under a ``VirtualClock`` nothing sleeps.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
from collections.abc import Iterator
from typing import TYPE_CHECKING

from .clock import Clock
from .core import FusionCore
from .scene import SceneFrame
from .sensor import Capture, Sensor

if TYPE_CHECKING:
    from .server import FusionServer

log = logging.getLogger("kuatro.pipeline")


class CaptureMerger:
    """Merges several sensors' capture streams in time order (ties: sensor order)."""

    def __init__(self, sensors: list[Sensor], clock: Clock) -> None:
        self._streams = [s.captures(clock) for s in sensors]
        self._heap: list[tuple[float, int, int, Capture]] = []
        self._seq = itertools.count()
        for i, stream in enumerate(self._streams):
            self._pull(i)

    def _pull(self, i: int) -> None:
        capture = next(self._streams[i], None)
        if capture is not None:
            heapq.heappush(self._heap, (capture.t, i, next(self._seq), capture))

    def next_time(self) -> float:
        return self._heap[0][0] if self._heap else math.inf

    def pop_due(self, t: float) -> Iterator[Capture]:
        """Captures with ``capture.t <= t``, in time order."""
        for _, capture in self.pop_due_indexed(t):
            yield capture

    def pop_due_indexed(self, t: float) -> Iterator[tuple[int, Capture]]:
        """``(sensor index, capture)`` for the captures with ``capture.t <= t``, in time order."""
        while self._heap and self._heap[0][0] <= t:
            _, i, _, capture = heapq.heappop(self._heap)
            self._pull(i)
            yield i, capture

    @property
    def exhausted(self) -> bool:
        return not self._heap


class Pipeline:
    """Sensors → core → ``SceneFrame`` at ``frame_hz``.

    With ``network``, datagrams from remote clients reach the same core between frames.
    """

    def __init__(
        self,
        core: FusionCore,
        sensors: list[Sensor],
        clock: Clock,
        *,
        frame_hz: float = 30.0,
        network: FusionServer | None = None,
    ) -> None:
        self.core = core
        self.sensors = sensors
        self.clock = clock
        self.frame_hz = frame_hz
        self.network = network

    def frames(self, duration_s: float | None = None) -> Iterator[SceneFrame]:
        """Deliver every capture due by each frame time (sleeping on the clock), drain network
        input, step the core and yield the frame. Ends when ``duration_s`` has passed, or when
        every sensor has ended (and there is no network input to wait for)."""
        start = self.clock.now()
        end = math.inf if duration_s is None else start + duration_s
        merger = CaptureMerger(self.sensors, self.clock)
        period = 1.0 / self.frame_hz
        k = 1
        try:
            while True:
                t = start + k * period
                if t > end:
                    break
                if merger.exhausted and self.network is None and self.sensors:
                    break
                self.clock.sleep_until(t)
                for capture in merger.pop_due(t):
                    for address, args in capture.messages:
                        self.core.receive_message(
                            address, args, timetag=capture.timetag, arrival_t=capture.t, sender="local"
                        )
                if self.network is not None:
                    self.network.drain(now=t)
                frame = self.core.step(t)
                yield frame
                if self.network is not None:
                    self.network.send_frame(frame)
                k += 1
        finally:
            for sensor in self.sensors:
                try:
                    sensor.close()
                except Exception:  # one sensor's cleanup must not stop the others'
                    log.exception("sensor %s failed to close", sensor.client_id)
