"""The ``replay`` sensor: plays a recording as if its sensors were live.

``--sensor replay:PATH`` plays a take (SPEC.md §3; any number of sensors, each line keeping its
own client_id) or a file of Kinect v2 JSON body frames from the Node ``kinect2`` module or
Kinectron (one sensor, 30 fps, told apart from a take by its content). Timing follows the
recording relative to ``clock.now()`` at start, divided by ``speed``; under a ``VirtualClock``
the same code runs as fast as the machine allows.

A take holds wire messages, and ``captures`` (``kuatro replay``, ``kuatro client``) sends them
as they are, /newUser centres and all (SPEC.md §3); ``frames`` (the in-process pipeline) gives
the same skeletons as body frames, one per client and instant. Kinect JSON frames are body
frames to begin with: their messages come from ``kuatro.wire.client`` like a live Kinect's.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping
from contextlib import closing
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from kuatro import hookimpl
from kuatro.bodyframe import BodyFrame
from kuatro.clock import Clock
from kuatro.errors import ConfigError, TakeError
from kuatro.plugins.sensors.kinect2_frames import (
    Kinect2Tracker,
    bodies_from_json_frame,
    frames_from_json,
    looks_like_kinect_json,
)
from kuatro.sensor import Sensor
from kuatro.skeleton import HANDS, N_JOINTS, HandState
from kuatro.wire.client import Capture, announce_centre
from kuatro.wire.protocol import Joints, Message, parse_client_message
from kuatro.wire.take import GZIP_MAGIC, Take, TakeLine, read_take

Item = TypeVar("Item", BodyFrame, Capture)
Pass = Callable[[float, float, float, dict[str, float]], Generator[Item, None, "float | None"]]


@dataclasses.dataclass(frozen=True)
class ReplayOptions:
    """``path``: the take or Kinect JSON file; ``speed``: 2 plays twice as fast; ``loop``: start
    again after the end; ``fps``: the frame rate of Kinect JSON frames (they carry no times),
    also the pause between two passes of a loop."""

    path: str = ""
    speed: float = 1.0
    loop: bool = False
    fps: float = 30.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be a number > 0, got {self.speed}")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be a number > 0, got {self.fps}")


REGISTER_EVERY_S = 2.0  # as often as kuatro.client re-registers a live sensor


def _head(path: Path) -> bytes:
    """The first bytes of the file's content (decompressed when it is gzip)."""
    try:
        with open(path, "rb") as f:
            start = f.read(2)
            f.seek(0)
            stream = gzip.GzipFile(fileobj=f) if start == GZIP_MAGIC else f
            try:
                return stream.read(64)
            except (OSError, EOFError) as e:
                raise TakeError(f"{path}: corrupt gzip data: {e}") from e
    except OSError as e:
        raise TakeError(f"{path}: cannot read: {e.strerror or e}") from e


def _load_kinect_frames(path: Path) -> list[Any]:
    """The frames of a Kinect JSON file, each checked; raises ``TakeError`` naming the frame."""
    try:
        with open(path, "rb") as f:
            gz = f.read(2) == GZIP_MAGIC
        with gzip.open(path, "rb") if gz else open(path, "rb") as f:
            data = json.load(f)
    except (OSError, EOFError) as e:
        raise TakeError(f"{path}: cannot read: {e}") from e
    except (ValueError, RecursionError) as e:
        raise TakeError(f"{path}: not valid JSON ({e})") from e
    try:
        frames = frames_from_json(data)
    except ValueError as e:
        raise TakeError(f"{path}: {e}") from e
    for number, frame in enumerate(frames, 1):
        try:
            bodies_from_json_frame(frame)
        except ValueError as e:
            raise TakeError(f"{path}: frame {number}: {e}") from e
    return frames


def _stem(path: Path) -> str:
    name = path.name
    for suffix in (".gz", ".json"):
        name = name.removesuffix(suffix)
    return name or "kinect2"


