"""The replay sensor: takes and Kinect v2 JSON frames, played with their timing on any clock."""

from __future__ import annotations

import gzip
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from bodies import body_at
from conftest import UdpPeer, shared_data
from kinect2_json import kinect2_frames, write_kinect2_json
from kuatro.client import run_client
from kuatro.clock import VirtualClock
from kuatro.errors import ConfigError, TakeError
from kuatro.fusion.core import FusionCore
from kuatro.plugins.sensors.replay import ReplaySensor
from kuatro.registry import load_plugins
from kuatro.server.pipeline import Pipeline, TimeMerger
from kuatro.sim import SimScene, scene_sensors
from kuatro.skeleton import HandState
from kuatro.wire.client import Capture
from kuatro.wire.protocol import Joints, NewUser, client_joint_message, parse_client_message
from kuatro.wire.take import TakeWriter

START = 1_000.0


def write_take(path: Path, lines: list[tuple[float, str, tuple]]) -> Path:
    with TakeWriter(path) as writer:
        for t, address, args in lines:
            writer.write(t, address, args)
    return path


def joints(client: str, user: int = 0, x: float = 0.0) -> tuple[str, tuple]:
    return client_joint_message(client, user, body_at(x, 2.0), np.ones(25))


@pytest.fixture
def small_take(tmp_path: Path) -> Path:
    """One client, three frames at 0, 0.1 and 0.25 s, announced and lost."""
    return write_take(
        tmp_path / "small.take.jsonl",
        [
            (0.0, "/registerDevice", ("k1", "kinect2")),
            (0.0, "/newUser", ("k1", 0, 0.0, 1.0, 2.0)),
            (0.0, *joints("k1")),
            (0.1, *joints("k1", x=0.1)),
            (0.1, "/handState", ("k1", 0, "left", "open")),
            (0.25, *joints("k1", x=0.2)),
            (0.25, "/lostUser", ("k1", 0)),
        ],
    )


def play(sensor: ReplaySensor, clock: VirtualClock, limit: int | None = None) -> list[Capture]:
    """Drive the sensor as a client does: sleep until each capture, then take it."""
    out = []
    for capture in itertools.islice(sensor.captures(clock), limit):
        clock.sleep_until(capture.t)
        out.append(capture)
    return out


def test_captures_follow_the_take_timing(small_take: Path) -> None:
    clock = VirtualClock(START)
    captures = play(ReplaySensor(str(small_take)), clock)
    assert [c.t for c in captures] == [START, START + 0.1, START + 0.25]
    assert [c.stamp for c in captures] == [c.t for c in captures]
    assert [[a for a, _ in c.messages] for c in captures] == [
        ["/registerDevice", "/newUser", "/jointCoordinates"],
        ["/jointCoordinates", "/handState"],
        ["/jointCoordinates", "/lostUser"],
    ]
    assert clock.now() == START + 0.25  # the virtual clock moved only as far as the take


def test_speed_two_halves_the_times(small_take: Path) -> None:
    captures = play(ReplaySensor(str(small_take), {"speed": 2}), VirtualClock(START))
    assert [c.t - START for c in captures] == pytest.approx([0.0, 0.05, 0.125])


def test_loop_repeats_after_one_frame(small_take: Path) -> None:
    captures = play(ReplaySensor(str(small_take), {"loop": "true"}), VirtualClock(START), limit=9)
    period = 0.25 + 1 / 30
    expected = [k * period + t for k in range(3) for t in (0.0, 0.1, 0.25)]
    assert [c.t - START for c in captures] == pytest.approx(expected)
    assert captures[3].messages[0][0] == "/registerDevice"  # the take's own line, replayed
    assert captures[3].messages[1][0] == "/newUser"


