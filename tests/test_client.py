"""The sensor client: one bundle per capture, stamped with the capture time."""

from __future__ import annotations

from conftest import UdpPeer
from kuatro.client import REGISTER_EVERY_S, SensorClient
from kuatro.sensor import Sensor
from kuatro.wire.client import Capture


class TwoClients(Sensor):
    """A sensor that speaks for two clients, as a take with two cameras does."""

    name = "two"
    sensor_type = "test"

    def _captures(self, clock):
        yield Capture(0.0, (("/registerDevice", ("a", "test")), ("/registerDevice", ("b", "test"))), 100.0)
        for k in range(1, 200):
            t = k / 30
            yield Capture(t, (("/lostUser", ("a", 0)), ("/lostUser", ("b", 0))), 100.0 + t)


def test_every_capture_is_one_bundle_with_its_timetag_and_every_client_re_registers(udp_peer: UdpPeer):
    sensor = TwoClients(client_id="a")
    client = SensorClient(sensor, udp_peer.address)
    from kuatro.clock import VirtualClock

    for capture in sensor.captures(VirtualClock()):
        client.send(capture)
    client.close()
    messages = udp_peer.messages(timeout=0.5)
    assert client.frames == 200
    registrations = [m for m in messages if m.address == "/registerDevice"]
    expected_rounds = 1 + int((199 / 30) // REGISTER_EVERY_S)
    assert sorted(m.args[0] for m in registrations) == sorted(["a", "b"] * expected_rounds)
    lost = [m for m in messages if m.address == "/lostUser"]
    assert abs(lost[0].timetag - (100.0 + 1 / 30)) < 1e-6  # NTP fractions: sub-nanosecond


class DataOnly(Sensor):
    """One client, registered once at its first capture, then data only (a body lost, every frame)."""

    name = "data"
    sensor_type = "test"

    def _captures(self, clock):
        yield Capture(0.0, (("/registerDevice", ("a", "test")),), 100.0)
        for k in range(1, 200):
            yield Capture(k / 30, (("/lostUser", ("a", 0)),), 100.0 + k / 30)


def test_a_server_that_comes_back_gets_the_registration_with_the_first_bundle(caplog):
    """A restarting server (nothing listens at its port for a while): the client's sends are
    refused, it says so once, and the first bundle that reaches the new server registers it,
    long before the periodic registration would (issue 18: a restart's lost output)."""
    import socket

    from conftest import free_udp_port
    from kuatro.clock import VirtualClock
    from kuatro.wire.osc import decode_packet

    port = free_udp_port()
    sensor = DataOnly(client_id="a")
    client = SensorClient(sensor, ("127.0.0.1", port))
    captures = iter(sensor.captures(VirtualClock()))
    with caplog.at_level("INFO", logger="kuatro.client"):
        for _ in range(15):  # half a second with the server down
            client.send(next(captures))
        assert client.sender.refused > 0
        server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        server.bind(("127.0.0.1", port))
        server.settimeout(1.0)
        try:
            back = next(captures)
            assert back.t < REGISTER_EVERY_S  # the periodic registration is not due yet
            client.send(back)
            first = decode_packet(server.recv(65536))
            assert [m.address for m in first] == ["/registerDevice", "/lostUser"]
            assert first[0].args[0] == "a"
            for capture in captures:  # the rest of the take: reachable, said once
                client.send(capture)
        finally:
            server.close()
            client.close()
    lines = [r.getMessage() for r in caplog.records]
    assert sum("unreachable (nothing listens there); retrying" in line for line in lines) == 1
    assert sum(line.startswith(f"server 127.0.0.1:{port} reachable again after") for line in lines) == 1
