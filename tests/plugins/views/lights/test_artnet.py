"""The artnet view against the Art-Net 4 specification's ArtDmx layout (Artistic Licence,
"Art-Net 4", OpDmx): a parser written from the document's table, on real loopback sockets."""

from __future__ import annotations

import socket
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from kuatro.errors import ConfigError
from kuatro.plugins.views.lights.artnet import ArtNetView, artdmx
from kuatro.plugins.views.lights.universe import MAX_RATE_HZ, Universes
from kuatro.sound import ControlEvent


def parse_artdmx(packet: bytes) -> dict[str, object]:
    """ArtDmx as the Art-Net 4 document lays it out, field by field."""
    assert packet[0:8] == b"Art-Net\x00", "ID"
    opcode = packet[8] | packet[9] << 8  # OpCode: low byte first
    prot_hi, prot_lo = packet[10], packet[11]
    sequence, physical, sub_uni, net = packet[12], packet[13], packet[14], packet[15]
    length = packet[16] << 8 | packet[17]  # LengthHi, Length: high byte first
    data = packet[18:]
    assert len(data) == length, "Length is the data's length"
    return {
        "opcode": opcode,
        "version": prot_hi << 8 | prot_lo,
        "sequence": sequence,
        "physical": physical,
        "port_address": (net & 0x7F) << 8 | sub_uni,
        "net": net,
        "subnet": sub_uni >> 4,
        "universe": sub_uni & 0x0F,
        "data": data,
    }


@given(
    universe=st.integers(0, 32767),
    data=st.integers(1, 256).flatmap(lambda n: st.binary(min_size=2 * n, max_size=2 * n)),
    sequence=st.integers(1, 255),
)
def test_artdmx_has_the_documents_layout(universe: int, data: bytes, sequence: int) -> None:
    p = parse_artdmx(artdmx(universe, data, sequence))
    assert p["opcode"] == 0x5000 and p["version"] == 14 and p["physical"] == 0
    assert p["sequence"] == sequence and p["port_address"] == universe and p["data"] == data
    assert p["net"] == universe >> 8 and p["subnet"] * 16 + p["universe"] == universe & 0xFF


def test_artdmx_refuses_what_the_document_forbids() -> None:
    for data in (b"", b"\x00", bytes(3), bytes(514)):
        with pytest.raises(ValueError):
            artdmx(0, data, 1)
    with pytest.raises(ValueError):
        artdmx(0, bytes(2), 0)  # sequence 0 switches reordering off: the view never sends it


@pytest.fixture()
def node() -> socket.socket:
    """An Art-Net node on loopback: a UDP socket that reads what arrived."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    yield sock
    sock.close()


def drain(sock: socket.socket) -> list[dict[str, object]]:
    out = []
    sock.settimeout(0.2)
    try:
        while True:
            out.append(parse_artdmx(sock.recv(1024)))
    except TimeoutError:
        return out


def dmx(t: float, channel: int, value: int, universe: int = 0) -> ControlEvent:
    return ControlEvent(t=t, value=value, control=channel, channel=universe, kind="dmx", name=f"dmx{channel}")


def test_the_view_sends_changes_keeps_alive_and_never_floods(node: socket.socket) -> None:
    host, port = node.getsockname()
    view = ArtNetView(f"target={host}:{port},universes=3")  # no show: the keep-alive thread runs
    view.show = None
    view.open()
    try:
        # 100 frames a second for 3 s, the channel changing every frame
        for i in range(300):
            t = i / 100
            view.play(dmx(t, 5, i % 256))
            view.tick(t)
    finally:
        view.close()  # sends the last change, held back by the rate limit
    got = drain(node)
    by_universe: dict[int, list[dict[str, object]]] = {}
    for p in got:
        by_universe.setdefault(p["port_address"], []).append(p)  # type: ignore[arg-type]
    assert set(by_universe) == {0, 3}
    sent0 = by_universe[0]
    # the show's clock: 3 s of changes at 100/s → at most 44/s (never more), at least 1/s
    assert 3 <= len(sent0) <= 3 * MAX_RATE_HZ + 1
    assert len(sent0) >= 3 * 30  # a changing channel goes out nearly as fast as DMX allows
    assert [p["sequence"] for p in sent0] == list(range(1, len(sent0) + 1))
    assert all(len(p["data"]) == 6 for p in sent0)  # channels 1…5, rounded up to even  # type: ignore[arg-type]
    assert sent0[-1]["data"][4] == 299 % 256  # type: ignore[index]
    # universe 3 never changes: it is refreshed (at least once a second of show time)
    assert 3 <= len(by_universe[3]) <= 5


def test_the_sequence_wraps_from_255_to_1() -> None:
    view = ArtNetView("target=127.0.0.1:6454")
    seqs = [view.next_sequence(0) for _ in range(300)]
    assert seqs[254] == 255 and seqs[255] == 1 and 0 not in seqs


def test_universes_due_follows_the_rules() -> None:
    u = Universes()
    u.set(0, 1, 10)
    assert u.due(0.0) == [0]
    u.set(0, 1, 11)
    assert u.due(0.01) == []  # too soon after the last: 44 a second at most
    assert u.due(1 / 44) == [0]
    assert u.due(0.5) == []  # unchanged
    assert u.due(1 / 44 + 0.8) == [0]  # refreshed
    with pytest.raises(Exception, match="1…512"):
        u.set(0, 513, 1)


def test_a_target_that_does_not_resolve_is_one_line_before_the_show() -> None:
    with pytest.raises(ConfigError, match="cannot resolve host 'nosuchhost.invalid'"):
        ArtNetView("target=nosuchhost.invalid")


def test_the_default_port_is_6454() -> None:
    assert ArtNetView("target=127.0.0.1").target == ("127.0.0.1", 6454)
    assert ArtNetView("127.0.0.1:7000").target == ("127.0.0.1", 7000)


def test_struct_layout_matches_a_second_reading() -> None:
    # The same packet read with struct, as a node's firmware would: one more independent check.
    packet = artdmx(0x1234, bytes(range(10)), 7)
    ident, op, ver, seq, phys, subuni, net, length = (
        struct.unpack("<8sHxBBBBBH", packet[:18])[:1]
        + struct.unpack("<H", packet[8:10])
        + struct.unpack(">H", packet[10:12])
        + tuple(packet[12:16])
        + struct.unpack(">H", packet[16:18])
    )
    assert (ident, op, ver, seq, phys, subuni, net, length) == (b"Art-Net\x00", 0x5000, 14, 7, 0, 0x34, 0x12, 10)