def test_options_come_from_the_config_and_are_checked(small_take: Path) -> None:
    assert ReplaySensor(None, {"path": str(small_take), "speed": 4.0}).options.speed == 4.0
    with pytest.raises(ConfigError, match="replay:PATH"):
        ReplaySensor(None)
    with pytest.raises(ConfigError, match="speed must be a number > 0"):
        ReplaySensor(str(small_take), {"speed": 0})
    with pytest.raises(ConfigError, match="unknown option 'sped'"):
        ReplaySensor(str(small_take), {"sped": 2})


def test_paths_with_commas_and_equals_are_paths(tmp_path: Path, small_take: Path) -> None:
    odd = tmp_path / "take,speed=2.take.jsonl"
    odd.write_bytes(small_take.read_bytes())
    sensor = load_plugins(entry_points=False).make_sensor(f"replay:{odd}")
    assert isinstance(sensor, ReplaySensor) and sensor.options.speed == 1.0
    assert sensor.path == odd


def test_a_bad_take_fails_at_construction_or_names_its_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.take.jsonl"
    path.write_text('{"format": "kuatro-take", "version": 3}\n')
    with pytest.raises(TakeError, match="version 3"):
        ReplaySensor(str(path))
    path.write_text(
        '{"format": "kuatro-take", "version": 1}\n'
        '{"t": 0, "address": "/lostUser", "args": ["k1", 0]}\n'
        '{"t": 1, "address": "/nope", "args": []}\n'
    )
    with pytest.raises(TakeError, match=rf"{path}:3: unknown address"):
        play(ReplaySensor(str(path)), VirtualClock())


def test_each_client_of_one_instant_gets_its_own_capture(tmp_path: Path) -> None:
    path = write_take(
        tmp_path / "two.take.jsonl",
        [
            (0.0, *joints("a")),
            (0.0, *joints("b", x=1.0)),
            (0.0, "/handState", ("a", 0, "left", "closed")),
            (0.5, *joints("b", x=1.1)),
        ],
    )
    captures = play(ReplaySensor(str(path)), VirtualClock(START))
    clients = [{args[0] for _, args in c.messages} for c in captures]
    assert clients == [{"a"}, {"b"}, {"b"}, {"a"}, {"b"}]
    # Neither client registered nor announced its user in the take: the sensor does both,
    # and at the end the users still present leave.
    first_a = captures[0].messages
    assert [a for a, _ in first_a] == ["/registerDevice", "/newUser", "/jointCoordinates", "/handState"]
    assert first_a[0][1] == ("a", "replay")
    new_user = parse_client_message(*first_a[1])
    assert isinstance(new_user, NewUser) and new_user.centre == pytest.approx((0.0, 1.3175, 2.0))
    assert [a for a, _ in captures[2].messages] == ["/jointCoordinates"]
    assert captures[3].messages == (("/lostUser", ("a", 0)),) and captures[3].t == START + 0.5
    assert captures[4].messages == (("/lostUser", ("b", 0)),)


def play_two_cameras(sensor: ReplaySensor) -> tuple[list[Capture], VirtualClock]:
    """Play a take of two Azure Kinects (master and sub): every capture holds one client's
    messages, both clients are heard, and captures come in time order."""
    assert sensor.client_id == "master" and sensor.register_message() == ("/registerDevice", ("master", "azure-kinect"))
    clock = VirtualClock(START)
    captures = play(sensor, clock)
    per_capture_clients = [{args[0] for _, args in c.messages} for c in captures]
    assert all(len(c) == 1 for c in per_capture_clients)
    assert {c for (c,) in per_capture_clients} == {"master", "sub"}
    assert all(b.t >= a.t for a, b in zip(captures, captures[1:]))
    return captures, clock


def joint_lines_per_client(captures: list[Capture]) -> dict[str, int]:
    return {
        client: sum(1 for c in captures for a, args in c.messages if a == "/jointCoordinates" and args[0] == client)
        for client in ("master", "sub")
    }


