"""Views that survive an unattended show (issue 18) on real loopback sockets: a configured view
is retried, never dropped (a receiver that starts after the server gets the stream), the change
logged once each way; views registered with the key are remembered across restarts; a view
repeating its registration is not greeted again."""

from __future__ import annotations

import logging
import socket
from pathlib import Path

from bodies import body_at, joints
from conftest import UdpPeer
from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.server.server import RETRY_MAX_S, FusionServer
from kuatro.wire.osc import encode_bundle, encode_message

KEY = "open-sesame"


class Sender:
    def __init__(self, server: FusionServer) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.to = ("127.0.0.1", server.address[1])

    def send(self, address: str, args: list) -> None:
        self.sock.sendto(encode_message(address, args), self.to)

    def frame(self, x: float = 0.0) -> None:
        address, args = joints("k1", 0, body_at(x, 2.0))
        self.sock.sendto(encode_bundle(None, [encode_message(address, list(args))]), self.to)


def pump(server: FusionServer) -> None:
    """Let loopback deliver (ICMP errors included), then read and step."""
    import time

    time.sleep(0.02)
    server.drain()
    server.step()


def closed_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens there: the kernel answers ICMP port unreachable
    return port


def test_a_configured_view_started_after_the_server_gets_the_stream(caplog):
    port = closed_port()
    clock = VirtualClock(1000.0)
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), views=[("127.0.0.1", port)], clock=clock)
    peer = None
    try:
        s = Sender(srv)
        s.send("/registerDevice", ["k1", "kinect2"])
        with caplog.at_level(logging.INFO, logger="kuatro.server.server"):
            for k in range(40):  # 4 s of frames with nobody listening
                s.frame(x=k * 0.001)
                pump(srv)
                clock.advance(0.1)
            assert ("127.0.0.1", port) in srv.views  # retried, never dropped
            target = srv.views[("127.0.0.1", port)]
            print("sent", target.sent, "errors", srv.core.stats.bad["view-unreachable"], "backoff", target.backoff_s)
            assert target.sent <= 12  # tried after 0.5, 1, 2 s …, not at every one of the 40 frames
            assert target.backoff_s >= 2.0
            peer = UdpPeer()  # the receiver starts late (boot order), on its port
            peer.sock.close()
            peer.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            peer.sock.bind(("127.0.0.1", port))
            for k in range(int(RETRY_MAX_S * 10) + 10):
                s.frame(x=k * 0.001)
                pump(srv)
                clock.advance(0.1)
                if target.down_since is None:
                    break
            got = [m.address for m in peer.messages(0.2)]
        assert got[:2] == ["/newUser", "/jointCoordinates"]  # it learns who is there
        lines = [r.getMessage() for r in caplog.records]
        assert lines.count(f"view 127.0.0.1:{port} unreachable; retrying") == 1
        assert lines.count(f"view 127.0.0.1:{port} reachable again") == 1
        assert not any("removed" in line for line in lines)
    finally:
        srv.close()
        if peer is not None:
            peer.close()


def test_a_view_registered_without_the_key_is_still_dropped_when_unreachable(tmp_path: Path):
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), views_path=tmp_path / "room.yaml.views")
    try:
        port = closed_port()
        s = Sender(srv)
        s.send("/registerView", ["127.0.0.1", port])
        s.send("/registerDevice", ["k1", "kinect2"])
        for k in range(5):
            s.frame(x=k * 0.01)
            pump(srv)
        assert ("127.0.0.1", port) not in srv.views  # no key: not kept (no reflection)
        assert not (tmp_path / "room.yaml.views").exists()
    finally:
        srv.close()


def test_views_registered_with_the_key_are_remembered_across_a_restart(tmp_path: Path):
    kept = tmp_path / "room.yaml.views"
    peer = UdpPeer()
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), key=KEY, views_path=kept)
    try:
        Sender(srv).send("/registerView", ["127.0.0.1", peer.address[1], KEY])
        pump(srv)
        assert kept.read_text() == f"127.0.0.1:{peer.address[1]}\n"
    finally:
        srv.close()
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), key=KEY, views_path=kept)  # the restart
    try:
        assert ("127.0.0.1", peer.address[1]) in srv.views
        s = Sender(srv)
        s.send("/registerDevice", ["k1", "kinect2", KEY])
        pump(srv)
        s.frame()
        pump(srv)
        assert [m.address for m in peer.messages(0.2)][:2] == ["/newUser", "/jointCoordinates"]
        s.send("/unregisterView", ["127.0.0.1", peer.address[1], KEY])
        pump(srv)
        assert kept.read_text() == ""  # gone for good
    finally:
        srv.close()
        peer.close()


def test_a_view_repeating_its_registration_gets_no_repeated_new_user():
    clock = VirtualClock(1000.0)
    peer = UdpPeer()
    srv = FusionServer(FusionCore(), ("127.0.0.1", 0), clock=clock)
    try:
        s, patch = Sender(srv), Sender(srv)
        s.send("/registerDevice", ["k1", "kinect2"])
        for k in range(6):  # the patch re-registers every second from its one socket
            patch.send("/registerView", ["127.0.0.1", peer.address[1]])
            s.frame(x=k * 0.001)
            pump(srv)
            clock.advance(1.0)
        news = [m for m in peer.messages(0.2) if m.address == "/newUser"]
        assert len(news) == 1 and len(srv.core.identity.persons) == 1
    finally:
        srv.close()
        peer.close()
