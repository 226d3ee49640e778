"""The in-process pipeline: sensors → fusion core → scene frames, under any clock.

Used by ``kuatro perform`` and by tests. Sensors' body frames go straight to the core as arrays,
through the doors network input takes (``deliver``: the wire's checks and its messages' effect,
no OSC round trip); under a ``VirtualClock`` nothing sleeps.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import selectors
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Generic, Protocol, TypeVar

from kuatro.bodyframe import BodyFrame
from kuatro.clock import Clock, RealClock
from kuatro.errors import BadInput
from kuatro.fusion.core import FusionCore
from kuatro.scene import SceneFrame
from kuatro.sensor import Sensor
from kuatro.server.intake import frame_input
from kuatro.server.stepping import StepTrigger

if TYPE_CHECKING:
    from kuatro.server.server import FusionServer

log = logging.getLogger(__name__)


class Timed(Protocol):
    @property
    def t(self) -> float: ...


T = TypeVar("T", bound=Timed)


class TimeMerger(Generic[T]):
    """Merges several time-ordered streams (of body frames, or captures) in time order (ties:
    stream order)."""

    def __init__(self, streams: Sequence[Iterator[T]]) -> None:
        self._streams = list(streams)
        self._heap: list[tuple[float, int, int, T]] = []
        self._seq = itertools.count()
        for i in range(len(self._streams)):
            self._pull(i)

    def _pull(self, i: int) -> None:
        item = next(self._streams[i], None)
        if item is not None:
            heapq.heappush(self._heap, (item.t, i, next(self._seq), item))

    def next_time(self) -> float:
        return self._heap[0][0] if self._heap else math.inf

    def pop_due(self, t: float) -> Iterator[T]:
        """Items with ``item.t <= t``, in time order."""
        for _, item in self.pop_due_indexed(t):
            yield item

    def pop_due_indexed(self, t: float) -> Iterator[tuple[int, T]]:
        """``(stream index, item)`` for the items with ``item.t <= t``, in time order."""
        while self._heap and self._heap[0][0] <= t:
            _, i, _, item = heapq.heappop(self._heap)
            self._pull(i)
            yield i, item

    @property
    def exhausted(self) -> bool:
        return not self._heap


def register(core: FusionCore, client_id: str, sensor_type: str) -> None:
    """What an in-process sensor's first ``/registerDevice`` does."""
    core.receive("/registerDevice", (client_id, sensor_type), timetag=None, arrival_t=math.nan)


def deliver(core: FusionCore, client_id: str, frame: BodyFrame) -> None:
    """One body frame of an in-process sensor (registered as ``client_id``) into ``core``, with the
    effect of the messages ``kuatro.wire.client`` makes of it: a track of ``client_id`` whose id
    is absent (or reassigned) is lost; each body that reports a joint updates its track (a late
    frame only its hands). A bad frame is refused whole (the wire's checks: ``check_body_frame``)."""
    if client_id not in core.clients:  # refused once, as its /registerDevice-less messages would be
        core.refuse(BadInput("unregistered-client", f"{client_id!r} sent data before /registerDevice"), "local")
        return
    try:
        lost, skeletons = frame_input(client_id, frame, core.tracks)
    except BadInput as e:
        core.refuse(e, "local")
        return
    for user_id in lost:
        core.receive("/lostUser", (client_id, user_id), timetag=frame.timetag, arrival_t=frame.t)
    for skeleton in skeletons:
        core.receive_skeleton(skeleton)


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

    @property
    def reacts(self) -> bool:
        """Whether frames follow the network's datagrams as they arrive (``frames_as_they_come``):
        network clients only, on the real clock. A virtual clock (``--fast``) or local sensors
        keep the fixed tick, so that a seeded run stays the same run."""
        return self.network is not None and not self.sensors and isinstance(self.clock, RealClock)

    def frames(self, duration_s: float | None = None) -> Iterator[SceneFrame]:
        """Deliver every body frame due by each frame time (sleeping on the clock), drain network
        input, step the core and yield the frame. Ends when ``duration_s`` has passed, or when
        every sensor has ended (and there is no network input to wait for).

        With network clients only, on the real clock, each frame follows the datagrams that
        complete it instead (``frames_as_they_come``)."""
        if self.reacts:
            yield from self.frames_as_they_come(duration_s)
            return
        start = self.clock.now()
        end = math.inf if duration_s is None else start + duration_s
        merger: TimeMerger[BodyFrame] = TimeMerger([s.frames(self.clock) for s in self.sensors])
        registered: set[str] = set()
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
                for i, body_frame in merger.pop_due_indexed(t):
                    sensor = self.sensors[i]
                    client_id = body_frame.client_id or sensor.client_id
                    if client_id not in registered:  # what the first /registerDevice does
                        registered.add(client_id)
                        register(self.core, client_id, sensor.device_type(client_id))
                    deliver(self.core, client_id, body_frame)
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

    def frames_as_they_come(self, duration_s: float | None = None) -> Iterator[SceneFrame]:
        """Frames stepped on the network's input as it arrives (``kuatro.server.stepping``): a
        gesture's frame is yielded in the same wake-up as the datagram that completed it, not at
        the next tick (issue 10: p99 35 ms from a joint datagram to its MIDI note-on). With no
        input a frame comes every 1.5 frame periods, so that the performance's due notes go out
        and lost users are noticed, yet a sensor at the frame rate never gets an empty step
        between two of its frames (an empty step would read as the body stopping)."""
        assert self.network is not None
        network, clock, core = self.network, self.clock, self.core
        trigger = StepTrigger(core, idle_s=1.5 / self.frame_hz)
        selector = selectors.DefaultSelector()
        selector.register(network.sock, selectors.EVENT_READ)
        start = clock.now()
        end = math.inf if duration_s is None else start + duration_s
        trigger.stepped(start)
        try:
            while True:
                now = clock.now()
                due = trigger.due()
                if now < due:
                    if now >= end:
                        break
                    if selector.select(max(0.0, min(due, end) - now)) and network.drain():
                        trigger.arrived(clock.now())
                    continue
                if now > end:
                    break
                frame = core.step(now)
                trigger.stepped(now)
                yield frame
                network.send_frame(frame)
        finally:
            selector.close()
