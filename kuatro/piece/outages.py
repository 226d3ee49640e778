"""What a performance went without (issue 18): the stretches in which no skeleton reached the
fusion core for longer than ``GAP_S`` while it still held bodies that no sensor had said were
lost, or while no client was registered at all ("no input from 12.3 s to 15.8 s (3.5 s)": the
sensors, their clients or the network went down mid-sight; "from the start": no client came, as
when the clients start after the performance; a dancer who leaves every sensor's view is lost
by her sensors, and a stage nobody is on is no outage), and each client that went silent and
came back, exactly as the server's log tells it (``kuatro.fusion.core``: "client 'sim1' silent
for 1 s", "… sending again after 7.8 s": a client that sends no skeleton, down or seeing nobody).

Both are said in the end summary and, as ``outage`` events, in the events file: one event when
an outage ends (or at the end of the performance for one still going on), with ``from``, ``to``
and ``seconds`` in performance time, and ``client`` (None for no input at all). The core is only
read, once per frame: its accepted-skeleton count and its clients' ``silent`` flags."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

GAP_S = 1.0  # no input for longer than this is an outage (a frame is 33 ms; a blink is not one)


class CoreLike(Protocol):
    """What ``Outages`` reads of a ``FusionCore``."""

    stats: Any  # .frames_in: skeletons accepted so far
    tracks: Any  # the bodies the sensors see (a mapping; a body said lost is gone from it)
    clients: dict[str, Any]  # client id -> state with .silent, .last_data, .registered_at (core clock)


@dataclass(frozen=True, slots=True)
class Outage:
    """No input (``client`` None), or one client silent, from ``start`` to ``end`` (performance
    seconds); ``to_end``: still going on when the performance ended."""

    start: float
    end: float
    client: str | None = None
    to_end: bool = False

    @property
    def seconds(self) -> float:
        return self.end - self.start

    def words(self) -> str:
        what = "no input" if self.client is None else f"client {self.client!r} silent"
        since = "the start" if self.client is None and self.start == 0.0 else f"{self.start:.1f} s"
        until = "the end" if self.to_end else f"{self.end:.1f} s"
        return f"{what} from {since} to {until} ({self.seconds:.1f} s)"


class Outages:
    """Follows ``core`` frame by frame (``update``), closes what is still open at the end
    (``finish``); ``outages`` in the order they ended.

    :param emit: ``emit(t, "outage", **fields)``, the performance's events.
    :param to_performance: core clock time -> performance time."""

    def __init__(
        self,
        core: CoreLike,
        emit: Callable[..., None],
        to_performance: Callable[[float], float],
        *,
        gap_s: float = GAP_S,
    ) -> None:
        self.core = core
        self._emit = emit
        self._now = to_performance
        self.gap_s = gap_s
        self.outages: list[Outage] = []
        self._frames_in = core.stats.frames_in
        self._input_at: float | None = None  # performance time of the latest frame with new input
        self._gap_counts: bool | None = None  # whether the gap going on is an outage, once it is long enough
        self._silent: dict[str, float] = {}  # client id -> performance time of its last data
        self._finished = False
        self._last_t: float | None = None  # the latest frame's time: the frames may end before the notes ring out

    def update(self, t: float) -> None:
        """After the frame at performance time ``t``."""
        self._last_t = t
        frames_in = self.core.stats.frames_in
        since = self._input_at if self._input_at is not None else 0.0
        if frames_in != self._frames_in:
            self._frames_in = frames_in
            if t - since > self.gap_s and self._gap_counts:
                self._close(Outage(since, t), t)
            self._input_at, self._gap_counts = t, None
        elif self._gap_counts is None and t - since > self.gap_s:
            self._gap_counts = self._gap_is_outage()
        for cid, client in self.core.clients.items():
            if client.silent:
                if cid not in self._silent:
                    self._silent[cid] = self._now(client.heard_at)
            elif cid in self._silent and client.last_data == client.last_data:
                back = self._now(client.last_data)
                start = self._silent.pop(cid)
                self._close(Outage(start, max(back, start), cid), t)

    def finish(self, t: float) -> None:
        """The performance ended at ``t``: what is still going on is an outage to the end (of
        the frames: the last notes ringing out after them are no outage)."""
        if self._finished:
            return
        self._finished = True
        end = t if self._last_t is None else min(t, self._last_t)  # the spans end with the frames
        since = self._input_at if self._input_at is not None else 0.0
        counts = self._gap_counts if self._gap_counts is not None else self._gap_is_outage()
        if end - since > self.gap_s and counts:
            self._close(Outage(since, end, to_end=True), t)  # said at t: the events stay in time order
        for cid, start in sorted(self._silent.items(), key=lambda item: item[1]):
            self._close(Outage(start, max(end, start), cid, to_end=True), t)
        self._silent.clear()

    def _gap_is_outage(self) -> bool:
        """Whether a gap in the input, long enough, is an outage: bodies still held (their sensors
        went quiet mid-sight; a sensor that loses a dancer says so), or no client registered.
        None held and clients registered: nobody is in view."""
        return len(self.core.tracks) > 0 or not self.core.clients

    def _close(self, outage: Outage, t: float) -> None:
        """Record ``outage``, known at performance time ``t`` (the event's time: the file stays in time order)."""
        self.outages.append(outage)
        self._emit(
            t,
            "outage",
            client=outage.client,
            **{"from": outage.start, "to": outage.end, "seconds": outage.seconds, "to_end": outage.to_end},
        )

    def lines(self) -> list[str]:
        """The summary's lines, by start."""
        return [f"  {o.words()}" for o in sorted(self.outages, key=lambda o: (o.start, o.client or ""))]
