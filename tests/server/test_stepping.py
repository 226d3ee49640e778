"""When a live loop steps: on the sensors' frames as they arrive (kuatro.server.stepping, issue 10)."""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass, field

from bodies import body_at, joints
from kuatro.clock import RealClock, VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.server.pipeline import Pipeline
from kuatro.server.server import FusionServer
from kuatro.server.stepping import StepTrigger
from kuatro.wire.osc import encode_message


@dataclass
class Client:
    last_arrival: float = math.nan
    rate_hz: float = 30.0


@dataclass
class Core:
    clients: dict[str, Client] = field(default_factory=dict)


def test_with_no_frames_the_step_comes_at_the_idle_rate():
    trigger = StepTrigger(Core({"a": Client()}), idle_s=0.05)
    trigger.stepped(10.0)
    trigger.arrived(10.01)  # a datagram that changed no client's arrival: junk, a view
    assert trigger.due() == 10.05


def test_the_only_sensor_steps_at_once():
    core = Core({"a": Client(last_arrival=9.99)})
    trigger = StepTrigger(core)
    trigger.stepped(10.0)
    core.clients["a"].last_arrival = 10.02
    trigger.arrived(10.02)
    assert trigger.due() == 10.02


def test_a_burst_waits_for_the_sensors_due_at_most_the_coalescing_window():
    core = Core({c: Client(last_arrival=10.0 - 1 / 30) for c in "abc"})
    trigger = StepTrigger(core, coalesce_s=0.001)
    trigger.stepped(10.0 - 0.001)
    core.clients["a"].last_arrival = 10.0
    trigger.arrived(10.0)
    assert trigger.due() == 10.001  # b and c are due now: wait for them, but not beyond 1 ms
    core.clients["b"].last_arrival = core.clients["c"].last_arrival = 10.0002
    trigger.arrived(10.0002)
    assert trigger.due() == 10.0  # everyone is in: step at once
    trigger.stepped(10.0002)
    assert trigger.first_new is None and trigger.due() == 10.0002 + trigger.idle_s


def test_a_staggered_sensor_is_not_waited_for_a_sensor_whose_frame_is_not_due():
    # b's next frame is 6.7 ms away: a's frame goes out at once instead of waiting 1 ms for nobody.
    core = Core({"a": Client(last_arrival=9.99), "b": Client(last_arrival=9.9967)})
    trigger = StepTrigger(core)
    trigger.stepped(10.0)
    core.clients["a"].last_arrival = 10.0233
    trigger.arrived(10.0233)
    assert trigger.due() == 10.0233


def test_a_silent_sensor_is_not_waited_for():
    core = Core({"a": Client(last_arrival=9.99), "gone": Client(last_arrival=5.0)})
    trigger = StepTrigger(core)
    trigger.stepped(10.0)
    core.clients["a"].last_arrival = 10.02
    trigger.arrived(10.02)
    assert trigger.due() == 10.02


def test_only_network_input_on_the_real_clock_reacts():
    server = FusionServer(FusionCore(), ("127.0.0.1", 0))
    try:
        assert Pipeline(server.core, [], RealClock(), network=server).reacts
        assert not Pipeline(server.core, [], VirtualClock(0.0), network=server).reacts  # --fast stays deterministic
        assert not Pipeline(server.core, [], RealClock()).reacts
    finally:
        server.close()


