"""SPEC.md §9 on real sockets on loopback: the installation key, client ids that belong to their
address, bounded bodies, room made by idle registrations, unreachable views dropped, output that
follows the sensors, IPv4-mapped senders, greetings for re-registering views, ids across restarts.

Spoofing uses a raw socket that forges a 127.0.0.x source address (root only; skipped with the
reason otherwise). Every datagram goes to loopback."""

from __future__ import annotations

import functools
import logging
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bodies import body_at, joints
from conftest import LIBLO_JOINTS, UdpPeer, free_udp_port, oscsend, start_oscdump, wait_until_listening
from kuatro.clock import VirtualClock
from kuatro.fusion.core import MAX_CLIENTS, FusionCore
from kuatro.server.server import MAX_VIEWS, FusionServer
from kuatro.server.trust import IdBlocks
from kuatro.wire.osc import encode_bundle, encode_message
from kuatro.wire.peers import host_of

KEY = "open-sesame"


def spoof(source: str, dest: tuple[str, int], payload: bytes, sport: int = 40000) -> None:
    """Send one UDP datagram to ``dest`` with a forged IPv4 ``source`` (a raw socket)."""
    try:
        raw = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW)
    except PermissionError as e:
        pytest.skip(f"raw sockets are not permitted here ({e.strerror}): the spoofing cases need root")
    try:
        udp = struct.pack("!HHHH", sport, dest[1], 8 + len(payload), 0) + payload  # checksum 0: none (IPv4)
        total = 20 + len(udp)
        ip = struct.pack(
            "!BBHHHBBH4s4s",
            0x45,
            0,
            total,
            0,
            0,
            64,
            socket.IPPROTO_UDP,
            0,
            socket.inet_aton(source),
            socket.inet_aton(dest[0]),
        )
        raw.sendto(ip + udp, (dest[0], 0))
    finally:
        raw.close()


class Sender:
    def __init__(self, server: FusionServer, host: str = "127.0.0.1") -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.to = ("127.0.0.1", server.address[1])

    def send(self, address: str, args: list | tuple) -> None:
        self.sock.sendto(encode_message(address, list(args)), self.to)

    def frame(self, cid: str = "k1", user: int = 0, x: float = 0.0) -> None:
        address, args = joints(cid, user, body_at(x, 2.0))
        self.sock.sendto(encode_bundle(None, [encode_message(address, list(args))]), self.to)


def pump(server: FusionServer, wait: float = 0.03) -> None:
    time.sleep(wait)
    server.drain()
    server.step()


@pytest.fixture
def make_server():
    made: list[FusionServer] = []

    def make(**kwargs) -> FusionServer:
        listen = kwargs.pop("listen", ("127.0.0.1", 0))
        srv = FusionServer(kwargs.pop("core", None) or FusionCore(), listen, **kwargs)
        made.append(srv)
        return srv

    yield make
    for srv in made:
        srv.close()


@pytest.fixture
def peer():
    p = UdpPeer()
    yield p
    p.close()


# ------------------------------------------------------------------------------ the key


def test_with_a_key_only_keyed_registrations_and_their_hosts_count(make_server, peer):
    srv = make_server(key=KEY)
    good = Sender(srv)
    good.send("/registerDevice", ["k1", "kinect2"])  # no key: refused
    good.frame()
    pump(srv)
    assert srv.core.clients == {} and srv.core.stats.bad["bad-key"] == 1
    assert srv.core.stats.bad["unregistered-client"] + srv.core.stats.bad["untrusted-sender"] == 1
    good.send("/registerDevice", ["k1", "kinect2", "wrong"])
    good.send("/registerDevice", ["k1", "kinect2", KEY])
    good.send("/registerView", ["127.0.0.1", peer.address[1], KEY])
    pump(srv)
    good.frame()
    pump(srv)
    assert set(srv.core.clients) == {"k1"} and srv.core.stats.bad["bad-key"] == 2
    assert [m.address for m in peer.messages(0.2)][:2] == ["/newUser", "/jointCoordinates"]


