"""One client id from two addresses (SPEC.md §9, issue 19's rare ghost): a copied launch line
(sim0's view started with sim1's id, on the same host) beside the real sim1, against the same
show without the copy, message by message at exact arrival times, a step after each arrival.

The copy registers again every 2 s, as every client does. When the real client, or the server
reading it, was held up for the stale time just then (a loaded machine), the copy's registration
took the id and its frames (sim0's view through sim1's matrix, 1.4 m from the dancer) made a
second person for good: the real client's frames were refused from then on. Now a new address's
data waits until the id's address has sent nothing for the stale time since it registered, the
real client's next frame refuses it, and an id taken while its client was only stalled goes back."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator

import numpy as np
import pytest

from bodies import body_at, joints
from kuatro.client import REGISTER_EVERY_S
from kuatro.clock import VirtualClock
from kuatro.fusion.core import STALE_S, FusionCore
from kuatro.fusion.identity import REENTER_S
from kuatro.scene import SceneFrame
from kuatro.sim.sensor import SimulatedSensor
from kuatro.wire.client import Capture

SEED = 7  # the scenario tests' scene: the dancer is 0.5–0.9 m off centre, the copy's view ~1.4 m from her
OTHER, REAL, COPY, RESTARTED = "127.0.0.1:5000", "127.0.0.1:5001", "127.0.0.1:5002", "127.0.0.1:5003"
LATENCY = 0.001  # loopback
COPY_AT = 10.0  # the copy starts (the show's scene time)
END = 14.5
Window = tuple[float, float]


def bundles(index: int, start: float, end: float, client_id: str | None = None) -> list[Capture]:
    """A simulated sensor's bundles from ``start`` to ``end`` as its client sends them: the first
    registers, and every ``REGISTER_EVERY_S`` one registers again (``kuatro.client.SensorClient``)."""
    sensor = SimulatedSensor(f"sensors=2,index={index},dancers=1,start=0", seed=SEED, client_id=client_id)
    register = sensor.register_message()
    out: list[Capture] = []
    last = -1e18
    stream: Iterator[Capture] = sensor.captures(VirtualClock(start))
    for c in stream:
        if c.t >= end:
            break
        if c.t - last >= REGISTER_EVERY_S:
            last = c.t
            if register not in c.messages:
                c = Capture(c.t, (register, *c.messages), c.stamp)
        out.append(c)
    return out


def registrations(captures: list[Capture]) -> list[float]:
    return [c.t for c in captures if any(address == "/registerDevice" for address, _ in c.messages)]


COPY_REGISTERS = registrations(bundles(0, COPY_AT, END, client_id="sim1"))  # [10.0…, 12.0…, 14.0…]


def show(
    *,
    copy: bool,
    client_stall: Window = (0.0, 0.0),
    server_stall: Window = (0.0, 0.0),
    real_stops: float = END,
    restart_at: float | None = None,
    caplog: pytest.LogCaptureFixture | None = None,
) -> tuple[FusionCore, list[tuple[float, SceneFrame]]]:
    """sim0 and sim1 from 0 to ``END``, and the copy from ``COPY_AT``. sim1's bundles captured in
    ``client_stall`` are sent at its end, all at once; the server reads nothing in
    ``server_stall``, then every datagram waiting, in the order sent. sim1 sends nothing from
    ``real_stops`` (its process gone); a new sim1 starts from another port at ``restart_at``.
    The copy's bundles arrive whether ``copy`` or not, so that both shows step at the same
    instants: without ``copy`` they are not given to the core. The core and (time, frame) of
    each step."""
    events: list[tuple[float, float, int, str, Capture]] = []

    def add(sender: str, captures: list[Capture]) -> None:
        for c in captures:
            sent = c.t
            if sender == REAL and client_stall[0] <= c.t < client_stall[1]:
                sent = client_stall[1]
            at = sent + LATENCY
            if server_stall[0] <= at < server_stall[1]:
                at = server_stall[1]
            events.append((at, sent, len(events), sender, c))

    add(OTHER, bundles(0, 0.0, END))
    add(REAL, bundles(1, 0.0, real_stops))
    add(COPY, bundles(0, COPY_AT, END, client_id="sim1"))
    if restart_at is not None:
        add(RESTARTED, bundles(1, restart_at, END))
    calibration = SimulatedSensor("sensors=2,index=0,dancers=1", seed=SEED).scene.true_calibration("sim0")
    core = FusionCore(calibration, reenter_s=REENTER_S)  # as the commands fuse
    frames = []
    with caplog.at_level(logging.INFO, logger="kuatro.fusion.core") if caplog else contextlib.nullcontext():
        for at, _, _, sender, capture in sorted(events):
            if sender != COPY or copy:
                for address, args in capture.messages:
                    core.receive(address, args, timetag=capture.timetag, arrival_t=at, sender=sender)
            frames.append((at, core.step(at + 0.0005)))
    return core, frames


def ids(frames: list[tuple[float, SceneFrame]], since: float = 0.0) -> set[int]:
    return {pid for at, f in frames if at >= since for pid in f.user_ids.tolist()}


def said(caplog: pytest.LogCaptureFixture, text: str) -> int:
    return sum(text in r.getMessage() for r in caplog.records)


AGAIN = COPY_REGISTERS[1]  # the copy's first registration again, 2 s after its first
BEFORE = max(
    c.t for c in bundles(1, AGAIN - 0.1, AGAIN + 0.1) if c.t < AGAIN
)  # the real client's last bundle before it
STALLS = {
    "none": {},
    # the real client held up at the copy's start, for less than the stale time
    "client stalled at the copy's start": {"client_stall": (COPY_AT, COPY_AT + 0.2)},
    # silent for the stale time when the copy registers again, back 0.2 s after
    "client stalled at the copy's registration": {"client_stall": (AGAIN - STALE_S - 0.01, AGAIN + 0.2)},
    # the server itself held up from just after the real client's last bundle before the copy's
    # registration: it reads the registration first, then the real client's queue
    "server stalled at the copy's registration": {"server_stall": (BEFORE + LATENCY + 1e-4, BEFORE + 0.3)},
}


@pytest.mark.parametrize("stall", STALLS, ids=list(STALLS))
def test_a_copy_of_a_client_is_refused_and_every_step_is_the_show_without_it(stall, caplog):
    """None of the copy's data is used: every step has the ids and the very skeletons of the
    same show without it. The copy is the rival, refused, and said once."""
    core, frames = show(copy=True, **STALLS[stall], caplog=caplog)
    _, alone = show(copy=False, **STALLS[stall])
    assert ids(alone) == {0}
    for (at, f), (_, g) in zip(frames, alone, strict=True):
        assert f.user_ids.tolist() == g.user_ids.tolist(), f"at {at:.3f}: {f.user_ids} (without the copy {g.user_ids})"
        np.testing.assert_array_equal(f.positions, g.positions)
    sim1 = core.clients["sim1"]
    assert (sim1.sender, sim1.rival) == (REAL, COPY)
    assert core.stats.bad["wrong-sender"] >= 120  # its 4.5 s at 30 Hz, less the stalls
    assert said(caplog, "two addresses at once") == 1


def test_a_copy_that_took_the_id_while_the_real_client_stalled_gives_it_back(caplog):
    """The real client is held up for longer than the stale time after the copy registers
    again: silent, it may lose the id (a restart looks just so), and the copy's view is a
    second person meanwhile. Its next frame has the id back and the copy's view is dropped:
    from then on one person, the dancer's id, and the copy refused."""
    back = AGAIN + 0.4
    core, frames = show(copy=True, client_stall=(AGAIN - 0.3, back), caplog=caplog)
    _, alone = show(copy=False, client_stall=(AGAIN - 0.3, back))
    assert ids(alone) == {0}
    assert ids(frames, since=AGAIN) == {0, 1}  # the stall's ghost
    after = [f for at, f in frames if at > back + 0.01]
    assert after and all(f.user_ids.tolist() == [0] for f in after)
    sim1 = core.clients["sim1"]
    assert (sim1.sender, sim1.rival, sim1.displaced) == (REAL, COPY, None)
    assert said(caplog, f"sends from {REAL} again: the id is its own again, {COPY} refused") == 1
    assert said(caplog, "two addresses at once") == 1


