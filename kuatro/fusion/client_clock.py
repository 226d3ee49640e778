"""A client's clock on the server's: each data message's capture time mapped onto the server
clock, and what the server learns of the client's clock from each arrival.

A bundle's timetag is its capture time on the client's clock (SPEC.md §2). The offset between
the two clocks is the smallest ``arrival - timetag`` seen (the least network delay), allowed to
drift slowly (``CLOCK_DRIFT_ALLOWANCE``); a client that falls behind for ``FALL_BEHIND_S`` (a
queue, a slower network path) gets the best latency of that spell as its offset at once, and a
jump of more than ``CLOCK_JUMP_S`` is the client's clock being set. A message without a timetag
was captured when it arrived. The same arrivals give the client's message rate (what the step
trigger and the monitor read). The state lives in the client's ``ClientState``.
"""

from __future__ import annotations

import math

from kuatro.fusion.clients import ClientState

# The server allows each client's clock to run this much faster than its own, per second,
# before the capture-time offset estimate follows it (it follows a slower clock at once).
CLOCK_DRIFT_ALLOWANCE = 1e-3
# A client whose every frame arrives this much later than its offset says, for this long, has
# fallen behind (a queue, a slower network path): its offset follows at once (issue 10).
FALL_BEHIND_MARGIN_S = 0.02
FALL_BEHIND_S = 2.0
# A capture-time offset that changes by more than this at once is the client's clock jumping.
CLOCK_JUMP_S = 60.0


def server_time(client: ClientState, timetag: float | None, arrival_t: float) -> tuple[float, bool]:
    """A data message's capture time on the server clock (``timetag`` on the client's; None:
    none came), with ``client``'s clock state updated by its arrival; and whether the offset was
    just set to the best latency of a spell behind (a second call for the same datagram may then
    give another time: ``server_times``)."""
    if client.frames == 0 and math.isnan(client.first_arrival):
        client.first_arrival = arrival_t
    since = arrival_t - client.last_arrival  # NaN for the first arrival
    if since > 0:  # False while it is NaN
        client.rate_hz += (min(1.0 / since, 1000.0) - client.rate_hz) * min(1.0, since * 2)
    client.last_arrival = arrival_t
    if timetag is None:
        return arrival_t, False
    sample = arrival_t - timetag
    if client.offset_s is None or abs(sample - client.offset_s) > CLOCK_JUMP_S:
        client.offset_s = sample  # first frame, or the client's clock jumped
    else:
        # The allowance grows with the time since this client's previous datagram, not per
        # datagram: the six skeletons of one frame allow one frame's drift, not six.
        client.offset_s = min(sample, client.offset_s + CLOCK_DRIFT_ALLOWANCE * (since if since > 0 else 0.0))
    # A client that falls behind (every frame for FALL_BEHIND_S later than the best latency
    # by more than the margin) gets the best latency of that spell as its new offset.
    reset = False
    if sample <= client.offset_s + FALL_BEHIND_MARGIN_S:
        client.behind_since = None
    elif client.behind_since is None:
        client.behind_since, client.behind_min = arrival_t, sample
    else:
        client.behind_min = min(client.behind_min, sample)
        if arrival_t - client.behind_since >= FALL_BEHIND_S:
            client.offset_s, client.behind_since = client.behind_min, None
            reset = True
    return min(timetag + client.offset_s, arrival_t), reset


def server_times(client: ClientState, timetag: float | None, arrival_t: float, count: int) -> list[float]:
    """What ``count`` successive ``server_time`` calls for the same datagram (the skeletons of a
    bundle) return, each in turn, and the client's state after them. Once a call leaves the
    state as it found it, every later one returns the same: the estimator runs once or twice per
    datagram, not once per skeleton."""
    t, reset = server_time(client, timetag, arrival_t)
    if not reset and arrival_t == arrival_t and (timetag is None or timetag == timetag):
        # The usual: the first call leaves the state where a second finds it (the time since
        # the previous arrival is then 0: the rate, the offset and a spell behind stay as they
        # are), unless it gave the client the best latency of a spell behind as its offset.
        return [t] * count
    times = [t]
    # From the second call on, only these can change: the time since the previous arrival is
    # 0 (the rate stays), the first and last arrival are set.
    for _ in range(count - 1):
        before = (client.offset_s, client.behind_since, client.behind_min)
        t = server_time(client, timetag, arrival_t)[0]
        times.append(t)
        if (client.offset_s, client.behind_since, client.behind_min) == before:
            break
    if len(times) < count:
        times += [t] * (count - len(times))
    return times


__all__ = [
    "CLOCK_DRIFT_ALLOWANCE",
    "CLOCK_JUMP_S",
    "FALL_BEHIND_MARGIN_S",
    "FALL_BEHIND_S",
    "server_time",
    "server_times",
]
