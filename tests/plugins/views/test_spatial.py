"""The ``spatial`` view on real loopback sockets, its datagrams decoded by python-osc (an
independent parser) and received by liblo's oscdump: ADM-OSC v1.0's addresses, types and ranges,
the IEM encoders' angles, raw gains against the DBAP equations."""

from __future__ import annotations

import math
import re
import shutil
import socket
import time

import numpy as np
import pytest
from pythonosc.osc_message import OscMessage

from conftest import free_udp_port, start_oscdump
from kuatro.errors import ConfigError
from kuatro.registry import load_plugins
from kuatro.scene import SceneFrame
from kuatro.skeleton import N_JOINTS
from kuatro.sound import ControlEvent, NoteEvent
from kuatro.spatial.outputs import STAGE_TO_ADM
from kuatro.viewhost import ViewHost

QUAD = [(-3.0, 1.5, -3.0), (3.0, 1.5, -3.0), (-3.0, 1.5, 3.0), (3.0, 1.5, 3.0)]


class Receiver:
    """A loopback UDP socket; datagrams decoded with python-osc."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]

    def messages(self, timeout_s: float = 0.3) -> list[tuple[str, str, list]]:
        out = []
        self.sock.settimeout(timeout_s)
        while True:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                return out
            msg = OscMessage(data)
            out.append((msg.address, data.split(b",", 1)[1].split(b"\x00", 1)[0].decode(), list(msg.params)))
            self.sock.settimeout(0.05)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def receiver():
    r = Receiver()
    yield r
    r.close()


def spatial(argument: str):
    cls = load_plugins(entry_points=False).view("spatial")
    return cls(argument=argument)


def frame(t: float, people: dict[int, tuple[float, float, float]], lost: tuple[int, ...] = ()) -> SceneFrame:
    ids = sorted(people)
    positions = np.full((len(ids), N_JOINTS, 3), np.nan)
    for row, uid in enumerate(ids):
        positions[row, :, :] = people[uid]  # every joint at the SpineBase: only it matters here
    return SceneFrame(
        t=t,
        user_ids=np.array(ids, dtype=np.int64),
        positions=positions,
        confidence=np.ones((len(ids), N_JOINTS)),
        hands=np.zeros((len(ids), 2), dtype=np.int8),
        lost_users=lost,
    )


def dbap_by_hand(x: tuple[float, float, float], rolloff_db: float = 6.0, blur_m: float = 0.0) -> list[float]:
    """Lossius et al. (2009, rev. 2011), written out again: a = R / (20 log10 2),
    g_i = d_i^−a / sqrt(Σ d_j^−2a), d_i = sqrt(|x − x_i|² + r_s²)."""
    a = rolloff_db / (20 * math.log10(2))
    d = [math.sqrt(sum((p - q) ** 2 for p, q in zip(x, s)) + blur_m**2) for s in QUAD]
    raw = [di**-a for di in d]
    k = 1 / math.sqrt(sum(r * r for r in raw))
    return [k * r for r in raw]


def test_registered_as_a_view_of_scenes_and_sound():
    cls = load_plugins(entry_points=False).view("spatial")
    assert cls.accepts_sound and cls.accepts_scene


def test_stage_to_adm_is_a_proper_rotation():
    assert np.linalg.det(STAGE_TO_ADM) == pytest.approx(1.0)
    assert STAGE_TO_ADM @ STAGE_TO_ADM.T == pytest.approx(np.eye(3))
    # right stays right, front (−z) becomes ADM +y, up becomes ADM +z
    assert STAGE_TO_ADM @ np.array([1, 0, 0]) == pytest.approx([1, 0, 0])
    assert STAGE_TO_ADM @ np.array([0, 0, -1]) == pytest.approx([0, 1, 0])
    assert STAGE_TO_ADM @ np.array([0, 1, 0]) == pytest.approx([0, 0, 1])


def test_gains_of_a_person_follow_the_dbap_equations(receiver):
    view = spatial(f"speakers=quad,output=gains,target=127.0.0.1:{receiver.port}")
    assert view.layout.positions.tolist() == [list(p) for p in QUAD]
    with ViewHost([view], strict=True) as host:
        host.update(frame(0.0, {7: (1.0, 1.0, -1.0)}))
        host.update(frame(0.033, {7: (1.0, 1.0, -1.0)}))  # did not move: nothing sent
        host.update(frame(0.066, {7: (-2.0, 0.9, 0.5)}))
    got = receiver.messages()
    assert [(a, tags) for a, tags, _ in got] == [("/kuatro/gains", "iffff")] * 2
    assert [args[0] for _, _, args in got] == [1, 1]
    assert got[0][2][1:] == pytest.approx(dbap_by_hand((1.0, 1.0, -1.0)), abs=1e-6)
    assert got[1][2][1:] == pytest.approx(dbap_by_hand((-2.0, 0.9, 0.5)), abs=1e-6)


def test_adm_osc_objects_appear_move_and_go(receiver):
    view = spatial(f"speakers=ring8,target=127.0.0.1:{receiver.port}")  # output=adm-osc is the default
    with ViewHost([view], strict=True) as host:
        host.update(frame(0.0, {3: (2.0, 1.0, -3.0)}))
        host.update(frame(0.1, {3: (2.0, 1.0, -3.0), 5: (12.0, 0.9, 9.0)}))
        host.update(frame(0.2, {5: (12.0, 0.9, 9.0)}, lost=(3,)))
    got = receiver.messages()
    assert got == [
        ("/adm/obj/1/gain", "f", [1.0]),
        ("/adm/obj/1/mute", "i", [0]),
        ("/adm/obj/1/xyz", "fff", pytest.approx([0.4, 0.6, 0.2])),  # (x, −z, y) / 5
        ("/adm/obj/2/gain", "f", [1.0]),
        ("/adm/obj/2/mute", "i", [0]),
        ("/adm/obj/2/xyz", "fff", pytest.approx([1.0, -1.0, 0.18])),  # clipped to −1…1
        ("/adm/obj/1/gain", "f", [0.0]),
        ("/adm/obj/1/mute", "i", [1]),
        ("/adm/obj/2/gain", "f", [0.0]),
        ("/adm/obj/2/mute", "i", [1]),  # closing mutes every object
    ]
    assert view.dropped_sources == 0
    assert view.snapshot()["sources"] == []  # closed: every object went


def test_a_snapshot_for_the_monitor(receiver):
    view = spatial(f"speakers=quad,output=gains,target=127.0.0.1:{receiver.port}")
    with ViewHost([view], strict=True) as host:
        host.update(frame(0.0, {3: (0.0, 1.5, 0.0)}))
        host.play(NoteEvent(t=0.0, pitch=60, velocity=90, duration_s=1.0, position=(-3.0, 1.5, -3.0), source="I/x/y"))
        snap = view.snapshot()
    assert [s["name"] for s in snap["speakers"]] == ["FL", "FR", "RL", "RR"]
    assert snap["sources"] == [
        {"object": 1, "kind": "person", "person": 3, "position": [0.0, 1.5, 0.0], "gains": pytest.approx([0.5] * 4)},
        {
            "object": 2,
            "kind": "note",
            "source": "I/x/y",
            "position": [-3.0, 1.5, -3.0],
            "gains": pytest.approx([1, 0, 0, 0]),
        },
    ]


def test_a_person_hidden_for_a_moment_keeps_their_object(receiver):
    view = spatial(f"speakers=quad,target=127.0.0.1:{receiver.port}")
    with ViewHost([view], strict=True) as host:
        host.update(frame(0.0, {4: (1.0, 1.0, 1.0)}))
        host.update(frame(0.5, {}))  # no sensor sees her, the core still holds her id
        host.update(frame(1.0, {4: (1.5, 1.0, 1.0), 6: (0.0, 1.0, 0.0)}))
        assert [a for a, _, _ in receiver.messages()] == [
            "/adm/obj/1/gain",
            "/adm/obj/1/mute",
            "/adm/obj/1/xyz",
            "/adm/obj/2/gain",
            "/adm/obj/2/mute",
            "/adm/obj/2/xyz",
            "/adm/obj/1/xyz",  # she is back, moved
        ]
        host.update(frame(7.0, {6: (0.0, 1.0, 0.1)}))  # person 4 unseen for 6 s: gone
        assert [a for a, _, _ in receiver.messages()] == ["/adm/obj/1/gain", "/adm/obj/1/mute", "/adm/obj/2/xyz"]


def check_adm_osc_rules(messages: list[tuple[str, str, list]]) -> dict[int, list[tuple[str, list]]]:
    """ADM-OSC v1.0 as SPEC §6 uses it: /adm/obj/{n}/xyz fff in −1…1, gain f, mute i in {0, 1},
    n ≥ 1. Returns the messages per object."""
    per_object: dict[int, list[tuple[str, list]]] = {}
    for address, tags, args in messages:
        parts = address.split("/")
        assert parts[:3] == ["", "adm", "obj"] and len(parts) == 5, address
        n = int(parts[3])
        assert n >= 1
        kind = parts[4]
        assert (kind, tags) in {("xyz", "fff"), ("gain", "f"), ("mute", "i")}, (address, tags)
        if kind == "xyz":
            assert all(-1.0 <= v <= 1.0 for v in args)
        if kind == "mute":
            assert args[0] in (0, 1)
        if kind == "gain":
            assert 0.0 <= args[0] <= 1.0
        per_object.setdefault(n, []).append((kind, args))
    return per_object


def test_at_most_fifty_messages_per_second_per_object(receiver):
    view = spatial(f"speakers=quad,target=127.0.0.1:{receiver.port}")
    sent_by = []  # (frame time, datagrams sent so far): one object only, so all are its
    with ViewHost([view], strict=True) as host:
        for i in range(240):  # 2 s at 120 frames per second, moving all the time
            t = i / 120
            host.update(frame(t, {1: (math.sin(t), 1.0, math.cos(t))}))
            sent_by.append((t, view._sender.sent))
    per_object = check_adm_osc_rules(receiver.messages())
    assert list(per_object) == [1]
    moves = [m for m in per_object[1] if m[0] == "xyz"]
    assert 60 <= len(moves) <= 100  # at most ~50 per second, not 120
    assert len(per_object[1]) == sent_by[-1][1] + 2  # and the gain and mute of closing
    counts = np.diff([0] + [n for _, n in sent_by])
    times = np.array([t for t, _ in sent_by])
    assert max(counts[(times >= t0) & (times < t0 + 1.0)].sum() for t0 in times) <= 50


def test_a_note_is_a_source_at_its_gesture_while_it_sounds(receiver):
    view = spatial(f"speakers=quad,target=127.0.0.1:{receiver.port},sources=notes,note_hold_s=0.5")
    note = NoteEvent(
        t=1.0, pitch=60, velocity=90, duration_s=1.0, position=(-2.5, 1.8, 0.5), source="I/left-hand-rises/answer"
    )
    with ViewHost([view], strict=True) as host:
        host.update(frame(1.0, {1: (0.0, 1.0, 0.0)}))  # people are not sources here
        host.play(ControlEvent(t=1.0, value=42))
        host.play(note)
        host.play(NoteEvent(t=1.5, pitch=62, velocity=90, duration_s=0.5, position=note.position, source=note.source))
        host.tick(2.4)  # the phrase still holds (its last note ends at 2.0, held 0.5 s)
        assert len(receiver.messages()) == 3
        host.tick(2.6)
    got = receiver.messages()
    assert got == [("/adm/obj/1/gain", "f", [0.0]), ("/adm/obj/1/mute", "i", [1])]


def test_iem_directions_are_degrees_positive_to_the_left(receiver):
    view = spatial(f"speakers=quad,output=iem,target=127.0.0.1:{receiver.port}")  # listener: centroid (0, 1.5, 0)
    with ViewHost([view], strict=True) as host:
        host.update(frame(0.0, {1: (-2.0, 1.5, 0.0), 2: (0.0, 3.5, -2.0)}))
    got = receiver.messages()
    assert got == [
        ("/MultiEncoder/mute0", "f", [0.0]),
        ("/MultiEncoder/azimuth0", "f", pytest.approx([90.0])),
        ("/MultiEncoder/elevation0", "f", pytest.approx([0.0])),
        ("/MultiEncoder/mute1", "f", [0.0]),
        ("/MultiEncoder/azimuth1", "f", pytest.approx([0.0])),
        ("/MultiEncoder/elevation1", "f", pytest.approx([45.0])),
        ("/MultiEncoder/mute0", "f", [1.0]),
        ("/MultiEncoder/mute1", "f", [1.0]),  # closing
    ]


def test_iem_stereo_encoder_follows_the_first_object(receiver):
    view = spatial(f"speakers=quad,output=iem,encoder=stereo,target=127.0.0.1:{receiver.port}")
    with ViewHost([view], strict=True) as host:
        host.update(frame(0.0, {1: (1.0, 1.5, -1.0), 2: (-1.0, 1.5, 0.0)}))
    assert receiver.messages() == [
        ("/StereoEncoder/azimuth", "f", pytest.approx([-45.0])),
        ("/StereoEncoder/elevation", "f", pytest.approx([0.0])),
    ]


def test_vbap_gains_with_a_listener(receiver):
    view = spatial(f"speakers=stereo,law=vbap,listener=0:1.5:0,output=gains,target=127.0.0.1:{receiver.port}")
    with ViewHost([view], strict=True) as host:
        host.update(frame(0.0, {1: (0.0, 1.5, -3.0)}))
    assert receiver.messages() == [("/kuatro/gains", "iff", pytest.approx([1, math.sqrt(0.5), math.sqrt(0.5)]))]


@pytest.mark.parametrize(
    ("argument", "message"),
    [
        ("law=dpab", r"views.spatial: law: expected one of dbap, vbap"),
        ("output=adm", r"output: expected one of adm-osc, iem, gains"),
        ("speakers=quadd", r"not a preset"),
        ("listener=1:2", r"listener: expected three numbers"),
        ("rolloff_db=-3", r"rolloff_db: expected a positive number"),
        ("target=nowhere", r"expected HOST:PORT"),
        ("speakers=stereo,law=vbap", r"listener"),
        ("speaker=quad", r"unknown option 'speaker' \(did you mean 'speakers'\?\)"),
    ],
)
def test_bad_options_are_one_clear_error(argument, message):
    with pytest.raises(ConfigError, match=message):
        spatial(argument)


@pytest.mark.skipif(not shutil.which("oscdump"), reason="liblo-tools (oscdump) not installed")
def test_oscdump_receives_adm_osc(tmp_path):
    port = free_udp_port()
    dumped = tmp_path / "oscdump.txt"
    dump = start_oscdump(port, dumped)
    try:
        view = spatial(f"speakers=quad,target=127.0.0.1:{port}")
        with ViewHost([view], strict=True) as host:
            host.update(frame(0.0, {1: (2.0, 1.0, -3.0)}))
            host.update(frame(0.1, {}, lost=(1,)))
        time.sleep(0.3)
    finally:
        dump.terminate()
        dump.wait(timeout=5)
    # oscdump stamps each line with its arrival time (NTP seconds.fraction, in hex).
    out = [re.sub(r"^[0-9a-f]{8}\.[0-9a-f]{8} ", "", line) for line in dumped.read_text().splitlines()]
    assert out == [
        "/adm/obj/1/gain f 1.000000",
        "/adm/obj/1/mute i 0",
        "/adm/obj/1/xyz fff 0.400000 0.600000 0.200000",
        "/adm/obj/1/gain f 0.000000",
        "/adm/obj/1/mute i 1",
    ]


def test_options_from_an_installation_file_block(receiver):
    cls = load_plugins(entry_points=False).view("spatial")
    view = cls(
        options={
            "speakers": "stereo",
            "law": "vbap",
            "listener": [0, 1.5, 0],
            "output": "gains",
            "target": f"127.0.0.1:{receiver.port}",
            "sources": "people",
        }
    )
    assert view.listener.tolist() == [0, 1.5, 0]
    with ViewHost([view], strict=True) as host:
        host.play(NoteEvent(t=0.0, pitch=60, velocity=90, duration_s=1.0, position=(-3.0, 1.5, -3.0)))  # not a source
        host.update(frame(0.0, {2: (3.0, 1.5, -3.0)}))
    assert receiver.messages() == [("/kuatro/gains", "iff", pytest.approx([1, 0.0, 1.0]))]
