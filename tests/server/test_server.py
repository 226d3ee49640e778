"""The fusion server over real UDP sockets on loopback."""

from __future__ import annotations

import functools
import shutil
import socket
import subprocess
import sys
import time

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from bodies import body_at, joints
from conftest import LIBLO_JOINTS, free_udp_port, oscsend, start_oscdump, wait_until_listening
from kuatro.fusion.core import FusionCore
from kuatro.server.server import FusionServer
from kuatro.viewhost import ViewHost
from kuatro.wire.osc import decode_packet, encode_bundle, encode_message


class Client:
    def __init__(self, server: FusionServer) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to = server.address

    def send(self, address: str, args: tuple | list) -> None:
        self.sock.sendto(encode_message(address, list(args)), self.to)

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.to)


def pump(server: FusionServer, wait: float = 0.02) -> None:
    time.sleep(wait)
    server.drain()
    server.step()


@pytest.fixture
def server():
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0))
    yield srv
    srv.close()


def _send_frame(client: Client, cid: str = "k1", x: float = 0.0, stamp: float | None = None) -> None:
    address, args = joints(cid, 0, body_at(x, 2.0))
    client.raw(
        encode_bundle(
            stamp, [encode_message(address, list(args)), encode_message("/handState", [cid, 0, "left", "open"])]
        )
    )


def test_views_register_and_receive_the_scene(server, udp_peer):
    client = Client(server)
    client.send("/registerView", ("127.0.0.1", udp_peer.address[1]))
    client.send("/registerDevice", ("k1", "test"))
    _send_frame(client, stamp=time.time())
    pump(server)
    got = udp_peer.messages(timeout=0.5)
    addresses = [m.address for m in got]
    assert addresses[:2] == ["/newUser", "/jointCoordinates"]
    assert got[1].args[0] == 0 and len(got[1].args) == 1 + 25 * 5
    assert ("/handState", (0, "left", "open")) in [(m.address, m.args) for m in got]
    client.send("/unregisterView", ("127.0.0.1", udp_peer.address[1]))
    _send_frame(client)
    pump(server)
    assert udp_peer.messages(timeout=0.1) == []


@pytest.mark.parametrize("bundled", [False, True])
def test_views_get_bare_messages_or_with_view_bundles_one_bundle_a_step(bundled, udp_peer):
    """SPEC §2's bare messages by default (receivers that cannot unpack bundles still work);
    ``view_bundles`` packs a step's messages into one bundle, the same messages inside."""
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), view_bundles=bundled)
    try:
        client = Client(srv)
        client.send("/registerView", ("127.0.0.1", udp_peer.address[1]))
        client.send("/registerDevice", ("k1", "test"))
        _send_frame(client, stamp=time.time())
        pump(srv)
        datagrams = []
        udp_peer.sock.settimeout(0.5)
        while True:
            try:
                datagrams.append(udp_peer.sock.recv(65536))
            except (TimeoutError, BlockingIOError):
                break
    finally:
        srv.close()
    assert [d.startswith(b"#bundle\x00") for d in datagrams] == ([True] if bundled else [False] * len(datagrams))
    messages = [m.address for d in datagrams for m in decode_packet(d)]
    assert messages[:2] == ["/newUser", "/jointCoordinates"] and "/handState" in messages


def test_an_unreachable_view_does_not_delay_the_others(server, udp_peer):
    dead = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dead.bind(("127.0.0.1", 0))
    dead_port = dead.getsockname()[1]
    dead.close()  # nobody listens there: the kernel answers ICMP port unreachable
    server.add_view(("127.0.0.1", dead_port))
    server.add_view(udp_peer.address)
    client = Client(server)
    client.send("/registerDevice", ("k1", "test"))
    for i in range(20):
        _send_frame(client, x=i * 0.01)
        pump(server, 0.005)
    joints_seen = [m for m in udp_peer.messages(timeout=0.5) if m.address == "/jointCoordinates"]
    assert len(joints_seen) == 20


