"""``kuatro record`` and ``kuatro replay``: takes to and from the network (SPEC.md §3, §5).

``record`` listens where a server would, checks every message like the server does (bad input
is counted, logged once per kind with its sender, and dropped) and writes the Client→Server
messages to a take, stamped with their capture time; with ``--sensor`` it records in-process
sensors instead, their frames made into the messages ``kuatro client`` would send. ``replay``
sends a take to a server with its original timing, through the ``replay`` sensor and the
ordinary client.
"""

from __future__ import annotations

import argparse
import datetime
import logging
import signal
import socket
import threading
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

from kuatro import hookimpl
from kuatro.client import run_client
from kuatro.clock import Clock, RealClock, VirtualClock
from kuatro.errors import BadInput, ConfigError
from kuatro.registry import Plugins
from kuatro.sensor import Sensor
from kuatro.server.pipeline import TimeMerger
from kuatro.support.validate import destination, host_port, output_file, positive_arg
from kuatro.wire.client import Capture
from kuatro.wire.osc import MAX_PACKET, decode_packet
from kuatro.wire.protocol import ViewRegistration, parse_client_message
from kuatro.wire.take import TakeWriter, typed_args

log = logging.getLogger("kuatro.record")

DEFAULT_LISTEN = "127.0.0.1:7000"
FLOAT_DIGITS = 7  # OSC floats are 32-bit; 7 decimals (0.1 µm) keeps all they hold at stage scale
POLL_S = 0.1  # how often the receive loop looks at the stop flag and flushes


@dataclass
class RecordStats:
    """What a recording received."""

    messages: int = 0  # written to the take
    datagrams: int = 0
    clients: dict[str, None] = field(default_factory=dict)  # in order of first appearance
    bad: Counter[str] = field(default_factory=Counter)  # bad input by kind
    duration_s: float = 0.0  # the take's last t

    def summary(self, path: str) -> str:
        clients = ", ".join(self.clients) or "none"
        text = (
            f"recorded {self.messages} messages from {len(self.clients)} client(s) ({clients}) "
            f"over {self.duration_s:.1f} s to {path}"
        )
        if self.bad:
            kinds = ", ".join(f"{kind} {n}" for kind, n in sorted(self.bad.items()))
            text += f"; bad input dropped: {sum(self.bad.values())} ({kinds})"
        return text


class Recorder:
    """Datagrams → take lines. ``t`` is each message's capture time (its bundle's timetag, else
    its arrival) minus the first message's, never decreasing."""

    def __init__(self, writer: TakeWriter) -> None:
        self.writer = writer
        self.stats = RecordStats()
        self._t0: float | None = None
        self._last_t = 0.0

    def receive(self, data: bytes, sender: str, arrival_t: float) -> None:
        """One datagram from ``sender`` (``host:port``) that arrived at ``arrival_t``."""
        self.stats.datagrams += 1
        try:
            messages = decode_packet(data)
        except BadInput as e:
            self._bad(e, sender)
            return
        for message in messages:
            capture_t = message.timetag if message.timetag is not None else arrival_t
            self.message(message.address, message.args, capture_t, sender)

    def capture(self, capture: Capture, sender: str = "local") -> None:
        """One capture of an in-process sensor: its messages at its timetag, as a client would
        have stamped its bundle."""
        for address, args in capture.messages:
            self.message(address, args, capture.timetag, sender)

    def message(self, address: str, args: tuple[Any, ...], capture_t: float, sender: str) -> None:
        """One Client→Server message captured at ``capture_t``: checked like the server checks
        it, then written (bad input is counted and dropped)."""
        try:
            record = parse_client_message(address, args)
            if isinstance(record, ViewRegistration):
                raise BadInput("view-message", f"{address} is for a server; a take holds what clients send")
        except BadInput as e:
            self._bad(e, sender)
            return
        if self._t0 is None:
            self._t0 = capture_t
        # Two clients' clocks, or a bundle after a bare message, may disagree by a little:
        # a take's lines must not go back in time, so such a message keeps the last t.
        t = max(capture_t - self._t0, self._last_t)
        self._last_t = t
        typed = typed_args(address, args, FLOAT_DIGITS)
        self.writer.write(t, address, typed)
        self.stats.messages += 1
        self.stats.clients.setdefault(str(typed[0]))
        self.stats.duration_s = t

    def _bad(self, error: BadInput, sender: str) -> None:
        self.stats.bad[error.kind] += 1
        if self.stats.bad[error.kind] == 1:
            log.warning(
                "bad input from %s: %s (dropped; further %s input is counted, not logged)", sender, error, error.kind
            )


