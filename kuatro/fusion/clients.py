"""Who owns a client id (SPEC.md §9): the rules the fusion core's doors ask before a client's data
is used, with the registered clients they keep (``ClientBook``).

- **The owner.** A client id belongs to the address (host and port) that registered it
  (``ClientState.sender``); data for it from any other address is bad input (``wrong-sender``).
  Data before any ``/registerDevice`` is bad input too (``unregistered-client``).
- **Strays.** Another port of the owner's host may send one message each for the id while the
  owner has streamed nothing (liblo's ``oscsend`` sends every message from a new port); the rival
  never may.
- **Registering again.** From another host it takes the installation key, or the owner idle for
  ``IDLE_S``; otherwise it is refused (``client-id-taken``). A full server (``MAX_CLIENTS``) makes
  room by forgetting the registration idle longest; with none idle the newcomer is refused.
- **The candidate.** A new address that registers the id takes it over at once from an owner that
  never streamed (fewer than two arrivals). From one that streams it is the candidate: its data is
  held (at most ``HELD_MAX`` messages, the newest), in arrival order, until the owner has sent
  nothing for the stale time since that registration; then it takes over and the held data goes
  in through the core's door, as if it came then (issue 19: a copied launch line's frames made a
  ghost, and moved the dancer, until the real client's next frame took the id back).
- **The rival.** The owner sending while a candidate waits means two processes with one id: the
  candidate's held data is dropped (counted as ``wrong-sender``, never fused) and it is the
  rival, refused, its registrations too, while the owner sends; it is said once.
- **The give-back.** The address an id was taken over from, heard again within ``GIVE_BACK_S``,
  was only held up (a loaded machine): the id is its own again, the address that took it is the
  rival, the client's tracks are dropped (they hold the rival's view) and its clock offset is
  measured afresh. Later it is any other address.
"""

from __future__ import annotations

import logging
import math
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from kuatro.errors import BadInput
from kuatro.fusion.inputs import SkeletonIn
from kuatro.wire.peers import IDLE_S, host_of, short
from kuatro.wire.protocol import RegisterDevice

MAX_CLIENTS = 64
# A candidate's held data (``ClientState.candidate``) keeps at most this many messages, the newest:
# the stale time of 6 bodies' skeletons and hand states at 30 Hz is about 140.
HELD_MAX = 512
# The address an id was taken over from gets it back if it sends again within this long (it was
# only held up, on a loaded machine); later it is any other address, its data bad input (SPEC §9).
GIVE_BACK_S = 2.0

_Held = SkeletonIn | tuple[Any, float | None, float]  # a skeleton, or (record, timetag, arrival) of another message


@dataclass
class ClientState:
    """One registered client: the address that owns its id and what the rules keep about it (the
    candidate, its held data, the rival, the give-back), and its clock, which the core keeps."""

    client_id: str
    sensor_type: str
    sender: str
    offset_s: float | None = None  # server time − client capture time (min over arrivals)
    last_arrival: float = float("nan")
    frames: int = 0
    first_arrival: float = float("nan")
    rate_hz: float = 0.0
    behind_since: float | None = None  # first arrival of a spell later than the offset allows
    behind_min: float = 0.0  # the least delay in that spell
    registered_at: float = float("nan")  # arrival time of the (latest) /registerDevice
    last_data: float = float("nan")  # arrival time of its latest data message
    owner_data: int = 0  # data messages from ``sender`` since it became the client's address
    owner_last: float = float("nan")  # the latest of them
    owner_arrivals: int = 0  # the arrivals they came in (two or more: it streams; one bundle does not)
    strays: set[str] = field(default_factory=set)  # other ports of its host that sent one message
    rival: str | None = None  # a second address claiming the id while the first still sends
    # Another address that registered the id: a restart, or a second process with the same id.
    # Its data is held, in arrival order, until ``sender`` has sent nothing for the stale time
    # since then (it takes over) or sends again (it is the rival).
    candidate: str | None = None
    nominated_at: float = float("nan")  # the arrival of the candidate's first /registerDevice
    held: deque[_Held] = field(default_factory=deque)
    displaced: str | None = None  # the address the id was taken over from (while it was silent)
    displaced_at: float = float("nan")  # when (``GIVE_BACK_S``)
    silent: bool = False  # logged as silent; its next data is logged as back
    gone: bool = False  # logged as gone (silent for IDLE_S)

    @property
    def host(self) -> str:
        return host_of(self.sender)  # cached: this runs for every message

    @property
    def heard_at(self) -> float:
        """When the client was last heard of: its latest data message, or its registration
        before any (what its silence is measured from)."""
        return self.last_data if self.last_data == self.last_data else self.registered_at

    def idle(self, now: float) -> bool:
        """Sent no data for ``IDLE_S`` (and registered that long ago): may make room."""
        return not (now - self.heard_at < IDLE_S)

    def reclaims(self, sender: str, now: float) -> bool:
        """Whether ``sender`` is the address the id was taken over from, heard again within
        ``GIVE_BACK_S`` (it was only held up): the id goes back to it (``ClientBook._give_back``)."""
        return sender == self.displaced and now - self.displaced_at < GIVE_BACK_S