hostile = st.one_of(
    st.binary(max_size=300),
    st.builds(
        lambda a, args: encode_message(a, args),
        st.sampled_from(["/jointCoordinates", "/handState", "/newUser", "/registerView", "/x"]),
        st.lists(st.one_of(st.integers(-5, 100), st.floats(), st.text(max_size=8)), max_size=12),
    ),
    st.builds(
        lambda n: encode_message("/jointCoordinates", ["k1", 0, "Head", n, 0.0, 1.0, 1.0]),
        st.sampled_from([float("nan"), float("inf")]),
    ),
    st.builds(
        lambda cut: encode_message("/jointCoordinates", ["k1", 0, "Head", 0.0, 0.0, 1.0, 1.0])[:cut], st.integers(1, 40)
    ),
    st.builds(
        lambda cid: encode_message("/jointCoordinates", [cid, 0, "Head", 0.0, 0.0, 1.0, 1.0]),
        st.text(min_size=1, max_size=5),
    ),
    st.just(b"#bundle\x00" + b"\xff" * 8 + b"\x00\x00\x00\x40"),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(hostile, min_size=1, max_size=8))
def test_hostile_input_never_stops_the_server_and_the_next_frame_is_relayed(server, udp_peer, packets):
    server.add_view(udp_peer.address)
    client = Client(server)
    client.send("/registerDevice", ("k1", "test"))
    for data in packets:
        client.raw(data)
    pump(server, 0.002)
    udp_peer.messages()
    _send_frame(client, x=0.123)
    pump(server, 0.005)
    frames = [m for m in udp_peer.messages(timeout=0.5) if m.address == "/jointCoordinates"]
    assert frames, "the valid frame after hostile input did not reach the view"
    assert frames[-1].args[2] == pytest.approx(0.123, abs=1e-5)


def test_huge_packets_are_refused_and_counted(server):
    client = Client(server)
    client.raw(b"/x\x00\x00,b\x00\x00" + (60000).to_bytes(4, "big") + b"\x00" * 60000)
    pump(server)
    assert sum(server.core.stats.bad.values()) == 1


@pytest.mark.skipif(
    not (shutil.which("oscsend") and shutil.which("oscdump")), reason="liblo-tools (oscsend, oscdump) not installed"
)
def test_liblo_peers_talk_to_the_kuatro_server_command(tmp_path):
    """A third-party OSC implementation as client and as view, against `kuatro server`."""
    server_port, view_port = free_udp_port(), free_udp_port()
    dumped = tmp_path / "oscdump.txt"
    dump = start_oscdump(view_port, dumped)
    srv = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "kuatro",
            "server",
            "--listen",
            f"127.0.0.1:{server_port}",
            "--view",
            f"127.0.0.1:{view_port}",
            "--duration",
            "6",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until_listening(srv)
        send = functools.partial(oscsend, server_port)
        send("/registerDevice", "ss", "k1", "kinect2")
        send(*LIBLO_JOINTS)
        send("/handState", "siss", "k1", "0", "right", "lasso")
        send("/jointCoordinates", "sisffff", "ghost", "0", "Head", "0", "0", "0", "1")
        time.sleep(0.5)
    finally:
        srv.terminate()
        srv.wait(5)
        dump.terminate()
        dump.wait(timeout=5)
    out = dumped.read_text()
    assert "/newUser ifff 0 0.100000 0.900000 2.000000" in out
    assert (
        '/jointCoordinates isffffsffff 0 "SpineBase" 0.100000 0.900000 2.000000 1.000000 '
        '"Head" 0.100000 1.600000 2.000000 0.500000' in out
    )
    assert '/handState iss 0 "right" "lasso"' in out
    assert srv.returncode == 0


def test_same_host_registration_refuses_reflection_to_a_third_party(udp_peer):
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), view_registration="same-host")
    try:
        client = Client(srv)
        client.send("/registerView", ("10.9.8.7", 9000))  # not the sender: refused, counted
        client.send("/registerView", ("127.0.0.1", udp_peer.address[1]))
        pump(srv)
        assert list(srv.views) == [("127.0.0.1", udp_peer.address[1])]
        assert srv.core.stats.bad["view-registration-refused"] == 1
    finally:
        srv.close()


