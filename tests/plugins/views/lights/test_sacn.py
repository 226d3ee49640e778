"""The sacn view, received by the ``sacn`` library (an independent E1.31 implementation) on a
real loopback socket, and read field by field from ANSI E1.31's data packet table."""

from __future__ import annotations

import socket
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.plugins.views.lights.sacn import SacnView, e131_data, multicast_group, sacn_universe
from kuatro.sound import ControlEvent

sacn = pytest.importorskip("sacn", reason="the sacn library (pip install 'kuatro[test]') is the independent receiver")

CID = bytes(range(16))


@given(
    number=st.integers(1, 63999),
    data=st.binary(min_size=1, max_size=512),
    sequence=st.integers(0, 255),
    priority=st.integers(0, 200),
)
@settings(max_examples=60)
def test_the_packet_is_read_by_the_sacn_library(number: int, data: bytes, sequence: int, priority: int) -> None:
    packet = e131_data(number, data, sequence, cid=CID, source_name="Kuatro test", priority=priority)
    p = sacn.DataPacket.make_data_packet(list(packet))
    assert p.universe == number and p.sequence == sequence and p.priority == priority
    assert bytes(p.dmxData[: len(data)]) == data and p.dmxStartCode == 0
    assert tuple(p.cid) == tuple(CID) and p.sourceName == "Kuatro test"


def test_the_layers_have_the_standards_offsets() -> None:
    packet = e131_data(7, b"\x01\x02\x03", 42, cid=CID, source_name="K")
    assert len(packet) == 126 + 3
    assert packet[0:2] == b"\x00\x10" and packet[4:16] == b"ASC-E1.17\x00\x00\x00"
    assert int.from_bytes(packet[16:18]) == 0x7000 | (len(packet) - 16)  # root flags and length
    assert int.from_bytes(packet[18:22]) == 4 and packet[22:38] == CID  # VECTOR_ROOT_E131_DATA
    assert int.from_bytes(packet[38:40]) == 0x7000 | (len(packet) - 38)
    assert int.from_bytes(packet[40:44]) == 2  # VECTOR_E131_DATA_PACKET
    assert packet[44:108].rstrip(b"\x00") == b"K" and packet[108] == 100  # source name, priority
    assert packet[111] == 42 and packet[112] == 0 and int.from_bytes(packet[113:115]) == 7
    assert int.from_bytes(packet[115:117]) == 0x7000 | (len(packet) - 115)
    assert packet[117] == 2 and packet[118] == 0xA1 and int.from_bytes(packet[123:125]) == 4  # count: START + 3
    assert packet[125] == 0 and packet[126:] == b"\x01\x02\x03"


def test_universe_numbers_and_multicast_groups() -> None:
    assert sacn_universe(0) == 1 and multicast_group(1) == "239.255.0.1" and multicast_group(258) == "239.255.1.2"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_view_is_heard_by_a_sacn_receiver() -> None:
    port = free_udp_port()
    receiver = sacn.sACNreceiver(bind_address="127.0.0.1", bind_port=port)
    got: list[tuple[int, tuple[int, ...]]] = []
    lock = threading.Lock()

    @receiver.listen_on("universe", universe=3)  # the mappings' universe 2
    def callback(packet):  # noqa: ANN001, ANN202 — the library's callback
        with lock:
            got.append((packet.universe, tuple(packet.dmxData[:4])))

    receiver.start()
    view = SacnView(f"target=127.0.0.1:{port}")
    view.open()
    try:
        for i in range(20):
            view.play(ControlEvent(t=i / 10, value=10 * i, control=2, channel=2, kind="dmx", name="d"))
            view.tick(i / 10)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            with lock:
                if got and got[-1][1][1] == 190:
                    break
            time.sleep(0.05)
    finally:
        view.close()
        receiver.stop()
    with lock:
        assert got, "the sacn receiver heard nothing"
        assert {u for u, _ in got} == {3}
        # The library reports changes of the universe's data: they rise as the view sent them.
        seconds = [d[1] for _, d in got]
        assert seconds == sorted(seconds) and seconds[-1] == 190
