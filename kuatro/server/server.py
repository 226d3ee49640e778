"""The fusion server on the network: UDP in (clients, views registering), UDP out (views).

One thread, one socket. Reading is cheap per datagram (``kuatro.server.intake``: a skeleton's header
checked and its bytes kept, the newest of each track used); a step checks what came in one
batch, fuses, and sends each view the scene (SPEC §2's messages, or one bundle a step with
``view_bundles``). The loop steps on the sensors' frames as they arrive (``kuatro.server.stepping``),
each read bounded in time so that no load stops the output; while it waits for the rest of an
instant, what came from sensors of ordinary frame rates goes to the core at once.
Sending never blocks: a view that is gone or slow loses its own datagrams and delays nobody.
"""

from __future__ import annotations

import errno
import gc
import ipaddress
import logging
import math
import selectors
import socket
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kuatro.clock import Clock, RealClock
from kuatro.errors import BadInput, ConfigError
from kuatro.fusion.core import FusionCore
from kuatro.fusion.inputs import SkeletonIn
from kuatro.scene import SceneFrame
from kuatro.server.intake import Datagrams, Run, Skeleton, checked_joints
from kuatro.server.stepping import StepTrigger
from kuatro.server.trust import Gate, ip_of, is_loopback
from kuatro.skeleton import JOINTS, body_centre
from kuatro.support.atomic import write_atomic
from kuatro.viewhost import ViewHost
from kuatro.wire.address import Address
from kuatro.wire.osc import (
    FastJoints,
    JointMessageDecoder,
    OscMessage,
    decode_message,
    decode_packet,
    encode_message,
    pack_bundles,
)
from kuatro.wire.peers import IDLE_S, host_of
from kuatro.wire.protocol import ViewRegistration
from kuatro.wire.scene import SceneEncoder, bundle_elements

log = logging.getLogger(__name__)

MAX_VIEWS = 64
HELLO_EVERY_S = 1.0  # a view re-registering gets /newUser for everyone at most this often
# The network's "no one listens there" (ICMP port/host unreachable). A view registered without the
# key is dropped (no reflection towards a third party); a configured one (``--view``,
# ``view_targets:``) or one registered with the key is retried, the wait doubling from
# RETRY_FIRST_S to RETRY_MAX_S: a receiver that starts after the server (boot order) gets the stream.
RETRY_FIRST_S = 0.5
RETRY_MAX_S = 8.0
#: A retried view is reachable again once this long has passed after a send with no error back.
REACHABLE_AFTER_S = 0.25
UNREACHABLE = (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH)
IP_RECVERR = getattr(socket, "IP_RECVERR", 11)  # Linux; Python does not export the name
IPV6_RECVERR = getattr(socket, "IPV6_RECVERR", 25)
#: How long one read of the socket may go on before the loop looks whether a step is due: under
#: any load the output keeps well above a sensor's 30 fps (issue 10: near capacity the server
#: stopped stepping while it drained). Below capacity a read ends as soon as the socket is
#: empty, long before this; above it, a longer read spends less of the time on steps.
READ_BUDGET_S = 0.004
#: The largest bundle sent to a view; a scene that does not fit goes in several.
MAX_BUNDLE = 8192
#: While the server waits for the rest of an instant's frames, what came is handed to the core
#: at once if no sensor sends more than this many frames a second: a track then has at most one
#: frame between two steps anyway, so nothing is taken in that the step's batch would have
#: skipped as superseded. Faster senders (a flood, a bench) keep the batch.
EARLY_INPUT_HZ = 240.0
#: ... and only once the socket has been quiet this long: the rest of a synchronised burst comes
#: within a few tens of µs of its first datagram, and taking in one datagram early then the
#: seven others (two takes, the first on a cold cache) cost more than one take of all eight
#: (issue 19: 0.4 ms more of an instant's latency, in about one instant of two).
EARLY_QUIET_S = 0.0003
#: Consecutive good skeletons go to the core as one batch from this many on: the batch's array
#: operations cost about 20 µs, then 1 µs a skeleton, against 4 µs a skeleton one by one.
BATCH_FROM = 8
VIEW_REGISTRATION = ("any", "same-host", "off")
#: The cyclic collector's young generation is collected after a step once it is this full (a share
#: of its threshold), in the time before the next instant's frames, rather than by the collector
#: itself once it is full: that came in the middle of a burst, when its datagrams' records make the
#: count peak (issue 19: one instant in about 230, 40-60 µs, more with cold caches).
GC_EARLY_SHARE = 0.5


