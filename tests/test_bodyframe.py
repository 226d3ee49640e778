"""Body frames: the client encoder's SPEC §2 messages and user-id lifecycle, the core's
in-process entry point (the wire's checks, the messages' effect), and the pipeline taking
arrays with the same fused result as the OSC round trip it replaced."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bodies import body_at
from kuatro.bodyframe import BodyFrame
from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.sensor import Sensor
from kuatro.server.pipeline import Pipeline, TimeMerger, deliver, register
from kuatro.sim import SimScene, scene_sensors
from kuatro.skeleton import JOINT_INDEX, N_JOINTS, HandState, body_centre
from kuatro.wire.client import ClientEncoder
from kuatro.wire.protocol import Joints, LostUser, NewUser, RegisterDevice, parse_client_message

OPEN, CLOSED = int(HandState.OPEN), int(HandState.CLOSED)


def frame(
    t: float, *bodies: tuple[int, np.ndarray], reassigned: tuple[int, ...] = (), hands: tuple[int, int] = (OPEN, CLOSED)
) -> BodyFrame:
    """A frame of the given ``(id, positions)`` bodies, every reported joint tracked."""
    positions = np.array([p for _, p in bodies]).reshape(-1, N_JOINTS, 3)
    confidence = np.where(np.isfinite(positions).all(axis=2), 1.0, 0.0)
    return BodyFrame.of(
        t, [u for u, _ in bodies], positions, confidence, [hands] * len(bodies), stamp=100.0 + t, reassigned=reassigned
    )


def records(messages: list) -> list:
    return [parse_client_message(address, args) for address, args in messages]


NOTHING = np.full((N_JOINTS, 3), np.nan)


# -------------------------------------------------------------------------- the encoder


def test_the_first_frame_registers_then_bodies_are_announced_reported_and_lost() -> None:
    encoder = ClientEncoder(lambda cid: "depth")
    first = records(encoder.messages(frame(0.0, (2, body_at(0, 2)), (0, body_at(1, 2))), "k1"))
    assert first[0] == RegisterDevice("k1", "depth")
    assert [type(r).__name__ for r in first[1:]] == ["NewUser", "Joints", "Hand", "Hand"] * 2
    assert [r.user_id for r in first if isinstance(r, NewUser)] == [2, 0]  # in frame order
    assert first[1].centre == pytest.approx(body_centre(body_at(0, 2), np.ones(N_JOINTS)))
    assert [(h.hand, h.state) for h in first[3:5]] == [(0, HandState.OPEN), (1, HandState.CLOSED)]

    again = records(encoder.messages(frame(0.1, (0, body_at(1, 2)), (2, body_at(0, 2))), "k1"))
    assert [type(r).__name__ for r in again] == ["Joints", "Hand", "Hand"] * 2

    gone = records(encoder.messages(frame(0.2, (0, body_at(1, 2))), "k1"))
    assert gone[0] == LostUser("k1", 2)  # /lostUser first in its frame
    assert encoder.announced("k1") == [0]
    assert records(encoder.messages(BodyFrame.empty(0.3), "k1")) == [LostUser("k1", 0)]


def test_a_body_reporting_no_joint_is_neither_announced_nor_lost() -> None:
    encoder = ClientEncoder(lambda cid: "depth")
    assert [a for a, _ in encoder.messages(frame(0.0, (1, NOTHING)), "k1")] == ["/registerDevice"]
    assert [a for a, _ in encoder.messages(frame(0.1, (1, body_at(0, 2))), "k1")] == [
        "/newUser",
        "/jointCoordinates",
        "/handState",
        "/handState",
    ]
    assert encoder.messages(frame(0.2, (1, NOTHING)), "k1") == []  # still there, nothing to say
    assert encoder.announced("k1") == [1]


def test_a_reassigned_id_is_lost_and_announced_again() -> None:
    encoder = ClientEncoder(lambda cid: "depth")
    encoder.messages(frame(0.0, (3, body_at(0, 2))), "k1")
    swap = records(encoder.messages(frame(0.1, (3, body_at(1, 3)), reassigned=(3,)), "k1"))
    assert [type(r).__name__ for r in swap] == ["LostUser", "NewUser", "Joints", "Hand", "Hand"]


def test_unreported_joints_are_left_out_of_the_message() -> None:
    positions = body_at(0, 2)
    positions[JOINT_INDEX["FootRight"]] = np.nan
    (_, _, joints, *_) = records(ClientEncoder(lambda cid: "depth").messages(frame(0.0, (0, positions)), "k1"))
    assert isinstance(joints, Joints) and joints.confidence[JOINT_INDEX["FootRight"]] == 0.0
    assert np.isnan(joints.positions[JOINT_INDEX["FootRight"]]).all()


def test_a_frame_naming_its_client_speaks_for_it() -> None:
    encoder = ClientEncoder(lambda cid: f"type-of-{cid}")
    messages = encoder.messages(dataclasses.replace(frame(0.0, (0, body_at(0, 2))), client_id="sub"), "master")
    assert messages[0] == ("/registerDevice", ("sub", "type-of-sub"))
    assert {args[0] for _, args in messages} == {"sub"}


# ------------------------------------------------------------------------- the core side


def core_with(*clients: str) -> FusionCore:
    core = FusionCore()
    for c in clients:
        register(core, c, "test")
    return core


def test_frames_reach_the_core_as_tracks_and_absent_ids_are_lost() -> None:
    core = core_with("k1")
    deliver(core, "k1", frame(0.0, (0, body_at(0, 2)), (1, body_at(1, 2))))
    assert set(core.tracks) == {("k1", 0), ("k1", 1)}
    np.testing.assert_array_equal(core.tracks[("k1", 1)].hands, [OPEN, CLOSED])
    deliver(core, "k1", frame(1 / 30, (1, body_at(1.1, 2)), (0, NOTHING)))
    np.testing.assert_allclose(core.tracks[("k1", 0)].positions, body_at(0, 2))  # no joint: kept as it was
    deliver(core, "k1", frame(2 / 30, (1, body_at(1.2, 2))))
    assert set(core.tracks) == {("k1", 1)}
    assert core.clients["k1"].frames == 4
    assert list(core.step(2 / 30).user_ids) == [0]


BAD = [
    (
        "non-finite",
        lambda f: dataclasses.replace(
            f, positions=np.where(np.arange(N_JOINTS)[None, :, None] == 3, np.inf, f.positions)
        ),
    ),
    ("non-finite", lambda f: dataclasses.replace(f, confidence=np.full_like(f.confidence, np.nan))),
    ("bad-confidence", lambda f: dataclasses.replace(f, confidence=f.confidence * 1.5)),
    ("bad-user-id", lambda f: dataclasses.replace(f, ids=np.array([64]))),
    ("bad-user-id", lambda f: dataclasses.replace(f, ids=np.array([-1]))),
    ("bad-hand-state", lambda f: dataclasses.replace(f, hands=np.array([[7, 0]], dtype=np.int8))),
    ("wrong-types", lambda f: dataclasses.replace(f, positions=f.positions[:, :20])),
]


@pytest.mark.parametrize(("kind", "spoil"), BAD)
def test_bad_frames_are_counted_by_kind_and_dropped(kind, spoil) -> None:
    core = core_with("k1")
    deliver(core, "k1", spoil(frame(0.0, (0, body_at(0, 2)))))
    assert core.stats.bad[kind] == 1 and not core.tracks
    deliver(core, "k1", frame(0.1, (0, body_at(0, 2))))  # good input keeps flowing
    assert ("k1", 0) in core.tracks


def test_duplicate_ids_and_unregistered_clients_are_refused() -> None:
    core = core_with("k1")
    deliver(core, "k1", frame(0.0, (0, body_at(0, 2)), (0, body_at(1, 2))))
    deliver(core, "k9", frame(0.0, (0, body_at(0, 2))))
    assert core.stats.bad["bad-user-id"] == 1 and core.stats.bad["unregistered-client"] == 1
    assert not core.tracks


@settings(max_examples=60, deadline=None)
@given(
    ids=st.lists(st.integers(0, 8), min_size=0, max_size=4, unique=True),
    shifts=st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4),
    hidden=st.lists(st.booleans(), min_size=N_JOINTS, max_size=N_JOINTS),
    hands=st.tuples(st.sampled_from(list(HandState)), st.sampled_from(list(HandState))),
)
def test_a_frame_does_to_the_core_what_its_messages_do(ids, shifts, hidden, hands) -> None:
    """``deliver`` ≡ the encoder's messages through ``receive``."""
    direct, wire = core_with("k1"), core_with("k1")
    encoder = ClientEncoder(lambda cid: "test")
    for k in range(3):
        bodies = []
        for j, uid in enumerate(ids[k:] if k < 2 else ids[:1]):
            p = body_at(shifts[j] + 0.01 * k, 2.5)
            p[np.array(hidden) & (np.arange(N_JOINTS) != 0)] = np.nan
            bodies.append((uid, p))
        f = frame(k / 30, *bodies, hands=(int(hands[0]), int(hands[1])))
        deliver(direct, "k1", f)
        for address, args in encoder.messages(f, "k1"):
            wire.receive(address, args, timetag=f.timetag, arrival_t=f.t)
        assert set(direct.tracks) == set(wire.tracks)
        for key, track in direct.tracks.items():
            other = wire.tracks[key]
            np.testing.assert_allclose(track.positions, other.positions, atol=1e-6)  # OSC floats are 32-bit
            np.testing.assert_array_equal(track.confidence, other.confidence)
            np.testing.assert_array_equal(track.hands, other.hands)
            assert track.t == other.t


