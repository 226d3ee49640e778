"""The core's batch door (``FusionCore.receive_skeletons``, issue 19) does exactly what its one-skeleton
door does to each skeleton in turn: simulated sensors' frames, with frames that come late, tracks
sent twice, senders that are refused and a client that registers late, give byte-identical scenes,
counts, client clocks and log lines through either door."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import LogLines
from kuatro.clock import VirtualClock
from kuatro.fusion import client_clock
from kuatro.fusion.core import FusionCore, SkeletonBatch, SkeletonIn
from kuatro.server.intake import frame_input
from kuatro.server.pipeline import TimeMerger
from kuatro.sim.scene import SimScene
from kuatro.sim.sensor import scene_sensors
from kuatro.skeleton import HANDS, HandState


def _sender(k: int) -> str:
    return f"127.0.0.1:{9000 + k}"


def _perform(seed: int, batched: bool, seconds: float = 3.0, wire: bool = False) -> dict[str, object]:
    """A 4-sensor, 3-dancer simulated scene through one core: every tick's skeletons (several
    sensors' frames) through one door or the other. Seeded mischief, the same for both doors: a
    frame held back a tick (late), a frame's skeletons sent twice (the first copy superseded), a
    frame from another port of the host or another host (refused once it is not a stray), the
    last sensor registering only after a second (refused until then). ``wire``: the skeletons as
    ``kuatro client`` sends them, each followed by its left and right ``/handState`` (the batch's
    ``hand_states``, or the messages one by one), now and then a hand state for a body that has
    no skeleton in the frame."""
    scene = SimScene.around(4, 3.0, 3, seed=seed)
    sensors = scene_sensors(scene)
    core = FusionCore(scene.true_calibration(sensors[0].client_id))
    clock = VirtualClock(0.0)
    merger = TimeMerger([s.frames(clock) for s in sensors])
    index = {s.client_id: k for k, s in enumerate(sensors)}
    rng = np.random.default_rng([seed, 19])
    lines = LogLines()
    logger = logging.getLogger("kuatro.fusion.core")
    logger.addHandler(lines)
    old_level = logger.level
    logger.setLevel(logging.DEBUG)
    held: list[tuple[str, object]] = []
    out = []
    try:
        for s in sensors[:-1]:
            core.receive(
                "/registerDevice",
                (s.client_id, "simulated"),
                timetag=None,
                arrival_t=0.0,
                sender=_sender(index[s.client_id]),
            )
        for k in range(1, int(seconds * 30)):
            t = k / 30
            clock.sleep_until(t)
            if k == 30:
                last = sensors[-1].client_id
                core.receive("/registerDevice", (last, "simulated"), timetag=None, arrival_t=t, sender=_sender(3))
            due = [(sensors[i].client_id, f) for i, f in merger.pop_due_indexed(t)] + held  # held: after newer ones
            held = []
            events: list[tuple[str, object]] = []
            for cid, frame in due:
                if rng.random() < 0.1 and k > 5:
                    held.append((cid, frame))  # delivered after the next tick's frames: late
                    continue
                lost, skeletons = frame_input(cid, frame, core.tracks)
                events += [("lost", (cid, u)) for u in lost]
                sender = _sender(index[cid])
                roll = rng.random()
                if roll < 0.04:
                    sender = f"127.0.0.1:{7000 + int(rng.integers(3))}"  # another port of its host
                elif roll < 0.07:
                    sender = "10.0.0.9:9000"  # another host
                for s in skeletons:
                    s.sender, s.arrival_t = sender, t
                if skeletons and rng.random() < 0.1:  # the frame twice: the first copy superseded
                    events += [("skeleton", _copy(s, superseded=True, wire=wire)) for s in skeletons]
                for s in skeletons:
                    states, stamp = [] if s.hands is None else s.hands.tolist(), s.timetag
                    events.append(("skeleton", _copy(s, superseded=False, wire=wire)))
                    if wire:
                        for h in (0, 1):
                            events.append(("hand", (cid, s.user_id, h, states[h], stamp, t, sender)))
                        if rng.random() < 0.1:  # a body with no skeleton here (one lost, or never seen)
                            events.append(
                                ("hand", (cid, int(rng.integers(4)), 1, int(rng.integers(4)), stamp, t, sender))
                            )
            _deliver(core, events, batched)
            out.append(core.step(t))
    finally:
        logger.removeHandler(lines)
        logger.setLevel(old_level)
    return {
        "frames": [_bytes_of(f) for f in out],
        "stats": (core.stats.messages, core.stats.frames_in, core.stats.late, dict(core.stats.bad)),
        "clients": {cid: _clock_of(c) for cid, c in core.clients.items()},
        "log": lines.lines,
    }


def _copy(s: SkeletonIn, *, superseded: bool, wire: bool = False) -> SkeletonIn:
    hands = None if wire else s.hands  # (on the wire, the hands are messages of their own)
    return SkeletonIn(
        s.client_id, s.user_id, s.positions, s.confidence, s.timetag, s.arrival_t, s.sender, hands, superseded, s.part
    )


def _deliver(core: FusionCore, events: list[tuple[str, object]], batched: bool) -> None:
    """The events in order; with ``batched``, each run of consecutive skeletons (and the hand
    states after them) as one batch, else each hand state as its ``/handState`` message."""
    run: list[SkeletonIn] = []
    hands: list[tuple[int, int, int, int]] = []
    for kind, what in [*events, ("end", None)]:
        if kind == "skeleton":
            if batched:
                run.append(what)  # type: ignore[arg-type]
            else:
                core.receive_skeleton(what)  # type: ignore[arg-type]
            continue
        if kind == "hand":
            cid, user, hand, state, stamp, t, sender = what  # type: ignore[misc]
            if batched:
                hands.append((len(run) - 1, user, hand, state))
            else:
                args = (cid, user, HANDS[hand], HandState(state).label)
                core.receive("/handState", args, timetag=stamp, arrival_t=t, sender=sender)
            continue
        if run:
            batch = SkeletonBatch.of(run)
            batch.hand_states = hands or None
            core.receive_skeletons(batch)
            run, hands = [], []
        if kind == "lost":
            core.receive("/lostUser", what, timetag=None, arrival_t=core.last_step_t)  # type: ignore[arg-type]


def _bytes_of(frame) -> tuple[object, ...]:
    return (
        frame.user_ids.tobytes(),
        frame.positions.tobytes(),
        frame.confidence.tobytes(),
        frame.hands.tobytes(),
        frame.new_users,
        frame.lost_users,
        frame.returned_users,
    )


def _clock_of(client) -> tuple[object, ...]:
    return (
        client.offset_s,
        client.rate_hz,
        client.frames,
        client.behind_since,
        client.owner_data,
        client.last_data,
        sorted(client.strays),
    )


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_batch_door_leaves_the_core_as_the_one_skeleton_door_does(seed):
    one, batch = _perform(seed, batched=False), _perform(seed, batched=True)
    assert batch["stats"] == one["stats"]
    assert batch["clients"] == one["clients"]
    assert batch["log"] == one["log"]
    assert batch["frames"] == one["frames"]
    messages, frames_in, late, bad = one["stats"]  # the mischief happened
    assert late > 0 and messages > frames_in + late
    assert {"unregistered-client", "wrong-sender"} <= set(bad)
    assert any(len(f[0]) for f in one["frames"])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_batch_door_takes_hand_states_as_their_messages_one_by_one_would(seed):
    """The client's layout: each skeleton then its two hand states, and hand states for bodies
    with no skeleton in the frame; the same scenes (hands included), counts, clocks and log lines."""
    one, batch = _perform(seed, batched=False, wire=True), _perform(seed, batched=True, wire=True)
    assert batch["stats"] == one["stats"]
    assert batch["clients"] == one["clients"]
    assert batch["log"] == one["log"]
    assert batch["frames"] == one["frames"]
    messages, frames_in, late, bad = one["stats"]
    assert late > 0 and messages > 2 * frames_in and {"unregistered-client", "wrong-sender"} <= set(bad)
    assert len({f[3] for f in one["frames"]}) > 3  # the hands changed from frame to frame


def test_a_datagram_of_one_client_runs_the_clock_offset_estimator_once_not_once_a_skeleton(monkeypatch):
    """The skeletons of one bundle share its timetag and arrival: after the first call a second
    leaves the estimate as it is (the time since the previous arrival is 0), so the rest take
    the same capture time, one call in all; a call that still moves it (a client falling behind:
    the spell's minimum becomes its offset) is followed by others until one leaves it."""
    core = FusionCore()
    core.receive("/registerDevice", ("k1", "test"), timetag=None, arrival_t=0.0, sender="a:1")
    client = core.clients["k1"]
    calls = []
    real = client_clock.server_time

    def counted(*args):
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(client_clock, "server_time", counted)
    twin = FusionCore()
    twin.receive("/registerDevice", ("k1", "test"), timetag=None, arrival_t=0.0, sender="a:1")
    assert client_clock.server_times(client, 10.0, 10.5, 6) == [10.5] * 6 and len(calls) == 1
    assert [real(twin.clients["k1"], 10.0, 10.5)[0] for _ in range(6)] == [10.5] * 6
    assert client_clock.server_times(client, 10.1, 10.6, 1) == [10.6] and len(calls) == 2
    # Behind for longer than FALL_BEHIND_S: the first call takes the spell's best latency and
    # ends the spell, the second starts a new one (this frame is later than that best), the
    # third changes nothing. One by one, the same.
    twin = FusionCore()
    twin.receive("/registerDevice", ("k1", "test"), timetag=None, arrival_t=0.0, sender="a:1")
    other = twin.clients["k1"]
    for c in (client, other):
        c.offset_s, c.behind_since, c.behind_min, c.last_arrival = 0.5, 10.0, 0.6, 12.9
    calls.clear()
    times = client_clock.server_times(client, 12.0, 13.0, 4)
    one = [real(other, 12.0, 13.0)[0] for _ in range(4)]
    assert times == one and len(calls) == 3
    assert (client.offset_s, client.behind_since, client.behind_min) == (
        other.offset_s,
        other.behind_since,
        other.behind_min,
    )


@settings(max_examples=300, deadline=None)
@given(
    offset=st.one_of(st.none(), st.floats(-100.0, 100.0)),
    behind=st.one_of(st.none(), st.floats(0.0, 20.0)),
    behind_min=st.floats(-100.0, 100.0),
    last=st.one_of(st.just(float("nan")), st.floats(0.0, 20.0)),
    rate=st.floats(0.0, 200.0),
    frames=st.integers(0, 2),
    timetag=st.one_of(st.none(), st.floats(-100.0, 100.0)),
    arrival=st.floats(0.0, 30.0),
    count=st.integers(1, 20),
)
def test_the_estimator_for_a_datagram_is_its_calls_one_by_one(
    offset, behind, behind_min, last, rate, frames, timetag, arrival, count
):
    """Whatever the client's clock state (an offset or none, a spell behind or none, a jump, no
    timetag), ``server_times`` gives what ``count`` calls of ``server_time`` give, and leaves
    the client as they do."""
    cores = (FusionCore(), FusionCore())
    clients = []
    for core in cores:
        core.receive("/registerDevice", ("k1", "test"), timetag=None, arrival_t=0.0, sender="a:1")
        c = core.clients["k1"]
        c.offset_s, c.behind_since, c.behind_min, c.last_arrival, c.rate_hz, c.frames = (
            offset,
            behind,
            behind_min,
            last,
            rate,
            frames,
        )
        clients.append(c)
    times = client_clock.server_times(clients[0], timetag, arrival, count)
    one = [client_clock.server_time(clients[1], timetag, arrival)[0] for _ in range(count)]
    assert repr(times) == repr(one)
    assert repr(clients[0]) == repr(clients[1])