def test_a_two_camera_take_replays_as_two_clients_that_re_register(tmp_path: Path) -> None:
    """As the real take below, made here: two hardware-synchronised cameras (the second fires
    1 ms after the first), each registered once at the start, each missing some frames."""
    lines: list[tuple[float, str, tuple]] = [
        (0.0, "/registerDevice", ("master", "azure-kinect")),
        (0.001, "/registerDevice", ("sub", "azure-kinect")),
    ]
    written = {"master": 0, "sub": 0}
    for k in range(7 * 30):
        for client, delay, missing in (("master", 0.0, 11), ("sub", 0.001, 7)):
            if k % missing != 5:  # a frame in which this camera saw nobody is absent
                lines.append((k / 30 + delay, *joints(client, x=0.01 * k)))
                written[client] += 1
    lines.sort(key=lambda line: line[0])
    sensor = ReplaySensor(str(write_take(tmp_path / "two.take.jsonl", lines)))
    captures, clock = play_two_cameras(sensor)
    assert 6.9 < clock.now() - START < 7.1
    assert joint_lines_per_client(captures) == written
    for capture in captures:
        for address, args in capture.messages:
            parse_client_message(address, args)
    registrations = [(args, c.t) for c in captures for a, args in c.messages if a == "/registerDevice"]
    for client in ("master", "sub"):
        times = [t for args, t in registrations if args == (client, "azure-kinect")]
        assert len(times) == 4 and np.diff(times) == pytest.approx(np.full(3, 2.0), abs=0.05)
    assert {args for args, _ in registrations} == {("master", "azure-kinect"), ("sub", "azure-kinect")}
    assert all(sum(a == "/jointCoordinates" for a, _ in c.messages) <= 1 for c in captures)


def test_the_real_azure_take_replays_as_two_clients() -> None:
    path = shared_data("takes/azure-dual-squats.take.jsonl")
    sensor = ReplaySensor(str(path))
    captures, clock = play_two_cameras(sensor)
    assert 31.0 < clock.now() - START < 33.0
    assert joint_lines_per_client(captures) == {"master": 862, "sub": 943}
    for capture in captures[:100]:
        for address, args in capture.messages:
            parse_client_message(address, args)
    # Both clients re-register every 2 s with their own sensor type, as live clients would, so a
    # lost /registerDevice does not silence one for the rest of the take.
    registrations = [(args, c.t) for c in captures for a, args in c.messages if a == "/registerDevice"]
    for client in ("master", "sub"):
        times = [t for args, t in registrations if args == (client, "azure-kinect")]
        assert 15 <= len(times) <= 17 and np.diff(times) == pytest.approx(np.full(len(times) - 1, 2.0), abs=0.05)
    assert {args for args, _ in registrations} == {("master", "azure-kinect"), ("sub", "azure-kinect")}
    # One skeleton per captured frame of each camera: a capture never holds two of one client.
    assert all(sum(a == "/jointCoordinates" for a, _ in c.messages) <= 1 for c in captures)


def test_a_gzip_take_replays_the_same(small_take: Path, tmp_path: Path) -> None:
    packed = tmp_path / "small.take.jsonl.gz"
    packed.write_bytes(gzip.compress(small_take.read_bytes()))
    plain = play(ReplaySensor(str(small_take)), VirtualClock(START))
    assert play(ReplaySensor(str(packed)), VirtualClock(START)) == plain


# ------------------------------------------------------------------------- Kinect JSON