class Counts(Protocol):
    """The core's counters the rules add to (``kuatro.fusion.core.Stats``)."""

    late: int
    bad: Counter[str]


class ClientBook:
    """The registered clients by id, and who may send for each (the module's rules). The core
    gives it what the rules need of it: its counters, its logger (the lines stay the core's), and
    its doors for a candidate's held data, a client's tracks and a client's end. Not thread-safe:
    the core's loop drives it."""

    def __init__(
        self,
        stale_s: float,
        stats: Counts,
        log: logging.Logger,
        *,
        count_bad: Callable[[BadInput, str], None],
        write_skeleton: Callable[[ClientState, SkeletonIn], bool],
        apply_record: Callable[[ClientState, Any, float | None, float], None],
        drop_tracks: Callable[[str], None],
        forget: Callable[[str, str], None],
    ) -> None:
        """:param stale_s: how long the owner's silence lets a candidate take over.
        :param count_bad: the core's count of a bad message already counted as a message.
        :param write_skeleton: the core's one write of a skeleton (False: not written).
        :param apply_record: the core's use of a data message other than a skeleton.
        :param drop_tracks: removes every track of a client id.
        :param forget: drops a client and its bodies, saying why (the core's ``forget_client``,
            which calls ``remove``)."""
        self.stale_s = stale_s
        self.clients: dict[str, ClientState] = {}
        self.contested: set[str] = set()  # the clients with a candidate (``ClientState.candidate``)
        self._stats = stats
        self._log = log
        self._count_bad = count_bad
        self._write_skeleton = write_skeleton
        self._apply_record = apply_record
        self._drop_tracks = drop_tracks
        self._forget = forget

    def admit(self, client_id: str, sender: str, arrival_t: float, count: int = 1) -> ClientState | None:
        """The registered client that may send data from ``sender`` (``count`` data messages of
        it arrived now; more than one only from the address it registered from). None: the data
        is its candidate's, to be held (``hold``) while the address it registered from may
        still be sending. Raises ``BadInput`` for data the id's owner did not send."""
        client = self.clients.get(client_id)
        if client is None:
            raise BadInput("unregistered-client", f"{short(client_id)} sent data before /registerDevice")
        if sender == client.sender:
            if client.candidate is not None:
                self._two_at_once(client)
            self._owner_sent(client, arrival_t, count)
        elif client.reclaims(sender, arrival_t):
            self._give_back(client)
            self._owner_sent(client, arrival_t, count)
        elif sender == client.candidate:
            if self._waits(client, arrival_t):
                return None
            self._take_over(client, sender, arrival_t)
            self._owner_sent(client, arrival_t, count)
        else:
            self._other_address(client, sender)
        if client.silent:
            client.silent = client.gone = False
            self._log.info("client %s sending again after %.1f s", short(client_id), arrival_t - client.heard_at)
        client.last_data = arrival_t
        return client

    def hold(self, client_id: str, item: _Held) -> None:
        """Keep a candidate's data message (``ClientState.candidate``) for when it takes over.
        A held skeleton counts in its client's ``frames`` from now (it is taken: a restarted
        client's frames are, at once); one given up later is taken back out (``_give_up``)."""
        client = self.clients[client_id]
        if len(client.held) >= HELD_MAX:  # (bounded: the newest data wins)
            if isinstance(client.held.popleft(), SkeletonIn):
                client.frames -= 1
                self._stats.late += 1
        if isinstance(item, SkeletonIn):
            client.frames += 1
        client.held.append(item)
        self.contested.add(client_id)

    def register(self, record: RegisterDevice, arrival_t: float, sender: str, keyed: bool) -> bool:
        """A ``/registerDevice``; True when it is a new client's (added). A client id registered
        from another host is taken over only with the installation key (``keyed``) or when its
        owner has been idle for ``IDLE_S``; a full server makes room by dropping the registration
        idle longest (SPEC.md §9). A new address takes over at once from one that never streamed;
        else it is the candidate (``_nominate``). Raises ``BadInput`` for a refused one."""
        client = self.clients.get(record.client_id)
        if client is not None:
            if client.reclaims(sender, arrival_t):
                self._give_back(client)
            elif sender == client.sender:
                if client.candidate is not None:  # the owner speaks: it is still there
                    self._two_at_once(client)
            else:
                owner_sends = arrival_t - client.owner_last < self.stale_s
                if (client.host != host_of(sender) and not (keyed or client.idle(arrival_t))) or (
                    sender == client.rival and owner_sends
                ):
                    raise BadInput(
                        "client-id-taken",
                        f"/registerDevice {short(record.client_id)} from {sender}: registered from {client.sender}",
                    )
                if client.owner_arrivals >= 2:  # the id's address streams
                    self._nominate(client, sender, arrival_t)
                else:
                    self._take_over(client, sender, arrival_t)
            client.registered_at = arrival_t
            return False
        if len(self.clients) >= MAX_CLIENTS:
            idle = [c for c in self.clients.values() if c.idle(arrival_t)]
            if not idle:
                raise BadInput(
                    "too-many-clients", f"client {short(record.client_id)} refused: {MAX_CLIENTS} clients, none idle"
                )
            oldest = min(idle, key=lambda c: c.heard_at)
            self._forget(oldest.client_id, f"idle for {IDLE_S:g} s, making room for {short(record.client_id)}")
        self._log.info("client %s (%s) registered from %s", short(record.client_id), short(record.sensor_type), sender)
        self.clients[record.client_id] = ClientState(
            record.client_id, record.sensor_type, sender, registered_at=arrival_t
        )
        return True

    def remove(self, client_id: str, why: str) -> None:
        """Forget ``client_id`` (its tracks are the core's to drop), saying why."""
        if self.clients.pop(client_id, None) is not None:
            self._log.info("client %s dropped: %s", short(client_id), why)
        self.contested.discard(client_id)

    def settle(self, now: float) -> None:
        """Candidates whose client's address has been silent for the stale time take over (their
        held data is then used), without waiting for their next message."""
        for cid in list(self.contested):
            client = self.clients[cid]
            if client.candidate is None:
                self.contested.discard(cid)
            elif not self._waits(client, now):
                self._take_over(client, client.candidate, now)

    @staticmethod
    def _owner_sent(client: ClientState, arrival_t: float, count: int) -> None:
        """``count`` data messages from the client's address arrived at ``arrival_t``."""
        if arrival_t != client.owner_last:  # (a datagram's messages share their arrival)
            client.owner_arrivals += 1
        client.owner_data += count
        client.owner_last = arrival_t

    def _other_address(self, client: ClientState, sender: str) -> None:
        """Data for ``client`` from an address that is neither the one it registered from nor
        its candidate (SPEC.md §9: a client id belongs to its address, host and port). Another
        port of the registered host may send one message for the id while the owner streams
        nothing (liblo's ``oscsend`` sends each message from a new port); anything else is
        refused: a same-host sender cannot feed data under a client's id (a client that
        restarted on a new port registers again first), nor can its rival."""
        if (
            client.host == host_of(sender)
            and client.owner_data < 2
            and sender not in client.strays
            and sender != client.rival
        ):
            if len(client.strays) >= 256:  # bounded: a flood of ports must not grow it
                client.strays.clear()
            client.strays.add(sender)
            return
        raise BadInput(
            "wrong-sender",
            f"data for client {short(client.client_id)} from {sender}; it registered from {client.sender}",
        )

    def _nominate(self, client: ClientState, sender: str, arrival_t: float) -> None:
        """``sender`` registered ``client``'s id from another address: it is the candidate (its
        data held) until the id's address has sent nothing for the stale time since (``_waits``)."""
        if client.candidate != sender:
            self._give_up(client)
            client.candidate = sender
            self._log.info(
                "client %s registered from %s too: its data waits until %s has sent nothing for %g s",
                short(client.client_id),
                sender,
                client.sender,
                self.stale_s,
            )
            client.nominated_at = arrival_t
        self.contested.add(client.client_id)

    def _waits(self, client: ClientState, now: float) -> bool:
        """Whether ``client``'s candidate still waits: its address sent data, or the candidate
        registered, less than the stale time ago. Silence is measured from the registration too:
        a server that was itself held up (a loaded machine) reads the owner's queued frames
        just after a copy's registration, and an owner silent before it may be only that."""
        since = client.owner_last if client.owner_last > client.nominated_at else client.nominated_at  # (NaN: never)
        return now - since < self.stale_s

    def _give_up(self, client: ClientState) -> None:
        """Drop the candidate's held data as what it was, data from an address the id does not
        belong to (counted as ``wrong-sender``, as its later data will be)."""
        if client.held:
            frames = sum(isinstance(item, SkeletonIn) for item in client.held)
            client.frames -= frames
            self._stats.bad["wrong-sender"] += len(client.held)
            client.held.clear()
        client.candidate = None
        self.contested.discard(client.client_id)

    def _two_at_once(self, client: ClientState) -> None:
        """The address the id belongs to sent while a candidate waited: two processes with the
        same id (a copied launch line). The candidate's held data is never used and it is the
        rival, refused while the owner sends."""
        rival = client.candidate
        if rival != client.rival:  # (said once: a rival registers again every few seconds)
            self._log.warning(
                "client %s sends from two addresses at once (%s and %s: a second process with the same id?): "
                "%s refused until %s has been silent for %g s",
                short(client.client_id),
                client.sender,
                rival,
                rival,
                client.sender,
                self.stale_s,
            )
        self._give_up(client)
        client.rival = rival

    def _take_over(self, client: ClientState, sender: str, now: float) -> None:
        """``sender`` is ``client``'s address from now: a restarted client (a new port), or one
        moved with the key, whose former address is not streaming, or has sent nothing since it
        registered (it was the candidate). Its held data goes in now, in the order it came: the
        newest data wins, as ever."""
        self._log.info("client %s now registered from %s (was %s)", short(client.client_id), sender, client.sender)
        held: Sequence[_Held] = ()
        if client.candidate == sender:
            held, client.held, client.candidate = client.held, deque(), None
            self.contested.discard(client.client_id)
        else:
            self._give_up(client)  # (a third address's: the latest registration is the one)
        # Should the former address send again within GIVE_BACK_S (it was only stalled, on a
        # loaded machine; or two processes started at once), two processes have the id: it goes
        # back to the former, the first to have it (``_give_back``).
        client.displaced, client.displaced_at = client.sender, now
        client.sender, client.owner_last, client.owner_data, client.owner_arrivals = sender, math.nan, 0, 0
        if client.rival == sender:
            client.rival = None
        for item in held:
            try:
                if isinstance(item, SkeletonIn):
                    self._owner_sent(client, item.arrival_t, 1)
                    if not self._write_skeleton(client, item):
                        client.frames -= 1
                else:
                    record, timetag, arrival_t = item
                    self._owner_sent(client, arrival_t, 1)
                    self._apply_record(client, record, timetag, arrival_t)
            except BadInput as e:  # (counted as a message when it came)
                if isinstance(item, SkeletonIn):
                    client.frames -= 1
                self._count_bad(e, sender)

    def _give_back(self, client: ClientState) -> None:
        """The address the id was taken over from, while it was silent, sends again: the id is
        its own again and the address that took it is its rival, refused while it sends. The
        client's tracks are dropped (they hold the rival's view: a second process's frames must
        not stay a person) and its clock offset is measured afresh (the rival's clock may be
        another's)."""
        owner, rival = client.displaced, client.sender
        assert owner is not None
        self._log.warning(
            "client %s sends from %s again: the id is its own again, %s refused (a second process with the same id?)",
            short(client.client_id),
            owner,
            rival,
        )
        self._drop_tracks(client.client_id)
        client.sender, client.rival, client.displaced = owner, rival, None
        client.owner_last, client.owner_data, client.owner_arrivals = math.nan, 0, 0
        client.offset_s, client.behind_since = None, None


__all__ = ["GIVE_BACK_S", "HELD_MAX", "MAX_CLIENTS", "ClientBook", "ClientState", "Counts"]
