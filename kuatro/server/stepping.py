"""When a live loop steps the fusion core: on the sensors' frames as they arrive, not on a tick.

Issue 10: stepping on a fixed tick adds up to a whole tick to every gesture (p99 35 ms from a
joint datagram to its MIDI note-on). ``StepTrigger`` makes the step due as soon as every active
sensor that is expected soon has reported since the last step, and at the latest
``coalesce_s`` (1 ms) after the first new frame, so that the datagrams of one instant from
several sensors make one step but no frame waits for a sensor that is not coming. With no new
frames it steps at the idle rate, so that lost users are noticed and due notes go out.

Only sensor frames count: datagrams that are junk, or from an unregistered sender, change no
client's arrival and never make the loop step more often (SPEC §9).

Whether a sensor's next frame is due comes from its frame period as the trigger sees it, from
the second frame on (a fast average of the gaps between its arrivals, gaps under
``FRAME_GAP_S`` being datagrams of one frame), as well as from the core's rate estimate, which
starts at zero and takes about 50 frames to settle: with the core's alone, for the first
1.7 s after a start every synchronised burst was stepped datagram by datagram (issue 10:
server-added latency p50 5 ms over those instants, 2 ms after).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Protocol

#: A sensor that sent nothing for this long is not waited for.
ACTIVE_S = 0.25
#: Arrivals of one client closer than this are one frame (a sensor sending a datagram per body).
FRAME_GAP_S = 0.002
#: How much later than the coalescing window its frame period may foretell a sensor's next frame
#: and it is still waited for. Arrival times are when the server read a datagram, so a sensor read
#: late in the last instant (behind the seven others of a burst, 0.3–1 ms on a busy machine) looks
#: due later than it is: with the coalescing window alone, a synchronised burst was stepped with
#: one sensor's frame and again with the seven others in about one instant of two (issue 19),
#: which doubled the work and the latency of those instants. Sensors staggered 2 ms or more apart
#: (16 at 30 fps) are not waited for: the window is measured from when the frames that came were
#: foretold, not from when they were read (``arrived``).
ARRIVAL_JITTER_S = 0.001
#: How much earlier than foretold a frame may come and still foretell when the rest of its burst
#: is due (a quarter of a frame at 30 fps): further off, the sensor's rate changed.
EARLY_S = 0.008


class _Client(Protocol):
    last_arrival: float
    rate_hz: float


class _Core(Protocol):
    clients: dict[str, _Client]  # type: ignore[misc]


class StepTrigger:
    """Decides when the next step is due from the core's clients' arrivals.

    Call ``arrived(now)`` after handing the core new input, ``due()`` for when to step and
    ``stepped(now)`` after each step. Times are on the loop's clock (the core's arrival times).
    """

    def __init__(
        self,
        core: _Core,
        *,
        coalesce_s: float = 0.001,
        idle_s: float = 1 / 30,
        active_s: float = ACTIVE_S,
        pending: Mapping[str, float] | None = None,
        jitter_s: float = ARRIVAL_JITTER_S,
    ) -> None:
        """:param pending: client id → arrival of its newest frame that the core has not been
        handed yet (the server's kept skeletons); only registered clients count.
        :param jitter_s: a sensor whose next frame is foretold within ``coalesce_s + jitter_s``
        is waited for (``ARRIVAL_JITTER_S``); the wait itself never exceeds ``coalesce_s``."""
        self.core = core
        self.pending = pending
        self.coalesce_s = coalesce_s
        self.jitter_s = jitter_s
        self.idle_s = idle_s
        self.active_s = active_s
        self.last_step = -math.inf
        self.first_new: float | None = None  # when the first frame since the last step was noticed
        self._all_in = False
        self._latest = -math.inf  # the latest arrival of a registered client's accepted data
        # client → (latest arrival seen, frame period; NaN: unknown)
        self._frames: dict[str, tuple[float, float]] = {}
        #: when the earliest of the frames since the last step was foretold (by its sensor's period)
        self._foretold = math.inf

    def arrived(self, now: float) -> None:
        """New input was handed to the core by ``now``: note whether a sensor's frame came, and
        whether every sensor that is due has now reported."""
        last = self.last_step
        fresh = False
        waiting = False
        pending = self.pending
        frames = self._frames
        clients = self.core.clients
        latest = -math.inf
        quiet: list[tuple[_Client, float, str]] = []  # the active sensors with nothing since the last step
        for cid, client in clients.items():
            t = client.last_arrival
            if t > latest:  # (the core's own: accepted data only, not what a forger claims)
                latest = t
            if pending:
                t = max(t, pending.get(cid, -math.inf)) if t == t else pending.get(cid, t)
            seen = frames.get(cid)
            if seen is None:
                if t == t:
                    frames[cid] = (t, math.nan)
            elif t > seen[0]:
                gap, period = t - seen[0], seen[1]
                if gap >= FRAME_GAP_S:  # a new frame: the period follows within a few frames
                    if t > last and seen[0] + period < self._foretold:  # (NaN: not known)
                        self._foretold = seen[0] + period
                    period = gap if period != period else period + 0.25 * (min(gap, 2 * period) - period)
                frames[cid] = (t, period)
            if not t > last:  # NaN (never sent) or nothing since the last step
                if now - t <= self.active_s:
                    quiet.append((client, t, cid))
                continue
            fresh = True
        # A quiet sensor is waited for when its next frame is due soon after when the frames that
        # came were foretold: staggered sensors stay apart however late or early they come, the
        # sensors of one burst together. Late: the server read them late (busy with the instant
        # before, or the other sensors of the burst). Early: the burst before came late (the
        # sensors' machine was held up), so every one of its sensors' frames looks due later
        # than it is (issue 19: an instant in about twenty was stepped with one sensor's frame
        # and again with the seven others, on a loaded machine). Early by ``EARLY_S`` at most.
        foretold = self._foretold
        soon = now if foretold == math.inf else min(foretold, now + EARLY_S)
        for client, t, cid in quiet:
            if self._expected_soon(client, soon, t, frames.get(cid)):
                waiting = True
                break
        if len(frames) > 2 * len(clients) + 16:  # clients that were dropped
            for cid in [c for c in frames if c not in clients]:
                del frames[cid]
        self._latest = latest
        if fresh and self.first_new is None:
            self.first_new = now
        self._all_in = fresh and not waiting

    def frames_at_most(self, hz: float, now: float) -> bool:
        """Whether every sensor active at ``now`` sends frames (datagrams more than
        ``FRAME_GAP_S`` apart) at most ``hz`` a second, as far as the trigger has seen; False
        while one's period is not known yet."""
        shortest = 1.0 / hz
        for t, period in self._frames.values():
            if now - t <= self.active_s and not period >= shortest:  # NaN: not known
                return False
        return True

    def _expected_soon(self, client: _Client, now: float, t: float, seen: tuple[float, float] | None) -> bool:
        """Whether ``client``'s next frame (its latest came at ``t``) is due within the
        coalescing window and the arrivals' jitter (or overdue), by the trigger's frame period or
        the core's rate."""
        soon = now + self.coalesce_s + self.jitter_s
        if seen is not None and seen[1] == seen[1] and t + seen[1] <= soon:
            return True
        rate = client.rate_hz
        if rate <= 0:
            return True
        return client.last_arrival + 1.0 / rate <= soon

    def due(self) -> float:
        """When the next step is due: now when every expected sensor is in, else at most
        ``coalesce_s`` after the first new frame; with none, ``idle_s`` after the last step."""
        if self.first_new is None:
            return self.last_step + self.idle_s
        if self._all_in:
            return self.first_new
        return self.first_new + self.coalesce_s

    def idle_due(self) -> float:
        """When a step with no sensor's frame is due for a server that follows its sensors
        (SPEC §9): ``idle_s`` after the last step, but ``active_s`` while a sensor is active. An
        idle step due about when a sensor's next frame is (a 30 fps sensor, a 30 Hz idle rate)
        comes first whenever the loop is late (a flood of junk keeping it reading), and the
        frame's own step right after it (issue 18: 29.5 → 38.3 messages a second)."""
        idle = self.idle_s
        if self.last_step - self._latest < self.active_s:
            idle = max(idle, self.active_s)
        return self.last_step + idle

    @property
    def has_data(self) -> bool:
        """Whether a sensor's frame came since the last step."""
        return self.first_new is not None

    def stepped(self, now: float) -> None:
        self.last_step = now
        self.first_new = None
        self._all_in = False
        self._foretold = math.inf


__all__ = ["ACTIVE_S", "ARRIVAL_JITTER_S", "EARLY_S", "StepTrigger"]