def test_a_client_restarted_on_a_new_port_within_the_stale_time_takes_over(caplog):
    """The real sim1 process ends and a new one registers from another port 50 ms after its
    last frame: the new one's frames are taken, and sim1's once the old port has sent nothing
    for the stale time: one person throughout, nothing refused."""
    core, frames = show(copy=False, real_stops=COPY_AT, restart_at=COPY_AT + 0.05, caplog=caplog)
    sim1 = core.clients["sim1"]
    assert sim1.sender == RESTARTED and sim1.candidate is None and not sim1.held
    assert core.stats.bad == {} and ids(frames) == {0}
    assert said(caplog, f"client 'sim1' now registered from {RESTARTED} (was {REAL})") == 1
    (track,) = [core.tracks[k] for k in core.tracks if k[0] == "sim1"]  # the new process's frames: sim1's
    assert track.t > END - 0.1


def test_two_processes_started_at_once_the_first_to_register_keeps_the_id(caplog):
    """A launch script that starts the real client and a copy together: the copy registers
    before the first has sent anything and takes the id, but the first's frames have it back;
    from then on only the first's view is fused (a body at x = 0, the copy's at 1.5 m)."""
    core = FusionCore()
    with caplog.at_level(logging.INFO, logger="kuatro.fusion.core"):
        core.receive("/registerDevice", ("left", "kinect2"), timetag=None, arrival_t=0.0, sender=REAL)
        core.receive("/registerDevice", ("left", "kinect2"), timetag=None, arrival_t=0.001, sender=COPY)
        for k in range(1, 60):
            t = k / 30
            for sender, x in ((COPY, 1.5), (REAL, 0.0)):
                address, args = joints("left", 0, body_at(x, 2.0))
                core.receive(address, args, timetag=t, arrival_t=t + 0.001, sender=sender)
            frame = core.step(t + 0.002)
            if k > 1:
                assert len(frame.user_ids) == 1 and abs(frame.positions[0, 0, 0]) < 0.05
    left = core.clients["left"]
    assert (left.sender, left.rival) == (REAL, COPY)
    assert said(caplog, f"client 'left' sends from {REAL} again: the id is its own again, {COPY} refused") == 1
    assert core.stats.bad["wrong-sender"] == 58


