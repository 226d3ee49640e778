"""Late input does not end a person (issue 10): a body goes stale only when no frame of it has
*arrived* for the stale time, whatever its capture time says, and the capture-time offset follows
a client that falls behind."""

from __future__ import annotations

import heapq

from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.server.pipeline import TimeMerger
from kuatro.sim.scene import SimScene
from kuatro.sim.sensor import scene_sensors


def perform(delay_s: float, late_from: float, late_until: float, seconds: float = 10.0):
    """A 4-sensor scene, one dancer; every datagram captured in ``[late_from, late_until)``
    reaches the core ``delay_s`` late (after the ones captured before it, as a queue would)."""
    scene = SimScene.around(4, 3.0, 1, seed=2)
    core = FusionCore(scene.true_calibration("sim0"))
    clock = VirtualClock(0.0)
    merger = TimeMerger([s.captures(clock) for s in scene_sensors(scene)])
    queue: list[tuple[float, int, object]] = []
    frames = []
    seq = 0
    for k in range(1, int(seconds * 30)):
        t = k / 30
        clock.sleep_until(t)
        for capture in merger.pop_due(t):
            late = late_from <= capture.t < late_until
            heapq.heappush(queue, (capture.t + (delay_s if late else 0.0), seq, capture))
            seq += 1
        while queue and queue[0][0] <= t:
            arrival, _, capture = heapq.heappop(queue)
            for address, args in capture.messages:
                core.receive(address, args, timetag=capture.timetag, arrival_t=arrival)
        frames.append(core.step(t))
    return core, frames


def test_half_a_second_late_for_three_seconds_keeps_the_id():
    core, frames = perform(0.5, late_from=3.0, late_until=6.0)
    new = [u for f in frames for u in f.new_users]
    lost = [u for f in frames for u in f.lost_users]
    assert new == [0] and lost == []
    seen = [f for f in frames if f.t > 1.0]
    assert all(list(f.user_ids) == [0] for f in seen if f.t < 3.0 or f.t > 3.6)
    # the output goes dark for no longer than the gap in arrivals (0.5 s), then carries on
    dark = [f.t for f in seen if len(f.user_ids) == 0]
    assert not dark or max(dark) - min(dark) <= 0.55
    assert sum(core.stats.bad.values()) == 0


def test_the_offset_follows_a_client_that_stays_behind():
    core, frames = perform(0.5, late_from=3.0, late_until=1e9, seconds=9.0)
    truth_offset = 0.0  # the simulated clocks are within milliseconds of the run's
    for client in core.clients.values():
        # still at the old best latency at 3.5 s; at the new one a few seconds after
        assert abs(client.offset_s - 0.5 - truth_offset) < 0.05, client
    assert [u for f in frames for u in f.new_users] == [0]
    assert all(list(f.user_ids) == [0] for f in frames if f.t > 5.0)