class ReplaySensor(Sensor):
    """Plays a take or Kinect v2 JSON body frames (``--sensor replay:PATH``)."""

    name = "replay"
    description = "plays a take (or Kinect v2 JSON body frames) with its original timing"
    sensor_type = "replay"
    Options = ReplayOptions

    def __init__(
        self,
        argument: str | None = None,
        options: Mapping[str, Any] | None = None,
        *,
        client_id: str | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(argument, options, client_id=client_id, seed=seed)
        if not self.options.path:
            raise ConfigError("sensor replay needs a file: --sensor replay:PATH (a take or Kinect v2 JSON frames)")
        self.path = Path(self.options.path)
        self.take: Take | None = None
        self._sensor_types: dict[str, str] = {}  # client → the type its take's /registerDevice gave
        self.kinect_frames: list[Any] | None = None
        if looks_like_kinect_json(_head(self.path)):
            self.kinect_frames = _load_kinect_frames(self.path)
            self.client_id = client_id or _stem(self.path)
        else:
            self.take = read_take(self.path)
            # A take's lines keep their own client ids. The sensor speaks for the first of them,
            # so that whoever re-sends ``register_message()`` registers a real client.
            with closing(self.take.lines()) as lines:
                first = next(lines, None)
            if first is not None:
                self.client_id = first.client_id
                if first.address == "/registerDevice":
                    self._take_sensor_type = str(first.args[1])

    _take_sensor_type = ""

    def device_type(self, client_id: str) -> str:
        if self.kinect_frames is not None:
            return "kinect2"
        if client_id in self._sensor_types:
            return self._sensor_types[client_id]
        if client_id == self.client_id and self._take_sensor_type:
            return self._take_sensor_type
        return self.sensor_type

    def _parse_argument(self, argument: str | None) -> dict[str, Any]:
        # The argument is a path, which may hold ',' and '='; options come from the config.
        return {"path": argument} if argument else {}

    def _frames(self, clock: Clock) -> Iterator[BodyFrame]:
        return self._passes(clock, self._kinect_pass if self.kinect_frames is not None else self._take_frame_pass)

    def _captures(self, clock: Clock) -> Iterator[Capture]:
        if self.kinect_frames is not None:
            return super()._captures(clock)
        return self._passes(clock, self._take_pass)

    def _passes(self, clock: Clock, one_pass: Pass[Item]) -> Iterator[Item]:
        """``one_pass`` again and again while looping; its last argument keeps state between
        passes (when each client last registered)."""
        start = clock.now()
        speed = self.options.speed
        registered: dict[str, float] = {}  # client → when it last registered (run time)
        offset_s = 0.0  # take time at which the current pass starts
        while True:
            last_s = yield from one_pass(start, offset_s, speed, registered)
            if not self.options.loop or last_s is None:
                return  # an empty recording has nothing to repeat
            offset_s += last_s + 1.0 / self.options.fps

    # -------------------------------------------------------------------------- takes

    def _take_pass(
        self, start: float, offset_s: float, speed: float, registered: dict[str, float]
    ) -> Generator[Capture, None, float | None]:
        """One pass over the take; returns the last line's t, or None for an empty take."""
        assert self.take is not None
        active: dict[str, dict[int, None]] = {}  # client → users seen and not lost, this pass
        last_t: float | None = None
        for group in _instants(self.take):
            yield from self._captures_at(group, start, offset_s, speed, registered, active)
            last_t = group[0].t
        if last_t is not None:
            # Users still present when the take ends leave, so a loop (or the server) starts clean.
            t = start + (offset_s + last_t) / speed
            for client, users in active.items():
                if users:
                    yield Capture(t, tuple(("/lostUser", (client, user)) for user in users), stamp=t)
        return last_t

    def _captures_at(
        self,
        lines: list[TakeLine],
        start: float,
        offset_s: float,
        speed: float,
        registered: dict[str, float],
        active: dict[str, dict[int, None]],
    ) -> Iterator[Capture]:
        """The lines that share one ``t``: one Capture per client, in order of appearance."""
        by_client: dict[str, list[Message]] = {}
        for line in lines:
            by_client.setdefault(line.client_id, []).append((line.address, line.args))
        t = start + (offset_s + lines[0].t) / speed
        for client, messages in by_client.items():
            out: list[Message] = []
            for address, args in messages:
                if address == "/registerDevice":
                    registered[client] = t
                    self._sensor_types[client] = str(args[1])
            # UDP may lose a registration, and a server drops what an unregistered client sends;
            # every client of the take is re-registered now and then, as a live client would be.
            if t - registered.get(client, -math.inf) >= REGISTER_EVERY_S:
                registered[client] = t
                out.append(("/registerDevice", (client, self._sensor_types.get(client, self.sensor_type))))
            users = active.setdefault(client, {})
            for address, args in messages:
                if address == "/newUser":
                    users[args[1]] = None
                elif address == "/lostUser":
                    users.pop(args[1], None)
                elif address == "/jointCoordinates" and args[1] not in users:
                    # A take cut from a longer recording may start mid-scene: announce the user.
                    users[args[1]] = None
                    out.append(_new_user(address, args))
                out.append((address, args))
            yield Capture(t, tuple(out), stamp=t)

    def _take_frame_pass(
        self, start: float, offset_s: float, speed: float, registered: dict[str, float]
    ) -> Generator[BodyFrame, None, float | None]:
        """One pass over the take as body frames: per instant, one frame per client that has
        lines then, holding every user it has announced and not lost (those without a skeleton
        at that instant report no joint). Returns the last line's t."""
        assert self.take is not None
        active: dict[str, dict[int, None]] = {}  # client → users seen and not lost, this pass
        hands: dict[tuple[str, int], list[int]] = {}  # (client, user) → the last hand states
        last_t: float | None = None
        for group in _instants(self.take):
            yield from self._frames_at(group, start, offset_s, speed, active, hands)
            last_t = group[0].t
        if last_t is not None:
            t = start + (offset_s + last_t) / speed
            for client, users in active.items():
                if users:
                    yield BodyFrame.empty(t, stamp=t, client_id=client)
        return last_t

    def _frames_at(
        self,
        lines: list[TakeLine],
        start: float,
        offset_s: float,
        speed: float,
        active: dict[str, dict[int, None]],
        hands: dict[tuple[str, int], list[int]],
    ) -> Iterator[BodyFrame]:
        """The lines that share one ``t``: one frame per client, in order of appearance."""
        t = start + (offset_s + lines[0].t) / speed
        by_client: dict[str, list[TakeLine]] = {}
        for line in lines:
            by_client.setdefault(line.client_id, []).append(line)
        for client, client_lines in by_client.items():
            users = active.setdefault(client, {})
            skeletons: dict[int, Joints] = {}
            for line in client_lines:
                address, args = line.address, line.args
                if address == "/registerDevice":
                    self._sensor_types[client] = str(args[1])
                elif address == "/newUser":
                    users[args[1]] = None
                elif address == "/lostUser":
                    users.pop(args[1], None)
                    hands.pop((client, args[1]), None)
                elif address == "/jointCoordinates":
                    users[args[1]] = None
                    record = parse_client_message(address, args)
                    assert isinstance(record, Joints)
                    skeletons[record.user_id] = record
                elif address == "/handState":
                    state = hands.setdefault((client, args[1]), [int(HandState.UNKNOWN)] * 2)
                    state[HANDS.index(args[2])] = int(HandState.parse(args[3]))
            ids = list(users)
            positions = np.full((len(ids), N_JOINTS, 3), np.nan)
            confidence = np.zeros((len(ids), N_JOINTS))
            for row, uid in enumerate(ids):
                if uid in skeletons:
                    positions[row], confidence[row] = skeletons[uid].positions, skeletons[uid].confidence
            frame_hands = [hands.get((client, uid), [int(HandState.UNKNOWN)] * 2) for uid in ids]
            yield BodyFrame.of(t, ids, positions, confidence, frame_hands, stamp=t, client_id=client)

    # -------------------------------------------------------------------- Kinect JSON

    def _kinect_pass(
        self, start: float, offset_s: float, speed: float, registered: dict[str, float]
    ) -> Generator[BodyFrame, None, float | None]:
        """One pass over the Kinect JSON frames at ``fps``; returns the last frame's time. At
        the end everyone leaves, so that a loop starts clean."""
        assert self.kinect_frames is not None
        tracker = Kinect2Tracker()
        period_s = 1.0 / self.options.fps
        last_s: float | None = None
        for k, frame in enumerate(self.kinect_frames):
            last_s = k * period_s
            t = start + (offset_s + last_s) / speed
            yield tracker.frame(bodies_from_json_frame(frame), t, stamp=t)
        if last_s is not None and tracker.users:
            t = start + (offset_s + last_s) / speed
            yield BodyFrame.empty(t, stamp=t)
        return last_s


def _instants(lines: Iterable[TakeLine]) -> Iterator[list[TakeLine]]:
    """Consecutive runs of ``lines`` that share one ``t`` (a take is in time order)."""
    group: list[TakeLine] = []
    for line in lines:
        if group and line.t != group[0].t:
            yield group
            group = []
        group.append(line)
    if group:
        yield group


def _new_user(address: str, args: tuple[Any, ...]) -> Message:
    """``/newUser`` for the body of a ``/jointCoordinates`` message, at its centre."""
    record = parse_client_message(address, args)
    assert isinstance(record, Joints)
    return ("/newUser", (record.client_id, record.user_id, *announce_centre(record.positions, record.confidence)))


@hookimpl
def register_sensors(register: Any) -> None:
    register(ReplaySensor)