def test_an_old_address_heard_long_after_a_restart_does_not_get_the_id_back(caplog):
    """A client restarted on a new port has the id. Its old port heard again after
    ``GIVE_BACK_S`` (a stale process, a datagram replayed) is any other address: its data is bad
    input (SPEC §9), counted, and the restarted client is fused as before. Within it, the old
    port would be a client that was only held up (the test above)."""
    core = FusionCore()
    with caplog.at_level(logging.INFO, logger="kuatro.fusion.core"):
        core.receive("/registerDevice", ("left", "kinect2"), timetag=None, arrival_t=0.0, sender=REAL)
        for k in range(1, 121):  # 4 s at 30 Hz: the old port streams for 1 s, the new one from 1.1 s
            t = k / 30
            if t <= 1.0:
                address, args = joints("left", 0, body_at(0.0, 2.0))
                core.receive(address, args, timetag=t, arrival_t=t + 0.001, sender=REAL)
            if abs(t - 1.1) < 1e-9:
                core.receive("/registerDevice", ("left", "kinect2"), timetag=None, arrival_t=t, sender=RESTARTED)
            if t >= 1.1:
                address, args = joints("left", 0, body_at(0.01, 2.0))
                core.receive(address, args, timetag=t, arrival_t=t + 0.001, sender=RESTARTED)
            if abs(t - 3.7) < 1e-9:  # the old port, 2.3 s after the new one took the id over
                address, args = joints("left", 0, body_at(1.5, 2.0))
                core.receive(address, args, timetag=t, arrival_t=t + 0.002, sender=REAL)
            frame = core.step(t + 0.003)
            if t > 1.1 + STALE_S + 0.05:  # (the new port's frames wait the stale time: a restart)
                assert len(frame.user_ids) == 1 and abs(frame.positions[0, 0, 0]) < 0.05, f"at {t:.3f}"
    left = core.clients["left"]
    assert left.sender == RESTARTED and left.candidate is None
    assert core.stats.bad["wrong-sender"] == 1
    assert said(caplog, "the id is its own again") == 0