def test_a_frame_follows_the_datagram_that_brings_it_not_the_next_tick():
    core = FusionCore()
    server = FusionServer(core, ("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(encode_message("/registerDevice", ["k1", "test"]), server.address)
        frames = Pipeline(core, [], RealClock(), frame_hz=30.0, network=server).frames(5.0)
        first = next(frames)  # an idle frame: nobody yet
        assert len(first.user_ids) == 0
        address, args = joints("k1", 0, body_at(0.0, 2.0))
        tx.sendto(encode_message(address, list(args)), server.address)
        frame = next(frames)
        # The very next frame carries the body, stepped when its datagram was taken: not on the
        # tick grid, and far sooner than the idle period (1.5 frames) or a tick (1 frame).
        assert len(frame.user_ids) == 1
        assert 0.0 <= frame.t - core.clients["k1"].last_arrival < 0.5 / 30.0
        frames.close()
    finally:
        tx.close()
        server.close()


def test_from_their_second_frame_on_the_sensors_of_a_burst_are_waited_for():
    """The core's rate estimate starts at zero and settles over about 50 frames; the trigger's
    own frame period is known from the second frame, so a synchronised burst is one step from
    then on rather than one step per sensor for the first seconds."""
    core = Core({c: Client(rate_hz=1.0) for c in "abc"})  # the core's estimate, still warming up
    trigger = StepTrigger(core, coalesce_s=0.001)
    t = 10.0
    for frame in range(3):
        trigger.stepped(t - 0.002)
        core.clients["a"].last_arrival = t
        trigger.arrived(t)
        if frame == 2:
            assert trigger.due() == t + 0.001  # b and c are due: wait for them (at most 1 ms)
        for c in "bc":
            core.clients[c].last_arrival = t + 0.0002
        trigger.arrived(t + 0.0002)
        if frame == 2:
            assert trigger.due() == t  # everyone in: step at once
        t += 1 / 30
    assert trigger.frames_at_most(240.0, t) and not trigger.frames_at_most(20.0, t)


def test_datagrams_of_one_frame_are_not_frames():
    core = Core({"a": Client(rate_hz=0.5)})
    trigger = StepTrigger(core)
    for k in range(12):  # 6 bodies a frame, one datagram each, 100 µs apart
        core.clients["a"].last_arrival = 10.0 + (k // 6) / 30 + (k % 6) * 1e-4
        trigger.arrived(core.clients["a"].last_arrival)
    assert trigger.frames_at_most(60.0, 10.04) and not trigger.frames_at_most(20.0, 10.04)


def _two_sensors(trigger: StepTrigger, core: Core, a: list[float], b: list[float]) -> None:
    """Frames of sensors a and b that came at these times, each instant stepped once both are in."""
    for ta, tb in zip(a, b):
        core.clients["a"].last_arrival = ta
        trigger.arrived(ta)
        core.clients["b"].last_arrival = tb
        trigger.arrived(tb)
        trigger.stepped(max(ta, tb) + 0.0005)


def test_a_sensor_of_the_burst_read_late_last_instant_is_still_waited_for():
    """Issue 19: b was read 1.5 ms after a in the last instants (behind the rest of the burst), so
    its next frame looks due 1.5 ms after a's: it is waited for, and the burst is one step."""
    core = Core({c: Client(rate_hz=30.0) for c in "ab"})
    trigger = StepTrigger(core)
    period = 1 / 30
    _two_sensors(trigger, core, [10.0, 10.0 + period], [10.0015, 10.0015 + period])
    core.clients["a"].last_arrival = now = 10.0 + 2 * period + 0.0002
    trigger.arrived(now)
    assert trigger.due() == now + trigger.coalesce_s  # b is waited for (at most the coalescing window)
    core.clients["b"].last_arrival = 10.0004 + 2 * period
    trigger.arrived(10.0004 + 2 * period)
    assert trigger.due() == now


def test_a_staggered_sensor_is_not_waited_for_when_the_frame_before_it_is_read_late():
    """a and b 4.2 ms apart: a's frame read 1.8 ms late (the server busy) does not make b's look
    due within the window; the step goes at once."""
    core = Core({c: Client(rate_hz=30.0) for c in "ab"})
    trigger = StepTrigger(core)
    period = 1 / 30
    _two_sensors(trigger, core, [10.0, 10.0 + period], [10.0042, 10.0042 + period])
    core.clients["a"].last_arrival = now = 10.0 + 2 * period + 0.0018
    trigger.arrived(now)
    assert trigger.due() == now


def _after_a_late_burst(b_after_a: float) -> tuple[StepTrigger, Core, float]:
    """Sensors a and b ``b_after_a`` s apart, their third frames 3 ms late (the sensors' machine
    held up), and a's fourth on time: 3 ms before its period foretells it. Returns when it came."""
    core = Core({c: Client(rate_hz=30.0) for c in "ab"})
    trigger = StepTrigger(core)
    period = 1 / 30
    came = [10.0, 10.0 + period, 10.0 + 2 * period + 0.003]
    _two_sensors(trigger, core, came, [t + b_after_a for t in came])
    core.clients["a"].last_arrival = now = 10.0 + 3 * period
    trigger.arrived(now)
    return trigger, core, now


def test_a_burst_that_comes_early_still_waits_for_its_other_sensors():
    """Issue 19: b's frame, as early as a's, is waited for: the burst is one step, not a's frame
    alone and then b's."""
    trigger, core, now = _after_a_late_burst(0.0001)
    assert trigger.due() == now + trigger.coalesce_s  # b is waited for (at most the coalescing window)
    core.clients["b"].last_arrival = now + 0.0001
    trigger.arrived(now + 0.0001)
    assert trigger.due() == now


def test_a_staggered_sensor_is_not_waited_for_when_the_frame_before_it_comes_early():
    """a and b 4.2 ms apart: b's frame is still 4.2 ms after a's early one."""
    trigger, _, now = _after_a_late_burst(0.0042)
    assert trigger.due() == now
