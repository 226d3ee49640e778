"""A second client with the same id, through the real server on loopback (issue 19's rare ghost
in the scenario test): ``kuatro client``'s own ``SensorClient`` for sim0, sim1 and a copy of
sim0 started with sim1's id, on their own sockets; the server on a virtual clock, a view
listening. The server is held up just after reading one of sim1's bundles (a loaded machine),
and the copy registers again (every 2 s, as every client does) before sim1's next: the server
then reads the copy's registration first and sim1's queue after it. It took the id for the
copy, whose frames made a second person for good; now the view hears one dancer throughout."""

from __future__ import annotations

import select
from collections.abc import Iterator
from itertools import takewhile

import pytest

from conftest import UdpPeer
from kuatro.client import REGISTER_EVERY_S, SensorClient
from kuatro.clock import VirtualClock
from kuatro.fusion.core import STALE_S, FusionCore
from kuatro.fusion.identity import REENTER_S
from kuatro.server.server import FusionServer
from kuatro.sim.sensor import SimulatedSensor
from kuatro.wire.client import Capture

SEED = 7  # the scenario tests' scene
COPY_AT = 10.0
END = 13.0


def sensor(index: int, client_id: str | None = None) -> SimulatedSensor:
    return SimulatedSensor(f"sensors=2,index={index},dancers=1,start=0", seed=SEED, client_id=client_id)


@pytest.fixture
def view():
    peer = UdpPeer()
    yield peer
    peer.close()


def test_a_copy_registering_while_the_server_was_held_up_makes_no_ghost(view):
    clock = VirtualClock(0.0)
    calibration = sensor(0).scene.true_calibration("sim0")
    core = FusionCore(calibration, reenter_s=REENTER_S)
    server = FusionServer(core, ("127.0.0.1", 0), clock=clock, views=[view.address])
    clients: list[SensorClient] = []
    try:
        streams: list[tuple[SensorClient, Iterator[Capture]]] = []
        for index, client_id, start in ((0, None, 0.0), (1, None, 0.0), (0, "sim1", COPY_AT)):
            s = sensor(index, client_id)
            client = SensorClient(s, server.address)
            clients.append(client)
            streams.append((client, iter(s.captures(VirtualClock(start)))))
        real, copy = clients[1], clients[2]
        # The copy registers with its first bundle and again with the first one 2 s later.
        copy_times = [c.t for c in takewhile(lambda c: c.t < END, sensor(0, "sim1").captures(VirtualClock(COPY_AT)))]
        copy_again = next(t for t in copy_times if t - copy_times[0] >= REGISTER_EVERY_S)
        pending = [next(stream) for _, stream in streams]
        held_up_until = None
        heard: dict[int, float] = {}
        sent_real_after_stall = False
        while True:
            k = min(range(3), key=lambda i: pending[i].t)
            capture = pending[k]
            if capture.t >= END:
                break
            clock.sleep_until(capture.t + 0.001)
            if held_up_until is not None and clock.now() >= held_up_until:
                _drain_and_step(server, view, clock, heard)
                held_up_until = None
            client, stream = streams[k]
            sent = client.sender.sent
            client.send(capture)
            pending[k] = next(stream)
            if client.sender.sent == sent:
                continue  # (a frame with nothing to say: the copy's first, before it sees the dancer)
            if held_up_until is None and client is real and not sent_real_after_stall:
                # sim1's last bundle before the copy registers again: read, then nothing for 0.3 s
                if capture.t < copy_again <= pending[k].t and capture.t > copy_again - 0.05:
                    _drain_and_step(server, view, clock, heard)
                    held_up_until = clock.now() + STALE_S + 0.05
                    sent_real_after_stall = True
                    continue
            if held_up_until is None:
                _drain_and_step(server, view, clock, heard)
        assert sent_real_after_stall  # the interleaving happened
        assert set(heard) == {0}, f"the view heard {heard} (id: first heard at)"
        sim1 = core.clients["sim1"]
        assert sim1.sender.endswith(f":{real.sender.sock.getsockname()[1]}")
        assert sim1.rival.endswith(f":{copy.sender.sock.getsockname()[1]}")
        assert core.stats.bad["wrong-sender"] > 0 and len(core.identity.persons) == 1
    finally:
        for client in clients:
            client.close()
        server.close()


def _drain_and_step(server: FusionServer, view: UdpPeer, clock: VirtualClock, heard: dict[int, float]) -> None:
    """Read every datagram the clients sent (on loopback they are there once sent), step, and
    note the person ids the view hears."""
    select.select([server.sock], [], [], 0.2)
    server.drain()
    server.step()
    for message in view.messages():
        if message.address == "/jointCoordinates":
            heard.setdefault(int(message.args[0]), clock.now())