def record(
    sock: socket.socket,
    writer: TakeWriter,
    clock: Clock,
    *,
    duration_s: float | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> RecordStats:
    """Receive on ``sock`` into ``writer`` until ``duration_s`` has passed on ``clock`` or
    ``should_stop()`` is true (it is checked every ``POLL_S``). Does not close either."""
    recorder = Recorder(writer)
    start = clock.now()
    while not should_stop():
        timeout = POLL_S
        if duration_s is not None:
            remaining = start + duration_s - clock.now()
            if remaining <= 0:
                break
            timeout = min(timeout, remaining)
        sock.settimeout(timeout)
        try:
            data, address = sock.recvfrom(MAX_PACKET + 1)
        except TimeoutError:
            writer.maybe_flush()
            continue
        except OSError as e:  # e.g. ICMP port unreachable reported on the socket: not fatal
            log.debug("receive error: %s", e)
            continue
        recorder.receive(data, f"{address[0]}:{address[1]}", clock.now())
        writer.maybe_flush()
    return recorder.stats


@contextmanager
def _stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM while inside (main thread only; elsewhere never)."""
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous: dict[signal.Signals, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
    except ValueError:  # not the main thread: the caller stops us another way
        pass
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _bind(host: str, port: int) -> socket.socket:
    try:
        info = socket.getaddrinfo(host, port, 0, socket.SOCK_DGRAM)[0]
        sock = socket.socket(info[0], socket.SOCK_DGRAM)
        sock.bind(info[4])
    except OSError as e:
        raise ConfigError(f"--listen {host}:{port}: cannot listen: {e.strerror or e}") from e
    return sock


def record_sensors(
    sensors: list[Sensor],
    writer: TakeWriter,
    clock: Clock,
    *,
    duration_s: float | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> RecordStats:
    """Record in-process ``sensors`` into ``writer``: each capture's messages (SPEC.md §2, as
    ``kuatro client`` would send them) at its timetag, in time order, as they happen on
    ``clock``; until ``duration_s``, every sensor's end or ``should_stop()``. Closes the sensors."""
    recorder = Recorder(writer)
    start = clock.now()
    merger: TimeMerger[Capture] = TimeMerger([s.captures(clock) for s in sensors])
    try:
        while not merger.exhausted and not should_stop():
            t = merger.next_time()
            if duration_s is not None and t - start > duration_s:
                break
            clock.sleep_until(t)
            for capture in merger.pop_due(t):
                recorder.capture(capture)
            writer.maybe_flush()
    finally:
        for sensor in sensors:
            sensor.close()
    return recorder.stats