def test_a_forged_source_cannot_register_a_view_or_send_data_without_the_key(make_server, peer):
    srv = make_server(key=KEY)
    real = Sender(srv)
    real.send("/registerDevice", ["k1", "kinect2", KEY])
    pump(srv)
    victim = UdpPeer()
    try:
        spoof(
            "127.0.0.9",
            ("127.0.0.1", srv.address[1]),
            encode_message("/registerView", ["127.0.0.1", victim.address[1]]),
        )
        address, args = joints("k1", 3, body_at(1.0, 2.0))
        spoof("127.0.0.9", ("127.0.0.1", srv.address[1]), encode_message(address, list(args)))
        pump(srv)
        real.frame()
        pump(srv)
        assert victim.messages(0.2) == []  # no reflection
        assert srv.core.stats.bad["bad-key"] == 1 and srv.core.stats.bad["untrusted-sender"] == 1
        assert list(srv.core.tracks) == [("k1", 0)]  # no ghost
    finally:
        victim.close()


# ------------------------------------------------------------------ ids and their owners


def test_data_for_a_client_from_another_address_is_bad_input_and_makes_no_ghost(make_server):
    srv = make_server()
    real = Sender(srv)
    real.send("/registerDevice", ["k1", "kinect2"])
    pump(srv)
    for user in (1, 2, 3):
        address, args = joints("k1", user, body_at(user, 2.0))
        spoof("127.0.0.9", ("127.0.0.1", srv.address[1]), encode_message(address, list(args)))
    spoof("127.0.0.9", ("127.0.0.1", srv.address[1]), encode_message("/registerDevice", ["k1", "kinect2"]))
    pump(srv)
    real.frame()
    pump(srv)
    assert srv.core.stats.bad["wrong-sender"] == 3 and srv.core.stats.bad["client-id-taken"] == 1
    assert list(srv.core.tracks) == [("k1", 0)] and len(srv.core.identity.persons) == 1


def test_a_restarted_client_on_a_new_port_keeps_its_id(make_server):
    srv = make_server()
    first = Sender(srv)
    first.send("/registerDevice", ["k1", "kinect2"])
    first.frame()
    pump(srv)
    again = Sender(srv)  # same host, new port: the same client
    again.send("/registerDevice", ["k1", "kinect2"])
    again.frame(x=0.01)
    pump(srv)
    assert srv.core.stats.bad == {} and srv.core.clients["k1"].frames == 2


def test_a_long_client_id_is_refused_and_not_logged_whole(make_server, caplog):
    srv = make_server()
    long_id = "x" * 65_000
    with caplog.at_level(logging.WARNING, logger="kuatro.fusion.core"):
        Sender(srv).send("/registerDevice", [long_id, "kinect2"])
        pump(srv)
    assert srv.core.clients == {} and srv.core.stats.bad["long-client-id"] == 1
    assert "65000 characters" in caplog.text and len(caplog.text) < 1000
    Sender(srv).send("/registerDevice", ["y" * 64, "kinect2"])
    pump(srv)
    assert set(srv.core.clients) == {"y" * 64}


def test_a_sensor_reports_at_most_six_bodies_unless_its_type_says_otherwise(make_server):
    srv = make_server(core=FusionCore(max_bodies={"crowd": 10}))
    s = Sender(srv)
    s.send("/registerDevice", ["k1", "kinect2"])
    s.send("/registerDevice", ["c1", "crowd"])
    pump(srv)
    for user in range(12):
        s.frame("k1", user, x=user * 0.8)
        s.frame("c1", user, x=user * 0.8)
    pump(srv)
    per_client = {cid: sum(1 for k in srv.core.tracks if k[0] == cid) for cid in ("k1", "c1")}
    assert per_client == {"k1": 6, "c1": 10}
    assert srv.core.stats.bad["too-many-bodies"] == 6 + 2


# ------------------------------------------------------------------ room when full