@pytest.fixture(params=["synthetic-squats.json", "exercise-reference.json", "exercise-attempt.json"])
def kinect_json(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    """A Kinect v2 JSON file: one made here (runs everywhere), and the two real recordings of
    ../shared/data as cross-checks (skipped where they are absent)."""
    if request.param.startswith("synthetic"):
        return write_kinect2_json(tmp_path / request.param, kinect2_frames(75))
    return shared_data(f"kinect2-json/{request.param}")


def test_kinect_json_replays_as_one_sensor_with_one_user(kinect_json: Path) -> None:
    path = kinect_json
    frames = json.loads(path.read_text())[0]
    sensor = ReplaySensor(str(path))
    assert sensor.client_id == path.stem
    captures = play(sensor, VirtualClock(START))
    assert len(captures) == len(frames) + 1  # every frame has the body, then it is lost
    assert [c.t - START for c in captures[:-1]] == pytest.approx([k / 30 for k in range(len(frames))])
    messages = [m for c in captures for m in c.messages]
    assert messages[0] == ("/registerDevice", (path.stem, "kinect2"))
    records = [parse_client_message(a, args) for a, args in messages]
    assert {r.client_id for r in records} == {path.stem}
    assert [a for a, _ in messages].count("/newUser") == 1
    assert messages[-1] == ("/lostUser", (path.stem, 0))
    skeletons = [r for r in records if isinstance(r, Joints)]
    assert len(skeletons) == len(frames)
    assert {r.user_id for r in skeletons} == {0}
    assert all((r.confidence == 1.0).all() for r in skeletons)  # the format has no tracking state
    # The first joint is SpineBase, straight from the file's first frame.
    first = frames[0]["bodies"][0]["joints"][0]
    assert skeletons[0].positions[0] == pytest.approx([first["cameraX"], first["cameraY"], first["cameraZ"]])
    hands = {args[3] for a, args in messages if a == "/handState"}
    assert hands <= {"unknown", "open", "closed", "lasso"}


def test_kinect_json_takes_the_given_client_id_speed_and_a_flat_list(tmp_path: Path) -> None:
    frames = kinect2_frames(10)
    flat = tmp_path / "flat.json.gz"
    flat.write_bytes(gzip.compress(json.dumps(frames).encode()))
    sensor = ReplaySensor(str(flat), {"speed": 2.0}, client_id="front")
    captures = play(sensor, VirtualClock(START))
    assert {args[0] for c in captures for _, args in c.messages} == {"front"}
    assert captures[-2].t - START == pytest.approx(9 / 30 / 2)


def test_kinect_json_loops_with_the_person_lost_and_found_again(tmp_path: Path) -> None:
    frames = kinect2_frames(4)
    path = tmp_path / "short.json"
    path.write_text(json.dumps([frames]))
    captures = play(ReplaySensor(str(path), {"loop": True}), VirtualClock(START), limit=10)
    addresses = [[a for a, _ in c.messages] for c in captures]
    assert addresses[0][:2] == ["/registerDevice", "/newUser"]
    assert addresses[4] == ["/lostUser"] and addresses[5][0] == "/newUser"  # registered once
    assert captures[5].t - START == pytest.approx(4 / 30)  # one frame after the last one


def test_a_broken_kinect_frame_is_named(tmp_path: Path) -> None:
    frames = kinect2_frames(5)
    del frames[3]["bodies"][0]["joints"][7]
    path = tmp_path / "broken.json"
    path.write_text(json.dumps([frames]))
    with pytest.raises(TakeError, match=rf"{path}: frame 4: body 0: joints must be a list of 25"):
        ReplaySensor(str(path))


# -------------------------------------------------------------------------- end to end


def test_replay_through_the_client_stamps_bundles_with_take_times(small_take: Path) -> None:
    peer = UdpPeer()
    try:
        clock = VirtualClock(START)
        frames = run_client(ReplaySensor(str(small_take)), peer.address, clock)
        received = peer.messages(timeout=1.0)
    finally:
        peer.close()
    assert frames == 3
    assert sorted({m.timetag - START for m in received}) == pytest.approx([0.0, 0.1, 0.25], abs=1e-6)
    assert [m.address for m in received].count("/jointCoordinates") == 3
    assert all(m.args[0] == "k1" for m in received)


# ------------------------------------------------------------------ in-process: body frames


def test_take_frames_are_one_per_client_and_instant_with_every_active_user(tmp_path: Path) -> None:
    path = write_take(
        tmp_path / "two.take.jsonl",
        [
            (0.0, "/registerDevice", ("a", "azure-kinect")),
            (0.0, *joints("a")),
            (0.0, *joints("b", x=1.0)),
            (0.0, "/handState", ("a", 0, "left", "closed")),
            (0.5, *joints("b", 1, x=1.1)),
        ],
    )
    sensor = ReplaySensor(str(path))
    clock = VirtualClock(START)
    frames = list(sensor.frames(clock))
    assert [(f.client_id, f.t - START, f.ids.tolist()) for f in frames] == [
        ("a", 0.0, [0]),
        ("b", 0.0, [0]),
        ("b", 0.5, [0, 1]),
        ("a", 0.5, []),
        ("b", 0.5, []),
    ]
    np.testing.assert_allclose(frames[0].positions[0], body_at(0.0, 2.0))
    assert frames[0].hands.tolist() == [[int(HandState.CLOSED), int(HandState.UNKNOWN)]]
    assert np.isnan(frames[2].positions[0]).all()  # b's user 0 is still there, with nothing new
    assert [sensor.device_type(c) for c in ("a", "b")] == ["azure-kinect", "replay"]


def _fused(sensor_factory, through_messages: bool, seconds: float) -> list:
    core = FusionCore()
    clock = VirtualClock(START)
    if not through_messages:
        return list(Pipeline(core, [sensor_factory()], clock).frames(seconds))
    merger = TimeMerger([sensor_factory().captures(clock)])
    out = []
    for k in range(1, int(seconds * 30) + 1):
        t = START + k * (1.0 / 30.0)
        clock.sleep_until(t)
        for capture in merger.pop_due(t):
            for address, args in capture.messages:
                core.receive(address, args, timetag=capture.timetag, arrival_t=capture.t)
        out.append(core.step(t))
    return out


def _assert_same_scenes(new: list, old: list) -> None:
    """``new`` (the pipeline, which ends with its sensor) against the start of ``old``."""
    assert len(old) >= len(new) and sum(len(f) for f in new) > 0
    for a, b in zip(new, old):
        assert list(a.user_ids) == list(b.user_ids) and a.lost_users == b.lost_users
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-12)
        np.testing.assert_array_equal(a.hands, b.hands)


