"""What the two lights views share: the universes' channel buffers, when each universe is due
to go out (on change, at least once a second, at most 44 a second) and the view around them.

A DMX value reaches a lights view as a ``ControlEvent`` of kind ``"dmx"`` (``kuatro.piece.mappings``
makes them from ``mappings:``): ``control`` is the channel 1…512, ``channel`` the universe (0
first), ``value`` the byte 0…255. Sending happens in ``tick``, so a frame's changes to one
universe leave in one packet.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from kuatro.errors import KuatroError
from kuatro.sound import ControlEvent, SoundEvent
from kuatro.support.options import parse_argument_options
from kuatro.support.validate import host_port, resolvable
from kuatro.view import View
from kuatro.wire.udp import UdpSender

log = logging.getLogger("kuatro.view")

CHANNELS = 512
#: DMX512 refreshes at most about 44 times a second (a full universe at 250 kbit/s): a node
#: may drop what comes faster (Art-Net 4, "Refresh Rate").
MAX_RATE_HZ = 44.0
#: A universe unchanged for this long is sent again, so that a node that restarts, or a
#: receiver that holds only for a few seconds (sACN: 2.5 s), keeps the last look.
KEEPALIVE_S = 0.8


class Universes:
    """The channel bytes of every universe in use, and when each one is due.

    ``set(universe, channel, value)`` writes a byte (channel 1…512); ``set_many`` a run of
    them from a numpy array; ``due(t)`` says which universes go out at show time ``t``: those
    that changed, at most ``max_rate_hz`` a second, and any unsent for ``keepalive_s``.
    """

    def __init__(self, *, max_rate_hz: float = MAX_RATE_HZ, keepalive_s: float = KEEPALIVE_S) -> None:
        if not 0 < max_rate_hz <= MAX_RATE_HZ:
            raise KuatroError(f"max_rate_hz: DMX carries 1 to {MAX_RATE_HZ:g} refreshes a second, got {max_rate_hz!r}")
        if not 1.0 / max_rate_hz <= keepalive_s <= 1.0:
            raise KuatroError(f"keepalive_s: between one refresh and 1 s, got {keepalive_s!r}")
        self.min_gap_s = 1.0 / max_rate_hz
        self.keepalive_s = keepalive_s
        self.data: dict[int, np.ndarray] = {}
        self.length: dict[int, int] = {}  # bytes sent per universe: even, 2…512
        self._changed: set[int] = set()
        self._last: dict[int, float] = {}

    def add(self, universe: int, channels: int = 2) -> None:
        """Use ``universe`` (and send at least ``channels`` of it)."""
        check_universe(universe)
        if universe not in self.data:
            self.data[universe] = np.zeros(CHANNELS, dtype=np.uint8)
            self.length[universe] = 2
            self._changed.add(universe)
        wanted = min(CHANNELS, max(2, channels + (channels & 1)))  # Art-Net: even, 2…512
        self.length[universe] = max(self.length[universe], wanted)

    def set(self, universe: int, channel: int, value: int) -> None:
        """Channel ``channel`` (1…512) of ``universe`` to ``value`` (clipped to 0…255)."""
        if not 1 <= channel <= CHANNELS:
            raise KuatroError(f"DMX channel {channel} is outside 1…{CHANNELS}")
        if universe not in self.data or channel > self.length[universe]:
            self.add(universe, channel)
        byte = min(255, max(0, int(value)))
        buf = self.data[universe]
        if buf[channel - 1] != byte:
            buf[channel - 1] = byte
            self._changed.add(universe)

    def set_many(self, universe: int, first: int, values: np.ndarray) -> None:
        """Channels ``first``, ``first + 1``, … of ``universe`` to ``values`` (clipped 0…255):
        a whole fixture or universe in one vectorised write."""
        values = np.clip(np.asarray(values), 0, 255).astype(np.uint8)
        last = first + len(values) - 1
        if not (1 <= first and last <= CHANNELS):
            raise KuatroError(f"DMX channels {first}…{last} are outside 1…{CHANNELS}")
        if universe not in self.data or last > self.length[universe]:
            self.add(universe, last)
        view = self.data[universe][first - 1 : last]
        if not np.array_equal(view, values):
            view[:] = values
            self._changed.add(universe)

    def due(self, t: float) -> list[int]:
        """The universes to send at time ``t``; marks them sent."""
        out = []
        for universe in self.data:
            last = self._last.get(universe, -math.inf)
            gap = t - last
            if gap < 0:  # the clock went back (a new show): start over
                gap = math.inf
            if (universe in self._changed and gap >= self.min_gap_s - 1e-9) or gap >= self.keepalive_s:
                out.append(universe)
                self._last[universe] = t
                self._changed.discard(universe)
        return out

    def pending(self) -> list[int]:
        """The universes changed since they were last sent (marks them sent)."""
        out = sorted(self._changed)
        self._changed.clear()
        return out

    def frame(self, universe: int) -> bytes:
        """The bytes of ``universe`` to send (its length)."""
        return self.data[universe][: self.length[universe]].tobytes()


def check_universe(universe: Any) -> int:
    """A universe number: 0…32767 (Art-Net's 15-bit Port-Address)."""
    if isinstance(universe, bool) or not isinstance(universe, int) or not 0 <= universe <= 32767:
        raise KuatroError(f"a DMX universe is a number 0…32767, got {universe!r}")
    return universe


@dataclass(frozen=True)
class LightsOptions:
    #: HOST or HOST:PORT to send to (the view's default port when none)
    target: str | None = None
    #: universes to send besides those the mappings use: [0, 1] (on the command line 0+1)
    universes: list[int] | str = field(default_factory=list)
    #: refreshes a second at most (1…44)
    max_rate_hz: float = MAX_RATE_HZ

    def __post_init__(self) -> None:
        if isinstance(self.universes, str):
            try:
                numbers = [int(u) for u in re.split(r"[+;\s]+", self.universes.strip()) if u]
            except ValueError:
                raise ValueError(f"universes: numbers such as 0+1, got {self.universes!r}") from None
            object.__setattr__(self, "universes", numbers)
        for u in self.universes:
            check_universe(u)
        if not 1 <= self.max_rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"max_rate_hz: 1 to {MAX_RATE_HZ:g} refreshes a second, got {self.max_rate_hz!r}")