def _record_sensors(args: argparse.Namespace, plugins: Plugins) -> int:
    sensors: list[Sensor] = []
    for spec in args.sensor:
        sensor = plugins.make_sensor(spec, seed=args.seed)
        if args.fast and sensor.realtime_only:
            raise ConfigError(f"--sensor {spec}: {sensor.name} runs only in real time; drop --fast")
        if any(s.client_id == sensor.client_id for s in sensors):
            raise ConfigError(f"--sensor {spec}: client id {sensor.client_id!r} is taken by an earlier --sensor")
        sensors.append(sensor)
    header = {
        "source": f"kuatro record of {', '.join(args.sensor)}",
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    clock: Clock = VirtualClock(0.0) if args.fast else RealClock()
    with TakeWriter(args.out, header, check=False) as writer, _stop_on_signals() as stop:
        log.info("recording %s to %s%s", ", ".join(args.sensor), args.out, "" if args.fast else " (Ctrl-C to stop)")
        stats = record_sensors(sensors, writer, clock, duration_s=args.duration, should_stop=stop.is_set)
    print(stats.summary(str(args.out)))
    return 0


def run_record(args: argparse.Namespace, plugins: Plugins) -> int:
    output_file(args.out, "--out")  # before any work, whichever way the take is made
    if args.sensor:
        if args.listen is not None:
            raise ConfigError("record: give --sensor (in-process sensors) or --listen (network clients), not both")
        if args.fast and args.duration is None:
            raise ConfigError(
                "record --fast needs --duration: on a virtual clock a sensor that never ends (like simulated) would "
                "record as fast as the machine allows, forever"
            )
        return _record_sensors(args, plugins)
    if args.fast:
        raise ConfigError("record --fast is for --sensor: network clients send in real time")
    host, port = host_port(args.listen or DEFAULT_LISTEN, "--listen", listen=True)
    sock = _bind(host, port)
    bound = sock.getsockname()
    header = {
        "source": f"kuatro record on {bound[0]}:{bound[1]}",
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    try:
        # Ctrl-C is how a recording ends: the handlers are in place before the take is opened.
        with _stop_on_signals() as stop, TakeWriter(args.out, header, check=False) as writer:
            log.info("recording on %s:%d to %s (Ctrl-C to stop)", bound[0], bound[1], args.out)
            if writer.replaces:
                log.warning(
                    "%s exists: it is kept until this recording is complete, then replaced (meanwhile: %s)",
                    args.out,
                    writer.temp_path,
                )
            stats = record(sock, writer, RealClock(), duration_s=args.duration, should_stop=stop.is_set)
            if writer.replaces and stats.messages == 0:
                writer.abort()  # an empty recording does not replace a take
                print(f"{stats.summary(str(args.out))}; nothing was received, so {args.out} is left as it was")
                return 0
    finally:
        sock.close()
    print(stats.summary(str(args.out)) + ("; it replaces the previous take" if writer.replaces else ""))
    return 0


def run_replay(args: argparse.Namespace, plugins: Plugins) -> int:
    server = destination(args.server, "--server")
    sensor = plugins.make_sensor(f"replay:{args.take}", options={"speed": args.speed, "loop": args.loop})

    def on_term(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, on_term)
    except ValueError:  # not the main thread
        previous = None
    log.info("replaying %s to %s:%d at speed %g%s", args.take, *server, args.speed, " in a loop" if args.loop else "")
    try:
        frames = run_client(sensor, server, RealClock(), duration_s=args.duration, key=args.key)
    except KeyboardInterrupt:
        return 0
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    print(f"sent {frames} frames from {args.take} to {server[0]}:{server[1]}")
    return 0


@hookimpl
def register_commands(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser("record", help="record what clients send, as a take")
    p.add_argument("--out", required=True, metavar="TAKE", help="the take to write (*.take.jsonl, or .gz to compress)")
    p.add_argument("--listen", metavar="HOST:PORT", help=f"where clients send (default {DEFAULT_LISTEN})")
    p.add_argument("--duration", type=positive_arg, metavar="SECONDS", help="stop after this long (default: at Ctrl-C)")
    p.add_argument(
        "--sensor",
        action="append",
        default=[],
        metavar="SPEC",
        help="record this sensor in-process instead of listening (repeatable), e.g. simulated:sensors=2,index=0",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed for simulated sensors")
    p.add_argument("--fast", action="store_true", help="with --sensor: a virtual clock, as fast as the machine allows")
    p.set_defaults(handler=run_record)

    p = subparsers.add_parser("replay", help="send a take to a server with its original timing")
    p.add_argument("take", metavar="TAKE", help="a take, or Kinect v2 JSON body frames")
    p.add_argument(
        "--server", default=DEFAULT_LISTEN, metavar="HOST:PORT", help=f"the server (default {DEFAULT_LISTEN})"
    )
    p.add_argument("--speed", type=positive_arg, default=1.0, metavar="X", help="play X times as fast (default 1)")
    p.add_argument("--key", metavar="SECRET", help="the installation key, when the server has one (docs/spec.md §9)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until stopped")
    p.add_argument("--duration", type=positive_arg, metavar="SECONDS", help="stop after this long")
    p.set_defaults(handler=run_replay)