def test_a_take_fuses_the_same_as_frames_or_as_its_messages(tmp_path: Path) -> None:
    scene = SimScene.around(2, dancers=2, seed=5)
    with TakeWriter(tmp_path / "sim.take.jsonl") as writer:
        lines = []
        for sensor in scene_sensors(scene, duration_s=6.0):
            clock = VirtualClock(0.0)
            for capture in sensor.captures(clock):
                clock.sleep_until(capture.t)
                lines += [(capture.t, a, args) for a, args in capture.messages]
        for t, address, args in sorted(lines, key=lambda line: line[0]):
            writer.write(t, address, args)
    path = tmp_path / "sim.take.jsonl"
    _assert_same_scenes(
        _fused(lambda: ReplaySensor(str(path)), False, 7.0), _fused(lambda: ReplaySensor(str(path)), True, 7.0)
    )


def test_kinect_json_fuses_the_same_as_frames_or_as_messages(tmp_path: Path) -> None:
    path = write_kinect2_json(tmp_path / "k.json", kinect2_frames(75))
    _assert_same_scenes(
        _fused(lambda: ReplaySensor(str(path)), False, 3.0), _fused(lambda: ReplaySensor(str(path)), True, 3.0)
    )


def test_the_real_takes_fuse_the_same_as_frames_or_as_messages() -> None:
    for path in (shared_data("takes/azure-dual-squats.take.jsonl"), shared_data("kinect2-json/exercise-attempt.json")):
        new = _fused(lambda p=path: ReplaySensor(str(p)), False, 4.0)
        _assert_same_scenes(new, _fused(lambda p=path: ReplaySensor(str(p)), True, 4.0))