def test_idle_fake_clients_make_room_for_a_real_one(make_server):
    clock = VirtualClock(1000.0)
    srv = make_server(clock=clock)
    fake = Sender(srv)
    for k in range(MAX_CLIENTS):
        fake.send("/registerDevice", [f"fake{k}", "kinect2"])
        if k % 16 == 15:
            pump(srv, 0.05)
    pump(srv)
    real = Sender(srv)
    real.send("/registerDevice", ["k1", "kinect2"])
    pump(srv)
    assert "k1" not in srv.core.clients and srv.core.stats.bad["too-many-clients"] == 1  # all busy: refused
    clock.advance(31.0)  # the fakes sent no data for 30 s
    real.send("/registerDevice", ["k1", "kinect2"])
    real.frame()
    pump(srv)
    assert "k1" in srv.core.clients and len(srv.core.clients) == MAX_CLIENTS
    assert srv.core.clients["k1"].frames == 1


def test_idle_fake_views_make_room_for_a_real_one(make_server, peer):
    clock = VirtualClock(1000.0)
    srv = make_server(clock=clock)
    fake = Sender(srv)
    sinks = [UdpPeer() for _ in range(MAX_VIEWS)]
    try:
        for k, sink in enumerate(sinks):
            fake.send("/registerView", ["127.0.0.1", sink.address[1]])
            if k % 16 == 15:
                pump(srv, 0.05)
        pump(srv)
        assert len(srv.views) == MAX_VIEWS
        Sender(srv).send("/registerView", ["127.0.0.1", peer.address[1]])
        pump(srv)
        assert ("127.0.0.1", peer.address[1]) not in srv.views
        clock.advance(31.0)
        Sender(srv).send("/registerView", ["127.0.0.1", peer.address[1]])
        pump(srv)
        assert ("127.0.0.1", peer.address[1]) in srv.views and len(srv.views) == MAX_VIEWS
    finally:
        for sink in sinks:
            sink.close()


def test_a_view_the_network_reports_unreachable_is_dropped(make_server, peer):
    srv = make_server()
    gone = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gone.bind(("127.0.0.1", 0))
    gone_port = gone.getsockname()[1]
    gone.close()  # nobody listens there: the kernel answers ICMP port unreachable
    s = Sender(srv)
    s.send("/registerView", ["127.0.0.1", gone_port])
    s.send("/registerView", ["127.0.0.1", peer.address[1]])
    s.send("/registerDevice", ["k1", "kinect2"])
    for k in range(5):
        s.frame(x=k * 0.01)
        pump(srv)
    assert ("127.0.0.1", gone_port) not in srv.views and ("127.0.0.1", peer.address[1]) in srv.views
    assert srv.core.stats.bad["view-unreachable"] == 1
    assert any(m.address == "/jointCoordinates" for m in peer.messages(0.2))


# ------------------------------------------------------------------ output follows frames


def test_junk_datagrams_never_make_the_server_step_or_send_more(make_server, peer):
    srv = make_server()
    s = Sender(srv)
    s.send("/registerView", ["127.0.0.1", peer.address[1]])
    s.send("/registerDevice", ["k1", "kinect2"])
    s.frame()
    pump(srv)
    peer.messages(0.1)
    junk = Sender(srv)
    for k in range(300):
        junk.sock.sendto(b"\x00garbage" * (k % 7 + 1), junk.to)
        junk.send("/jointCoordinates", ["nobody", 0, "Head", 0.0, 0.0, 0.0, 1.0])
        junk.send("/registerView", ["127.0.0.1", 0])
    time.sleep(0.1)
    srv.drain()
    assert not srv.trigger.has_data  # nothing real arrived: no data step is due
    s.frame(x=0.01)
    time.sleep(0.05)
    srv.drain()
    assert srv.trigger.has_data


def test_a_server_on_ipv6_any_takes_ipv4_clients_in_an_ipv4_allow_list(make_server):
    try:
        srv = make_server(listen=("::", 0), allowed_networks=["127.0.0.0/8"])
    except Exception as e:  # pragma: no cover - a host without IPv6
        pytest.skip(f"no IPv6 here: {e}")
    s = Sender(srv)
    s.send("/registerDevice", ["k1", "kinect2"])
    s.frame()
    pump(srv)
    assert srv.core.stats.bad == {} and srv.core.clients["k1"].sender.startswith("127.0.0.1:")
    assert host_of("::ffff:127.0.0.1:5000") == "127.0.0.1"


