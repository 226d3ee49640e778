"""View ``artnet``: DMX universes as Art-Net 4 ``ArtDmx`` packets (SPEC.md §12).

``--view artnet:target=HOST[:PORT]`` (default port 6454; with no target, the limited broadcast
255.255.255.255, which Art-Net nodes listen to), or in an installation file::

    views:
      - artnet: {target: 192.168.1.50}
    mappings:
      - {source: "height(HandRight, who=0)", range: [0.8, 2.1], dmx: 1, universe: 0}

The packet is written here by hand (``artdmx``): it is 18 bytes of header, and the Art-Net
libraries on PyPI either run their own sending thread on their own clock (stupidArtnet,
pyartnet's asyncio fades) or are unmaintained, while this view must follow the show's clock
(virtual under ``--fast``) and its own refresh rule (on change, at least once a second, at most
44 a second: ``kuatro.plugins.views.lights.universe``).
"""

from __future__ import annotations

import socket
import struct

from kuatro import hookimpl
from kuatro.plugins.views.lights.universe import CHANNELS, LightsView, check_universe
from kuatro.wire.udp import UdpSender

PORT = 6454
ID = b"Art-Net\x00"
OP_DMX = 0x5000
PROTOCOL_VERSION = 14
BROADCAST = "255.255.255.255"


def artdmx(universe: int, data: bytes, sequence: int) -> bytes:
    """One ``ArtDmx`` packet (Art-Net 4, OpDmx): ID, OpCode 0x5000 little-endian, ProtVer 14
    (hi, lo), Sequence (1…255; 0 would disable reordering), Physical 0, SubUni (the low 8 bits
    of the 15-bit Port-Address: Sub-Net and Universe), Net (its high 7 bits), Length big-endian
    (even, 2…512), then the channels' bytes."""
    check_universe(universe)
    if not 1 <= sequence <= 255:
        raise ValueError(f"Art-Net sequence is 1…255, got {sequence}")
    n = len(data)
    if n % 2 or not 2 <= n <= CHANNELS:
        raise ValueError(f"Art-Net carries an even number of channels, 2…512, got {n}")
    return (
        ID
        + struct.pack("<H", OP_DMX)
        + struct.pack(">HBBBBH", PROTOCOL_VERSION, sequence, 0, universe & 0xFF, universe >> 8, n)
        + data
    )


class ArtNetView(LightsView):
    """The universes of the mappings as Art-Net ``ArtDmx`` packets."""

    name = "artnet"
    description = "sends DMX universes as Art-Net 4 ArtDmx to target=HOST[:PORT] (mappings: dmx)"
    default_port = PORT

    def packet(self, universe: int, data: bytes, sequence: int) -> bytes:
        return artdmx(universe, data, sequence)

    def next_sequence(self, universe: int) -> int:
        n = self._sequence.get(universe, 0) % 255 + 1  # 1…255, then 1 again
        self._sequence[universe] = n
        return n

    def default_address(self, universe: int) -> tuple[str, int]:
        return BROADCAST, PORT

    def _sender(self, address: tuple[str, int]) -> UdpSender:
        sender = UdpSender(address)
        if address[0] == BROADCAST:
            sender.sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        return sender


@hookimpl
def register_views(register: object) -> None:
    register(ArtNetView)  # type: ignore[operator]