def test_senders_outside_the_allowed_networks_are_dropped():
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), allowed_networks=["10.0.0.0/8"])
    try:
        client = Client(srv)
        client.send("/registerDevice", ("k1", "test"))
        pump(srv)
        assert srv.core.clients == {} and srv.core.stats.bad["not-allowed"] == 1
    finally:
        srv.close()


def test_a_failing_view_plugin_is_disabled_and_the_others_go_on(caplog):
    from kuatro.view import View

    class Broken(View):
        name = "broken"

        def _update(self, frame):
            raise RuntimeError("boom")

    class Counting(View):
        name = "counting"
        frames = 0

        def _update(self, frame):
            Counting.frames += 1

    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), host=ViewHost([Broken(), Counting()]))
    try:
        for _ in range(3):
            srv.step()
    finally:
        srv.close()
    assert Counting.frames == 3
    assert [v.name for v in srv.host.active] == ["counting"]
    assert "view broken failed in update" in caplog.text


def test_in_tests_a_failing_view_fails_loudly():
    from kuatro.view import View

    class Broken(View):
        name = "broken"

        def _update(self, frame):
            raise RuntimeError("boom")

    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), host=ViewHost([Broken()], strict=True))
    try:
        with pytest.raises(RuntimeError, match="boom"):
            srv.step()
    finally:
        srv.close()