@dataclass
class ViewTarget:
    address: Address
    sent: int = 0
    dropped: int = 0
    source: str = "config"
    registered_at: float = 0.0  # when it last (re-)registered (server clock)
    hello_due: bool = False  # send /newUser for everyone present with the next frame
    hello_at: float = -1e18
    registered_by: str = ""  # the sender of its latest /registerView ("host:port")
    kept: bool = False  # configured, or registered with the key: retried when unreachable, never dropped
    down_since: float | None = None  # the network reported it unreachable (server clock)
    backoff_s: float = RETRY_FIRST_S
    retry_at: float = 0.0  # while down: when to try again
    tried_at: float | None = None  # a send while down, no error back yet

    def sending(self, now: float) -> bool:
        """Whether to send to it now: always while reachable; while down, once the wait is over."""
        if self.down_since is None:
            return True
        if self.tried_at is not None and now - self.tried_at >= REACHABLE_AFTER_S:
            return True
        return now >= self.retry_at


class FusionServer:
    """UDP transport around a ``FusionCore``.

    :param views: addresses that receive the scene from the start (``--view``); more register
        with ``/registerView``.
    :param host: the in-process ``View`` plugins, in a ``ViewHost`` that the server opens once it
        listens and closes in ``close()``; it gets every frame and a ``tick`` per step.
    :param hook: the plugin manager's hook relay: ``server_started`` fires once the server
        listens, ``server_stopped`` in ``close()``.
    :param allowed_networks: when given, datagrams from other senders are dropped and counted.
    :param view_bundles: send each view one OSC bundle per step (fewer datagrams, one wake-up
        for the receiver) instead of SPEC.md §2's bare messages. Off by default: many OSC
        receivers (Sonic Pi, node-osc, some patches) cannot unpack bundles.
    :param view_registration: who may add views with ``/registerView``: ``"any"`` (SPEC.md §2),
        ``"same-host"`` (only the sender's own address, so that a spoofed packet cannot turn
        the server into a reflector towards a third party) or ``"off"``.
    :param views_path: where the views registered with the key are kept across restarts (beside
        the calibration, ``FILE.views``, written atomically); they are added again at start.
    :param key: the installation key (SPEC.md §9): registrations must carry it, and other
        messages are accepted only from hosts that registered with it. Listening beyond
        loopback without one, the server warns and takes ``/registerView`` only for the
        sender's own address.
    """

    def __init__(
        self,
        core: FusionCore,
        listen: Address = ("127.0.0.1", 7000),
        *,
        views: Sequence[Address] = (),
        host: ViewHost | None = None,
        hook: Any = None,
        clock: Clock | None = None,
        max_output_hz: float = 1000.0,
        idle_step_hz: float = 30.0,
        allowed_networks: Sequence[str] = (),
        view_registration: str = "any",
        key: str | None = None,
        view_bundles: bool = False,
        views_path: str | Path | None = None,
    ) -> None:
        if view_registration not in VIEW_REGISTRATION:
            raise ConfigError(
                f"view_registration: expected one of {', '.join(VIEW_REGISTRATION)}, got {view_registration!r}"
            )
        self.gate = Gate(key)
        if key is not None:
            log.info("registrations must carry the installation key (SPEC §9)")
        if key is None and not is_loopback(listen[0]):
            log.warning(
                "listening on %s:%d beyond loopback with no installation key: anyone on the network may send; "
                "/registerView is accepted only for the sender's own address "
                "(set key: in the installation file, or --key)",
                listen[0],
                listen[1],
            )
            if view_registration == "any":
                view_registration = "same-host"
        self.view_registration = view_registration
        self.core = core
        self.clock = clock or RealClock()
        self.max_output_hz = max_output_hz
        self.view_bundles = view_bundles
        self.idle_step_hz = idle_step_hz
        self.encoder = SceneEncoder()
        self._joint_decoder = JointMessageDecoder(JOINTS)
        self.views: dict[Address, ViewTarget] = {}
        self.host = host
        self.hook = hook
        self.allowed = [ipaddress.ip_network(n, strict=False) for n in allowed_networks]
        family = socket.AF_INET6 if ":" in listen[0] else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        try:
            self.sock.bind(listen)
        except OSError as e:
            self.sock.close()
            raise ConfigError(f"cannot listen on {listen[0]}:{listen[1]}: {e.strerror}") from e
        self.sock.setblocking(False)
        # Ask for the network's errors with the address they concern (the error queue), so
        # that a view nobody listens at can be told apart and dropped (SPEC.md §9).
        for level, option in ((socket.IPPROTO_IP, IP_RECVERR), (socket.IPPROTO_IPV6, IPV6_RECVERR)):
            try:
                self.sock.setsockopt(level, option, 1)
            except OSError:
                pass
        self.address: Address = self.sock.getsockname()[:2]
        for address in views:
            self.add_view(address, source="config")
        self.views_path = Path(views_path) if views_path is not None else None
        for address in self._remembered():
            try:
                self.add_view(address, source="remembered", keyed=True, numeric=True)
            except BadInput as e:
                log.warning("%s: %s (not added)", self.views_path, e)
        self.datagrams = 0  # received, good or bad
        self._last_frame: SceneFrame | None = None
        self._buf = bytearray(65536)  # every datagram is read into this one buffer
        self._view = memoryview(self._buf)
        self._senders: dict[Any, tuple[str, bool]] = {}  # peer → ("host:port", allowed)
        self._input = Datagrams()
        self.trigger = StepTrigger(core, idle_s=1.0 / idle_step_hz, pending=self._input.skeletons.latest)
        self._last_data_step = -1e18  # the output rate cap counts only steps that carried data
        self._early = 0  # skeletons handed to the core since the last step, before it was due
        self._stop = threading.Event()
        self._closed = False
        if host is not None:
            host.show.core, host.show.server, host.show.clock = core, self, self.clock
            if host.show.t0 is None:  # the views' show time starts at 0 now (kuatro.view.Show)
                host.show.t0 = self.clock.now()
            try:
                host.open()
            except BaseException:
                self.sock.close()
                raise
        if hook is not None:
            hook.server_started(server=self)

    # ------------------------------------------------------------------ views

    def add_view(
        self, address: Address, source: str = "config", *, numeric: bool = False, keyed: bool = False, by: str = ""
    ) -> None:
        """Start sending to ``address``, which gets ``/newUser`` for everyone present. A view that
        is there already registers again: from the sender of its last registration (a patch
        repeating itself) it gets no repeated ``/newUser``; from a new sender (``by``: a restarted
        patch opens a new socket) it is greeted again, at most once every ``HELLO_EVERY_S``. When
        ``MAX_VIEWS`` are registered, one that has not re-registered for ``IDLE_S`` makes room.
        ``numeric``: the host must be an IP address (network registrations: no name lookup may
        stall the server). ``keyed``: registered with the installation key: kept across restarts
        (``views_path``) and retried when unreachable, as a configured view is."""
        now = self.clock.now()
        target = self.views.get(address)
        if target is None:
            if len(self.views) >= MAX_VIEWS:
                idle = [
                    (t.registered_at, a)
                    for a, t in self.views.items()
                    if t.source != "config" and now - t.registered_at >= IDLE_S
                ]
                if not idle:
                    raise BadInput(
                        "too-many-views", f"view {address[0]}:{address[1]} refused: {MAX_VIEWS} views, none idle"
                    )
                _, oldest = min(idle)
                self.remove_view(oldest, f"not re-registered for {IDLE_S:g} s, making room")
            target = ViewTarget(self._resolve(address, numeric), source=source, kept=keyed or source == "config")
            log.info("view %s:%d added (%s)", address[0], address[1], source)
            self.views[address] = target
            target.hello_due = True
            if keyed and source != "remembered":
                self._remember()
        else:
            if by != target.registered_by:
                target.hello_due = True
            if keyed and not target.kept:
                target.kept = True
                self._remember()
        target.registered_at, target.registered_by = now, by

    def _remembered(self) -> list[Address]:
        """The views kept in ``views_path`` (one ``HOST:PORT`` a line); a bad line is skipped."""
        if self.views_path is None:
            return []
        try:
            text = self.views_path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return []
        except (OSError, UnicodeError) as e:
            log.warning("cannot read the remembered views in %s: %s", self.views_path, e)
            return []
        out: list[Address] = []
        for n, line in enumerate(text.splitlines()[:MAX_VIEWS], 1):
            host, _, port = line.strip().rpartition(":")
            if host and port.isdigit() and 0 < int(port) < 65536:
                out.append((host.strip("[]"), int(port)))
            elif line.strip():
                log.warning("%s:%d: not HOST:PORT, skipped: %r", self.views_path, n, line[:64])
        return out

    def _remember(self) -> None:
        """Write the views registered with the key to ``views_path`` (atomically)."""
        if self.views_path is None:
            return
        kept = [a for a, t in self.views.items() if t.kept and t.source != "config"]
        try:
            write_atomic(self.views_path, "".join(f"{h}:{p}\n" for h, p in kept))
        except (OSError, ConfigError) as e:
            log.warning(
                "cannot keep the registered views in %s (%s): they are forgotten at a restart", self.views_path, e
            )
            self.views_path = None

    def _resolve(self, address: Address, numeric: bool) -> Address:
        host = address[0]
        if self.sock.family == socket.AF_INET6 and (ip := ip_of(host)) is not None and ip.version == 4:
            host = f"::ffff:{ip}"  # an IPv4 view from a dual-stack socket
        flags = socket.AI_NUMERICHOST if numeric and host != "localhost" else 0
        try:
            resolved = socket.getaddrinfo(host, address[1], self.sock.family, socket.SOCK_DGRAM, 0, flags)[0][4][:2]
        except (socket.gaierror, UnicodeError) as e:
            raise BadInput("bad-view", f"view {address[0]}:{address[1]}: {e}") from None
        return str(resolved[0]), int(resolved[1])

    def remove_view(self, address: Address, why: str = "") -> None:
        target = self.views.pop(address, None)
        if target is not None:
            log.info("view %s:%d removed%s", address[0], address[1], f" ({why})" if why else "")
            if target.kept and target.source != "config":
                self._remember()

    def _on_view_registration(self, reg: ViewRegistration, sender: str) -> None:
        """``/registerView`` or ``/unregisterView`` (SPEC.md §2), which the core's ``receive``
        hands over: the server's own business. Raises ``BadInput`` (the core refuses it)."""
        if self.view_registration == "off":
            raise BadInput("view-registration-refused", f"/registerView from {sender}: registration is off")
        if self.view_registration == "same-host" and reg.register:
            target = ip_of(reg.host) if reg.host != "localhost" else ip_of("127.0.0.1")
            if target is None or str(target) != host_of(sender):
                raise BadInput(
                    "view-registration-refused",
                    f"/registerView from {sender} for {reg.host[:64]}:{reg.port}: "
                    "only the sender's own address may register",
                )
        if reg.register:
            keyed = self.gate.key is not None  # the gate let it through: it carried the key
            self.add_view(
                (reg.host, reg.port), source=f"/registerView from {sender}", numeric=True, keyed=keyed, by=sender
            )
        else:
            self.remove_view((reg.host, reg.port))

    def _network_errors(self) -> None:
        """Read the socket's error queue: a view the network reports unreachable is dropped, or,
        when kept (configured, or registered with the key), retried with a growing wait."""
        flag = getattr(socket, "MSG_ERRQUEUE", 0x2000)
        for _ in range(1024):
            try:
                _, _, _, offender = self.sock.recvmsg(1, 512, flag | socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if not offender:
                continue
            where = (str(offender[0]), int(offender[1]))
            for address, target in list(self.views.items()):
                if target.address[:2] == where or (host_of(f"{target.address[0]}:0"), target.address[1]) == (
                    host_of(f"{where[0]}:0"),
                    where[1],
                ):
                    self.core.stats.bad["view-unreachable"] += 1
                    if not target.kept:
                        self.remove_view(address, "the network reports it unreachable")
                        continue
                    now = self.clock.now()
                    if target.down_since is None:
                        target.down_since, target.backoff_s = now, RETRY_FIRST_S
                        log.warning("view %s:%d unreachable; retrying", address[0], address[1])
                    elif target.tried_at is not None:
                        target.backoff_s = min(RETRY_MAX_S, target.backoff_s * 2)
                    target.tried_at = None
                    target.retry_at = now + target.backoff_s

    def _view_states(self, now: float) -> None:
        """A retried view whose try brought no error back is reachable again: said once."""
        for address, target in self.views.items():
            if target.tried_at is not None and now - target.tried_at >= REACHABLE_AFTER_S:
                log.info("view %s:%d reachable again", address[0], address[1])
                target.down_since = target.tried_at = None
                target.backoff_s = RETRY_FIRST_S

    # ------------------------------------------------------------------ input

    def _allowed(self, host: str) -> bool:
        """Inside ``allowed_networks`` (an IPv4-mapped IPv6 sender as its IPv4 address)."""
        if not self.allowed:
            return True
        ip = ip_of(host)
        return ip is not None and any(ip.version == net.version and ip in net for net in self.allowed)

    def drain(self, now: float | None = None, max_datagrams: int = 100_000) -> int:
        """Handle every datagram waiting on the socket; returns how many. ``now``: their
        arrival time (default: the clock as each is read)."""
        n = self._read(now, max_datagrams, math.inf)
        self._take_input()
        self.trigger.arrived(self.clock.now())
        return n

    def _sender(self, peer: Any) -> tuple[str, str, bool]:
        """``(host, "host:port", allowed)`` of a peer (an IPv4-mapped IPv6 host as IPv4)."""
        known = self._senders.get(peer)
        if known is None:
            host = host_of(f"{peer[0]}:0")
            known = (host, f"{host}:{peer[1]}", self._allowed(host))
            if len(self._senders) < 4096:  # a flood of forged senders must not grow this forever
                self._senders[peer] = known
        return known

    def _read(self, now: float | None, max_datagrams: int, until: float) -> int:
        """Read waiting datagrams into the step's input (``kuatro.server.intake``) until none waits,
        ``max_datagrams`` were read or the clock passes ``until``; returns how many."""
        sock, buf, view, clock, add, trusts = (
            self.sock,
            self._buf,
            self._view,
            self.clock,
            self._input.add,
            self.gate.trusts,
        )
        senders, keyless = self._senders, self.gate.key is None
        n = 0
        while n < max_datagrams:
            if n & 15 == 15 and clock.now() >= until:
                break
            try:
                size, peer = sock.recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as e:  # the network's error about an earlier send
                if e.errno in UNREACHABLE:
                    self._network_errors()
                else:
                    log.debug("recvfrom: %s", e)
                continue
            n += 1
            known = senders.get(peer)
            host, sender, allowed = self._sender(peer) if known is None else known
            if not allowed:
                self.core.refuse(BadInput("not-allowed", f"sender {sender} is outside the allowed networks"), sender)
                continue
            # An untrusted host's skeletons go the ordinary way, refused one by one (SPEC §9).
            add(bytes(view[:size]), clock.now() if now is None else now, sender, skeletons=keyless or trusts(host))
        # (what was kept, compared in one operation: before the step trigger looks at it)
        self._input.settle()
        self.datagrams += n
        return n

    def _take_input(self) -> int:
        """Hand the step's input to the core in arrival order: every good skeleton checked (of
        each track's, the ones a newer one superseded marked so: the core counts them), bad
        input refused by kind. Returns how many skeletons the core took."""
        core = self.core
        before = core.stats.frames_in
        good: list[Skeleton | Run] = []  # consecutive good skeletons: one batch for the core (issue 19)
        for item in self._input.take(core.kernel.decode_joints):
            if isinstance(item, Run) and (not item.hand_messages() or self._trusted(item.sender)):
                good.append(item)  # (left whole: every skeleton in it good)
                continue
            if isinstance(item, Skeleton) and (item.status == "new" or item.status == "old"):
                good.append(item)
                continue
            if good:
                if len(good) == 1 and isinstance(good[0], Skeleton):  # (a bundle of skeletons and hand states)
                    core.receive_skeleton(good[0].checked())
                else:
                    self._hand_over(good)
                good = []
            if isinstance(
                item, Run
            ):  # hand states from a host no longer trusted: refused one by one, as the ordinary way
                self._one_by_one([item])
            elif isinstance(item, Skeleton):
                if item.status == "layout":  # names not in SPEC order: the ordinary decoder
                    self._packet(item.message, item.timetag, item.arrival, item.sender)
                else:
                    core.refuse(BadInput(item.status, item.reason), item.sender)
            elif item.message is not None:
                self._message(item.message, item.arrival, item.sender)
            elif item.packet is not None:
                self._packet(item.packet, None, item.arrival, item.sender)
        if good:
            self._hand_over(good)
        return core.stats.frames_in - before

    def _hand_over(self, good: list[Skeleton | Run]) -> None:
        """Consecutive good skeletons (with the hand states of their runs) to the core: one batch,
        or one by one when they are too few messages for the batch's array operations to pay."""
        intake = self._input.skeletons
        messages = len(good) + sum(len(s.users) - 1 + s.hand_messages() for s in good if isinstance(s, Run))
        if messages < BATCH_FROM:
            self._one_by_one(good)
        else:
            self.core.receive_skeletons(intake.batch(good))

    def _one_by_one(self, good: list[Skeleton | Run]) -> None:
        """Good skeletons and whole runs through the one-skeleton door, their hand states as messages."""
        for one in self._input.skeletons.checked(good):
            if isinstance(one, SkeletonIn):
                self.core.receive_skeleton(one)
            elif one.message is not None:  # (a run's hand states are decoded messages)
                self._message(one.message, one.arrival, one.sender)

    def _trusted(self, sender: str) -> bool:
        """Whether a sender's hand states pass the installation key's check now (``Gate.check``)."""
        return self.gate.key is None or self.gate.trusts(host_of(sender))

    def _packet(self, data: bytes, timetag: float | None, arrival: float, sender: str) -> None:
        """One datagram (or one bundle element, with its bundle's ``timetag``) the ordinary way."""
        try:
            messages = decode_packet(data, self._joint_decoder) if timetag is None else [decode_message(data, timetag)]
        except BadInput as e:
            self.core.refuse(e, sender)
            return
        for m in messages:
            if isinstance(m, FastJoints):
                try:
                    if not self.gate.trusts(host_of(sender)):
                        raise BadInput(
                            "untrusted-sender",
                            "/jointCoordinates from a host that has not registered with the installation key",
                        )
                    skeleton = checked_joints(m.client_id, m.user_id, m.values, m.timetag, arrival, sender)
                except BadInput as e:
                    self.core.refuse(e, sender)
                    continue
                self.core.receive_skeleton(skeleton)
            else:
                self._message(m, arrival, sender)

    def _message(self, m: OscMessage, arrival: float, sender: str) -> None:
        """One decoded message: the installation key's check (SPEC §9), then the server's own
        view messages or the core."""
        try:
            args, keyed = self.gate.check(m.address, m.args, host_of(sender))
        except BadInput as e:
            self.core.refuse(e, sender)
            return
        self.core.receive(
            m.address,
            args,
            timetag=m.timetag,
            arrival_t=arrival,
            sender=sender,
            keyed=keyed,
            views=self._on_view_registration,
        )

    # ------------------------------------------------------------------ output

    def send_frame(self, frame: SceneFrame) -> None:
        """Send one frame to every registered view — its messages, or with ``view_bundles`` one
        bundle (several when the scene is larger than ``MAX_BUNDLE``) — and hand it to the
        plugin views."""
        self._last_frame = frame
        if self.views:
            pack = (lambda ms: pack_bundles(ms, MAX_BUNDLE)) if self.view_bundles else list
            messages: list[bytes] | None
            if self.view_bundles:  # (the usual frame built as its one bundle: messages None)
                datagrams, messages = self.encoder.bundles(frame, MAX_BUNDLE)
            else:
                datagrams = messages = self.encoder.encode(frame)
            unreachable = False
            now = self.clock.now()
            self._view_states(now)
            for target in list(self.views.values()):
                if not target.sending(now):
                    continue
                if target.down_since is not None and target.tried_at is None:
                    # A try: it carries /newUser for everyone present, since a receiver that
                    # has just started (boot order, a restart) knows nobody yet.
                    target.tried_at, target.hello_due, target.hello_at = now, True, -1e18
                hello = self._hello(target, frame)
                if hello and messages is None:
                    messages = [m for d in datagrams for m in bundle_elements(d)]
                for data in pack(hello + messages) if hello and messages is not None else datagrams:
                    for attempt in range(2):
                        try:
                            self.sock.sendto(data, target.address)
                            target.sent += 1
                        except (BlockingIOError, InterruptedError):
                            target.dropped += 1  # the view is slow: its loss, nobody else's
                        except OSError as e:
                            if e.errno in UNREACHABLE and not attempt:
                                # The network's error about an earlier send (perhaps to another
                                # view) comes back on this one, which never left: once more.
                                unreachable = True
                                continue
                            target.dropped += 1
                            log.debug("send to %s:%d failed: %s", *target.address, e)
                        break
            if unreachable:
                self._network_errors()
        if self.host is not None:
            self.host.update(frame)
            self.host.tick(frame.t)

    def _hello(self, target: ViewTarget, frame: SceneFrame) -> list[bytes]:
        """``/newUser`` for every person present that this frame does not announce anyway, for
        a view that has just (re-)registered (a restarted patch learns who is there)."""
        now = self.clock.now()
        if not target.hello_due or now - target.hello_at < HELLO_EVERY_S:
            return []  # (a view re-registering in a flood is greeted once a second)
        target.hello_due = False
        target.hello_at = now
        fresh = set(frame.new_users)
        out = []
        for i, pid in enumerate(frame.user_ids.tolist()):
            if pid not in fresh:
                centre = body_centre(frame.positions[i], frame.confidence[i])
                if all(v == v for v in centre):
                    out.append(encode_message("/newUser", [int(pid), *map(float, centre)]))
        return out

    def step(self) -> SceneFrame:
        """Hand the core what came in, step it and send the frame."""
        self._early = 0
        self._take_input()
        now = self.clock.now()
        if self.trigger.has_data:
            self._last_data_step = now
        frame = self.core.step(now)
        self.trigger.stepped(now)
        self.send_frame(frame)
        return frame

    def serve(self, duration_s: float | None = None, on_frame: Callable[[SceneFrame], None] | None = None) -> None:
        """Run until ``stop()`` (or ``duration_s``): read, and step as soon as the sensors'
        frames of an instant are in (``kuatro.server.stepping``: at most 1 ms after the first, and at
        most ``max_output_hz`` data steps a second), or at ``idle_step_hz`` so that lost users
        are noticed. Each read stops after ``READ_BUDGET_S`` to look whether a step is due."""
        selector = selectors.DefaultSelector()
        selector.register(self.sock, selectors.EVENT_READ)
        clock, trigger = self.clock, self.trigger
        # Everything alive now (modules, the compiled fusion, plugins) lives as long as the
        # server: moved out of the collector's sight, a full collection no longer walks it.
        # Full collections are rare in a show (none in 30 s of bench/server.py's load), but
        # one walking the ~125 k start-up objects with Numba loaded stalls 30–60 ms (issue 10).
        gc.collect()
        gc.freeze()
        collect_early = _early_collector()
        start = clock.now()
        trigger.stepped(start)
        min_gap = 1.0 / self.max_output_hz
        try:
            while not self._stop.is_set():
                now = clock.now()
                if duration_s is not None and now - start >= duration_s:
                    break
                due = self._due(min_gap)
                if now < due:
                    if selector.select(min(due - now, 0.1)):
                        self._read(None, 100_000, clock.now() + READ_BUDGET_S)
                        trigger.arrived(clock.now())
                        if (
                            len(self._input)
                            and trigger.frames_at_most(EARLY_INPUT_HZ, now)
                            and clock.now() < self._due(min_gap)
                            and not selector.select(max(0.0, min(EARLY_QUIET_S, self._due(min_gap) - clock.now())))
                        ):
                            # The rest of an instant's frames are on their way: hand the core
                            # what came meanwhile, so that the step that follows the last one
                            # has only that one to take in (issue 10: the 48 skeletons of a
                            # synchronised burst took 0.3–0.5 ms after the burst).
                            self._early += self._take_input()
                    continue
                if trigger.has_data and not (self._early + self._take_input()) and now < trigger.idle_due():
                    # What came was no sensor's frame after all (refused, bad, a late copy):
                    # junk never makes the server send more (SPEC §9).
                    trigger.first_new = None
                    continue
                frame = self.step()
                if on_frame is not None:
                    on_frame(frame)
                collect_early()
        finally:
            gc.unfreeze()
            selector.close()

    def _due(self, min_gap: float) -> float:
        """When the next step is due: the trigger's time, but data steps at most
        ``max_output_hz``. An idle step never delays the next frame's data."""
        if self.trigger.has_data:
            return max(self.trigger.due(), self._last_data_step + min_gap)
        return self.trigger.idle_due()  # while a sensor is active, its frames make the steps

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        """Close the views, fire ``server_stopped``, release the socket. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.host is not None:
                self.host.close()
            if self.hook is not None:
                self.hook.server_stopped(server=self)
        finally:
            self.sock.close()


def _early_collector() -> Callable[[], None]:
    """What runs after each step: the collection that the cyclic collector would make within the
    next few hundred allocations (``GC_EARLY_SHARE``), made now. The generation is the one it
    would collect (CPython: the oldest whose count is past its threshold, a collection counting
    once in the next generation's count), so the older generations are still collected as often
    as before; a collector disabled or without thresholds is left alone."""
    threshold0, threshold1, threshold2 = gc.get_threshold()
    early = int(threshold0 * GC_EARLY_SHARE)
    if not threshold0:
        return lambda: None

    def collect() -> None:
        count0, count1, count2 = gc.get_count()
        if count0 >= early and gc.isenabled():
            gc.collect(2 if count2 > threshold2 else 1 if count1 > threshold1 else 0)

    return collect