# ------------------------------------------------------------------------- the pipeline


def run_old_way(core: FusionCore, sensors: list[Sensor], seconds: float) -> list:
    """The pipeline as it was before body frames: each capture's messages into
    ``receive`` (numpy → list → parse → numpy)."""
    clock = VirtualClock(0.0)
    merger = TimeMerger([s.captures(clock) for s in sensors])
    out = []
    for k in range(1, int(seconds * 30) + 1):
        t = k * (1.0 / 30.0)  # as the pipeline counts its frame times
        clock.sleep_until(t)
        for capture in merger.pop_due(t):
            for address, args in capture.messages:
                core.receive(address, args, timetag=capture.timetag, arrival_t=capture.t)
        out.append(core.step(t))
    return out


def test_the_pipeline_fuses_arrays_as_it_fused_messages() -> None:
    scene = SimScene.around(3, radius_m=3.0, dancers=2, seed=6)
    seconds = 8.0
    new = list(
        Pipeline(
            FusionCore(scene.true_calibration()), scene_sensors(scene, duration_s=seconds), VirtualClock(0.0)
        ).frames(seconds)
    )
    old = run_old_way(FusionCore(scene.true_calibration()), scene_sensors(scene, duration_s=seconds), seconds)
    assert len(new) == len(old) == 240
    assert sum(len(f) for f in new) > 300
    for a, b in zip(new, old):
        assert a.t == b.t and list(a.user_ids) == list(b.user_ids)
        assert a.new_users == b.new_users and a.lost_users == b.lost_users
        np.testing.assert_array_equal(a.positions, b.positions)  # the same numbers, not merely close
        np.testing.assert_array_equal(a.hands, b.hands)


def test_body_frames_and_the_send_helpers_are_part_of_the_public_face(udp_peer) -> None:
    import kuatro

    assert kuatro.BodyFrame is BodyFrame
    sender = kuatro.UdpSender(kuatro.parse_address(f":{udp_peer.address[1]}"))
    sender.send(kuatro.encode_message("/lostUser", [3]))
    sender.close()
    (message,) = udp_peer.messages(timeout=0.5)
    assert (message.address, message.args) == ("/lostUser", (3,))
    assert [m.args for m in kuatro.decode_packet(kuatro.encode_message("/x", ["a", 1.5]))] == [("a", 1.5)]