class _StepLog(FusionServer):
    """Notes, at each step, how many skeletons the core took in since the previous step and how
    many of them before the step was due."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.log: list[tuple[int, int]] = []  # (taken in before the step was due, taken in since the last step)
        self._at_last = 0

    def step(self):
        early = self._early
        frame = super().step()
        self.log.append((early, self.core.stats.frames_in - self._at_last))
        self._at_last = self.core.stats.frames_in
        return frame


def _serving(srv: FusionServer):
    import threading

    thread = threading.Thread(target=srv.serve, daemon=True)
    thread.start()
    return thread


def test_frames_that_come_while_the_server_waits_for_the_instant_are_taken_in_at_once():
    """Two 30 fps sensors a little apart: the first one's frame goes to the core while the
    server waits for the second, the step follows the second with both, and every frame is
    taken in, none skipped. (The coalescing window is widened to 20 ms so that the test does
    not hang on this shared machine's scheduling.)"""
    srv = _StepLog(FusionCore(), ("127.0.0.1", 0))
    srv.trigger.coalesce_s = 0.02
    a, b = Client(srv), Client(srv)
    thread = _serving(srv)
    try:
        a.send("/registerDevice", ("k1", "test"))
        b.send("/registerDevice", ("k2", "test"))
        time.sleep(0.05)
        frames = {}
        for cid in ("k1", "k2"):
            address, args = joints(cid, 0, body_at(0.0, 2.0))
            frames[cid] = encode_message(address, list(args))
        start = time.perf_counter()
        for k in range(45):
            a.raw(encode_bundle(time.time(), [frames["k1"]]))
            time.sleep(0.003)
            b.raw(encode_bundle(time.time(), [frames["k2"]]))
            time.sleep(max(0.0, start + (k + 1) / 30 - time.perf_counter()))
        time.sleep(0.05)
    finally:
        srv.stop()
        thread.join(2.0)
        srv.close()
    assert srv.core.stats.frames_in == 90 and srv.core.stats.messages - 2 == 90 and not srv.core.stats.bad
    data = [entry for entry in srv.log[5:] if entry[1]]
    assert sum(entry == (1, 2) for entry in data) >= 0.8 * len(data), srv.log  # k1 early, k2 then the step


def test_a_fast_sender_keeps_the_batch_and_only_its_newest_frames_are_taken_in():
    srv = _StepLog(FusionCore(), ("127.0.0.1", 0))
    a = Client(srv)
    thread = _serving(srv)
    try:
        a.send("/registerDevice", ("k1", "test"))
        time.sleep(0.05)
        address, args = joints("k1", 0, body_at(0.0, 2.0))
        message = encode_message(address, list(args))
        for k in range(400):  # 2 kHz: far beyond any sensor
            a.raw(encode_bundle(time.time(), [message]))
            if k % 4 == 3:
                time.sleep(0.001)
        sent_at = srv.clock.now()
        deadline = time.monotonic() + 5.0  # a loaded machine may take a while to read them all
        while srv.core.stats.messages < 401 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        srv.stop()
        thread.join(2.0)
        srv.close()
    stats = srv.core.stats
    assert stats.messages == 401 and not stats.bad
    assert stats.frames_in < 300  # superseded frames counted, not fused
    assert not srv.trigger.frames_at_most(240.0, sent_at)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    plan=st.lists(
        st.tuples(
            st.sampled_from(["k1", "k2", "ghost"]),  # ghost never registered
            st.integers(0, 2),  # user
            st.sampled_from(["skeleton", "skeleton", "hand", "lost", "bad"]),
            st.booleans(),  # in a bundle with a hand state
            st.booleans(),  # captured earlier than it comes (late)
        ),
        min_size=1,
        max_size=30,
    )
)
# A frame with less network delay lowers the clock offset between two frames of one track: the
# later-captured frame must still win (compared on the client's clock, not the server's).
@example(
    plan=[
        ("k1", 1, "skeleton", False, True),
        ("k1", 1, "skeleton", False, True),
        ("k1", 0, "skeleton", False, False),
        ("k1", 1, "skeleton", False, True),
    ]
)
def test_the_cheap_path_leaves_the_core_as_the_ordinary_one_does(plan):
    """The cheap path (kept skeletons checked in a batch, of each track only the newest handed
    to the core) leaves the same tracks, hand states and counts of bad input as the ordinary
    decoder handing every message to the core one by one."""
    import numpy as np

    servers = [FusionServer(FusionCore(), ("127.0.0.1", 0)) for _ in range(2)]
    try:
        for srv, fast in zip(servers, (True, False)):
            for cid in ("k1", "k2"):
                srv._input.add(encode_message("/registerDevice", [cid, "test"]), 0.5, "127.0.0.1:9")
            for k, (cid, user, kind, bundled, late) in enumerate(plan):
                x = 0.1 * k
                if kind == "skeleton":
                    address, args = joints(cid, user, body_at(x, 2.0))
                    m = encode_message(address, list(args))
                elif kind == "hand":
                    m = encode_message("/handState", [cid, user, "left", "open" if k % 2 else "closed"])
                elif kind == "lost":
                    m = encode_message("/lostUser", [cid, user])
                else:
                    address, args = joints(cid, user, body_at(x, 2.0))
                    args = list(args)
                    args[4] = float("nan")
                    m = encode_message(address, args)
                stamp = 1.0 + (k - 3 * late) / 100
                data = (
                    encode_bundle(stamp, [m, encode_message("/handState", [cid, user, "right", "lasso"])])
                    if bundled
                    else encode_bundle(stamp, [m])
                )
                srv._input.add(data, 1.0 + k / 100, "127.0.0.1:9", skeletons=fast)
            srv._take_input()
        fast, ordinary = (s.core for s in servers)
        assert dict(fast.stats.bad) == dict(ordinary.stats.bad)
        assert fast.stats.messages == ordinary.stats.messages
        assert sorted(fast.tracks) == sorted(ordinary.tracks)
        for key in ordinary.tracks:
            a, b = fast.tracks[key], ordinary.tracks[key]
            np.testing.assert_array_equal(a.positions, b.positions)
            np.testing.assert_array_equal(a.hands, b.hands)
            # (Capture times on the server clock may differ by the clock offset, which the
            # superseded frames that the cheap path skips would have nudged.)
    finally:
        for srv in servers:
            srv.close()