def test_beyond_loopback_without_a_key_warns_and_registers_only_the_senders_own_address(make_server, peer, caplog):
    with caplog.at_level(logging.WARNING, logger="kuatro.server.server"):
        srv = make_server(listen=("0.0.0.0", 0))
    assert "beyond loopback with no installation key" in caplog.text
    s = Sender(srv)
    s.send("/registerView", ["10.9.8.7", 9000])  # a third party: refused
    s.send("/registerView", ["127.0.0.1", peer.address[1]])
    pump(srv)
    assert list(srv.views) == [("127.0.0.1", peer.address[1])]
    assert srv.core.stats.bad["view-registration-refused"] == 1


def test_a_re_registering_view_hears_new_user_for_everyone_present(make_server, peer):
    srv = make_server()
    s = Sender(srv)
    s.send("/registerDevice", ["k1", "kinect2"])
    s.frame("k1", 0, x=0.0)
    s.frame("k1", 1, x=1.5)
    pump(srv)
    pump(srv)
    assert len(srv.core.identity.persons) == 2
    Sender(srv).send("/registerView", ["127.0.0.1", peer.address[1]])  # a patch opened late
    s.frame("k1", 0, x=0.0)
    s.frame("k1", 1, x=1.5)
    pump(srv)
    first = [m for m in peer.messages(0.2) if m.address == "/newUser"]
    assert sorted(m.args[0] for m in first) == sorted(srv.core.identity.persons)
    time.sleep(1.05)  # a restarted patch on the same port registers again
    Sender(srv).send("/registerView", ["127.0.0.1", peer.address[1]])
    s.frame("k1", 0, x=0.0)
    s.frame("k1", 1, x=1.5)
    pump(srv)
    again = [m for m in peer.messages(0.2) if m.address == "/newUser"]
    assert sorted(m.args[0] for m in again) == sorted(srv.core.identity.persons)


# ------------------------------------------------------------------ ids across restarts


def test_server_ids_never_repeat_across_restarts(tmp_path: Path):
    path = tmp_path / "room.calibration.yaml.ids"
    seen: list[int] = []
    for _run in range(3):
        blocks = IdBlocks(path, block=4)
        core = FusionCore(first_id=blocks.first(), reserve_ids=blocks.reserve)
        for k in range(6):  # six people, one after another
            core.identity._new_person(float(k), body_at(0, 2)[0])
        seen += sorted(core.identity.persons)
    assert len(seen) == len(set(seen)) == 18
    assert seen[:6] == list(range(6))  # the first run of an installation starts at 0


def test_a_restart_skips_fewer_ids_than_a_small_block(tmp_path: Path):
    """Issue 18: ids jumped by 4096 at every restart; the default block is 16."""
    path = tmp_path / "room.calibration.yaml.ids"
    firsts = []
    for _run in range(3):
        blocks = IdBlocks(path)
        core = FusionCore(first_id=blocks.first(), reserve_ids=blocks.reserve)
        core.identity._new_person(0.0, body_at(0, 2)[0])  # one dancer a run
        firsts.append(min(core.identity.persons))
    assert firsts == [0, 16, 32]


@pytest.mark.skipif(
    shutil.which("oscsend") is None or shutil.which("oscdump") is None,
    reason="liblo-tools (oscsend, oscdump) not installed",
)
def test_liblo_peers_with_the_key_against_the_kuatro_server_command(tmp_path: Path):
    """oscsend sends each message from a new port: the host that registered with the key is
    trusted; a registration without it is not."""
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
            "--key",
            KEY,
            "--duration",
            "6",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until_listening(srv)
        send = functools.partial(oscsend, server_port)
        send("/registerView", "si", "127.0.0.1", str(view_port))  # no key: refused
        send("/registerView", "sis", "127.0.0.1", str(view_port), KEY)
        send("/registerDevice", "sss", "k1", "kinect2", KEY)
        send(*LIBLO_JOINTS)
        time.sleep(0.5)
    finally:
        srv.send_signal(signal.SIGINT)
        _, err = srv.communicate(timeout=20)
        dump.terminate()
        dump.wait(timeout=5)
    out = dumped.read_text()
    assert "/newUser ifff 0 0.100000 0.900000 2.000000" in out
    assert '/jointCoordinates isffffsffff 0 "SpineBase"' in out
    assert "bad-key 1" in err