class LightsView(View):
    """DMX universes over UDP: buffers what the ``dmx`` ControlEvents set, sends in ``tick``.

    Subclasses say the protocol: ``default_port``, ``packet(universe, data, sequence)`` and
    ``default_address(universe)`` (where a packet goes with no ``target``).
    """

    Options = LightsOptions
    accepts_sound = True  # the dmx ControlEvents of mappings arrive through play()
    accepts_scene = False
    default_port: ClassVar[int] = 0

    def __init__(self, argument: str | None = None, options: dict[str, Any] | None = None) -> None:
        super().__init__(argument, options)
        self.target: tuple[str, int] | None = None
        if self.options.target:
            text = self.options.target
            has_port = text.count(":") == 1 or (text.startswith("[") and "]:" in text)
            self.target = host_port(text if has_port else f"{text}:{self.default_port}", f"views.{self.name}: target")
            # Before the show: a host that does not resolve is one line and exit 2.
            resolvable(*self.target, f"views.{self.name}: target")
        self.universes = Universes(max_rate_hz=self.options.max_rate_hz)
        for u in self.options.universes:
            self.universes.add(u)
        self._senders: dict[tuple[str, int], UdpSender] = {}
        self._sequence: dict[int, int] = {}
        self.packets: dict[int, int] = {}  # universe -> packets sent
        self._lock = threading.Lock()  # tick (the show's thread) and the keep-alive thread
        self._wall_last: dict[int, float] = {}  # universe -> time.monotonic() of its last packet
        self._stop = threading.Event()
        self._keepalive: threading.Thread | None = None

    def _parse_argument(self, argument: str | None) -> dict[str, Any]:
        """``HOST[:PORT]`` or ``target=HOST[:PORT],key=value,...``."""
        if not argument:
            return {}
        first, _, rest = argument.partition(",")
        if "=" not in first:
            return {"target": first, **parse_argument_options(rest)}
        return parse_argument_options(argument)

    # -- what a protocol says -----------------------------------------------------------

    def packet(self, universe: int, data: bytes, sequence: int) -> bytes:
        raise NotImplementedError

    def default_address(self, universe: int) -> tuple[str, int]:
        raise NotImplementedError

    def next_sequence(self, universe: int) -> int:
        raise NotImplementedError

    # -- the view -----------------------------------------------------------------------

    def use(self, universes: Iterable[tuple[int, int]]) -> None:
        """Send these ``(universe, highest channel)`` from the start (the mappings' own)."""
        for universe, channel in universes:
            self.universes.add(universe, channel)

    def open(self) -> None:
        for other in getattr(self.show, "views", None) or []:
            used = getattr(other, "dmx_channels", None)
            if callable(used):
                self.use(used())
        if not self.universes.data:
            log.warning("views.%s: no mapping sends dmx and no universes: are given; nothing will be sent", self.name)
        clock = getattr(self.show, "clock", None)
        if clock is None or type(clock).__name__ == "RealClock":
            # Frames stop when nobody is there and no sensor sends: the universes must still
            # be refreshed at least once a second, so a thread does it on the real clock.
            self._keepalive = threading.Thread(target=self._keep_alive, name=f"kuatro-{self.name}", daemon=True)
            self._keepalive.start()

    def _keep_alive(self) -> None:
        """On the wall clock, apart from show time: a universe unsent for ``keepalive_s``
        goes out again (the ticks do it while frames flow, so this rarely sends)."""
        while not self._stop.wait(self.universes.keepalive_s / 4):
            now = time.monotonic()
            with self._lock:
                for universe in self.universes.data:
                    if now - self._wall_last.get(universe, -math.inf) >= self.universes.keepalive_s:
                        self._send(
                            universe,
                            self.packet(universe, self.universes.frame(universe), self.next_sequence(universe)),
                        )

    def _play(self, event: SoundEvent) -> None:
        if isinstance(event, ControlEvent) and event.kind == "dmx" and event.control is not None:
            with self._lock:
                self.universes.set(event.channel, event.control, event.value)

    def _tick(self, t: float) -> None:
        self._send_due(t)

    def _send_due(self, t: float) -> None:
        with self._lock:
            for universe in self.universes.due(t):
                self._send(
                    universe, self.packet(universe, self.universes.frame(universe), self.next_sequence(universe))
                )

    def _send(self, universe: int, data: bytes) -> None:
        address = self.target or self.default_address(universe)
        sender = self._senders.get(address)
        if sender is None:
            sender = self._senders[address] = self._sender(address)
        sender.send(data)
        self._wall_last[universe] = time.monotonic()
        self.packets[universe] = self.packets.get(universe, 0) + 1

    def _sender(self, address: tuple[str, int]) -> UdpSender:
        return UdpSender(address)

    def close(self) -> None:
        self._stop.set()
        if self._keepalive is not None:
            self._keepalive.join(timeout=2.0)
            self._keepalive = None
        with self._lock:
            # The last look goes out: a change held back by the rate limit is not lost.
            for universe in sorted(self.universes.pending()):
                self._send(
                    universe, self.packet(universe, self.universes.frame(universe), self.next_sequence(universe))
                )
            for sender in self._senders.values():
                sender.close()
            self._senders.clear()
