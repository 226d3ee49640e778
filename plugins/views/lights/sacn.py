"""View ``sacn``: DMX universes over ANSI E1.31 (sACN, "Streaming ACN"), SPEC.md §12.

``--view sacn`` sends each universe to its multicast group (239.255.{hi}.{lo}, port 5568);
``--view sacn:target=HOST[:PORT]`` unicast to one receiver. ``priority=`` (0…200, default 100)
and ``source_name=`` are E1.31's own. sACN numbers universes from 1: the mappings' universe 0
is sACN universe 1 (so that one ``mappings:`` block drives an Art-Net and an sACN rig alike,
as consoles number them).

The packet is built here (``e131_data``): the ``sacn`` library (1.11, February 2025: kept) is
used as the tests' independent receiver, but its sender runs on its own thread and clock, and
this view follows the show's clock and the shared refresh rule. The tests receive it with the
``sacn`` library, an independent implementation.
"""

from __future__ import annotations

import socket
import struct
import uuid
from dataclasses import dataclass
from typing import Any

from kuatro import hookimpl
from kuatro.errors import KuatroError
from kuatro.plugins.views.lights.universe import CHANNELS, LightsOptions, LightsView
from kuatro.wire.udp import UdpSender

PORT = 5568
ACN_ID = b"ASC-E1.17\x00\x00\x00"
VECTOR_ROOT_E131_DATA = 0x00000004
VECTOR_E131_DATA_PACKET = 0x00000002
VECTOR_DMP_SET_PROPERTY = 0x02
FLAGS = 0x7000


def sacn_universe(universe: int) -> int:
    """The sACN universe (1…63999) of a mappings universe (0 first)."""
    number = universe + 1
    if not 1 <= number <= 63999:
        raise KuatroError(f"sACN universes are 1…63999: mappings universe {universe} is out of range")
    return number


def multicast_group(number: int) -> str:
    """E1.31 §9.3.1: universe ``number``'s multicast address, 239.255.{hi}.{lo}."""
    return f"239.255.{number >> 8}.{number & 0xFF}"


def e131_data(number: int, data: bytes, sequence: int, *, cid: bytes, source_name: str, priority: int = 100) -> bytes:
    """One E1.31 data packet for sACN universe ``number``: root layer (preamble 0x0010,
    post-amble 0, ACN packet identifier, flags+length, VECTOR_ROOT_E131_DATA, CID), framing
    layer (flags+length, VECTOR_E131_DATA_PACKET, source name 64 bytes, priority,
    synchronization address 0, sequence, options 0, universe), DMP layer (flags+length,
    VECTOR_DMP_SET_PROPERTY, address and data type 0xa1, first address 0, increment 1, count,
    START code 0, the channels). Multi-byte fields are big-endian."""
    n = len(data)
    if not 1 <= n <= CHANNELS:
        raise ValueError(f"E1.31 carries 1…512 channels, got {n}")
    if len(cid) != 16:
        raise ValueError("the CID is 16 bytes")
    name = source_name.encode("utf-8")[:63].ljust(64, b"\x00")
    dmp = struct.pack(">HBBHHH", FLAGS | (10 + 1 + n), VECTOR_DMP_SET_PROPERTY, 0xA1, 0, 1, 1 + n) + b"\x00" + data
    framing = struct.pack(">HI", FLAGS | (77 + len(dmp)), VECTOR_E131_DATA_PACKET) + name
    framing += struct.pack(">BHBBH", priority, 0, sequence & 0xFF, 0, number) + dmp
    root = struct.pack(">HH", 0x0010, 0x0000) + ACN_ID
    root += struct.pack(">HI", FLAGS | (22 + len(framing)), VECTOR_ROOT_E131_DATA) + cid + framing
    return root


@dataclass(frozen=True)
class SacnOptions(LightsOptions):
    #: E1.31 priority, 0…200 (receivers follow the highest source)
    priority: int = 100
    #: the name receivers show for this source
    source_name: str = "Kuatro"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 <= self.priority <= 200:
            raise ValueError(f"priority: E1.31 priorities are 0…200, got {self.priority}")


class SacnView(LightsView):
    """The universes of the mappings as E1.31 data packets, multicast or to ``target``."""

    name = "sacn"
    description = "sends DMX universes over E1.31 sACN, multicast or target=HOST[:PORT] (mappings: dmx)"
    Options = SacnOptions
    default_port = PORT

    def __init__(self, argument: str | None = None, options: dict[str, Any] | None = None) -> None:
        super().__init__(argument, options)
        for u in self.options.universes:
            sacn_universe(u)
        self.cid = uuid.uuid4().bytes  # one source, one CID for the whole run (E1.31 §5.6)

    def packet(self, universe: int, data: bytes, sequence: int) -> bytes:
        o = self.options
        return e131_data(
            sacn_universe(universe), data, sequence, cid=self.cid, source_name=o.source_name, priority=o.priority
        )

    def next_sequence(self, universe: int) -> int:
        n = (self._sequence.get(universe, -1) + 1) % 256  # E1.31: 0…255, wrapping
        self._sequence[universe] = n
        return n

    def default_address(self, universe: int) -> tuple[str, int]:
        return multicast_group(sacn_universe(universe)), PORT

    def _sender(self, address: tuple[str, int]) -> UdpSender:
        sender = UdpSender(address)
        if address[0].startswith("239."):
            sender.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 8)  # across a few routers, no further
        return sender


@hookimpl
def register_views(register: object) -> None:
    register(SacnView)  # type: ignore[operator]
