"""View ``spatial``: places sound in the room from where people are and where gestures happen
(SPEC.md §6).

    --view spatial:speakers=ring8,output=adm-osc,target=127.0.0.1:4001
    --view spatial:speakers=room.yaml,law=vbap,output=iem,target=127.0.0.1:9000
    --view spatial:speakers=quad,output=gains,target=127.0.0.1:9100
    --view spatial:speakers=quad,output=gains,announce=1   # + /kuatro/gains/note, /person, /gone

Sources are the people (their fused SpineBase, from the scene frames) and, under ``perform``, the
piece's notes at the position of the gesture that caused them. The notes of one phrase from one
gesture are one source: it appears with its first note and goes ``note_hold_s`` after its last
note ends. Each source holds an object number from 1 (the lowest free) while it lasts.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kuatro import encode_typed, hookimpl, parse_address
from kuatro.errors import ConfigError
from kuatro.scene import SceneFrame
from kuatro.sound import ControlEvent, NoteEvent, SoundEvent
from kuatro.spatial import VBAP, SpeakerLayout, dbap_gains, load_layout
from kuatro.spatial.outputs import AdmOsc, IemEncoders, Output, RawGains
from kuatro.view import View
from kuatro.wire.udp import UdpSender

log = logging.getLogger("kuatro.view.spatial")

DEFAULT_TARGETS = {"adm-osc": "127.0.0.1:4001", "iem": "127.0.0.1:9000", "gains": "127.0.0.1:9100"}
MAX_OBJECTS = 64  # ADM-OSC renderers and IEM's MultiEncoder take up to 64 objects
MAX_MESSAGES_PER_S = 50  # per object (SPEC §6)
MOVED_M = 1e-4  # a source that moved less than this has not moved
ABSENT_S = 5.0  # a person unseen this long is gone even if no frame said so (the core's own limit)


def parse_point(value: Any, what: str) -> np.ndarray | None:
    """``None``, ``[x, y, z]`` or ``"x:y:z"`` (commas separate the view's options)."""
    if value is None or value == "":
        return None
    parts = value if isinstance(value, (list, tuple)) else str(value).replace(" ", ":").split(":")
    try:
        point = np.array([float(p) for p in parts if p != ""], dtype=np.float64)
    except (TypeError, ValueError):
        point = np.zeros(0)
    if point.shape != (3,) or not np.isfinite(point).all():
        raise ConfigError(f"views.spatial.{what}: expected three numbers X:Y:Z in metres, got {value!r}")
    return point


@dataclass(frozen=True)
class SpatialOptions:
    speakers: str = "quad"  # a preset (stereo, quad, ring8) or a speakers YAML file
    law: str = "dbap"  # dbap | vbap
    rolloff_db: float = 6.0  # DBAP: dB per doubling of distance
    blur_m: float = 0.0  # DBAP: spatial blur, added in quadrature to every distance
    listener: Any = None  # VBAP and IEM directions: X:Y:Z (default: the speakers' centroid)
    sources: str = "both"  # people | notes | both
    output: str = "adm-osc"  # adm-osc | iem | gains
    target: str | None = None  # HOST:PORT (default per output: adm-osc 4001, iem 9000, gains 9100)
    room_m: float = 5.0  # ADM-OSC: the room's half-extent, metres
    encoder: str = "multi"  # iem: multi (MultiEncoder, one input per object) | stereo (object 1)
    note_hold_s: float = 0.5  # a note source lasts this long after its last note ends
    #: gains only: also say what each object is and when it goes (/kuatro/gains/note,
    #: /kuatro/gains/person, /kuatro/gains/gone), so that a patch can release a note's voice
    announce: bool = False

    def __post_init__(self) -> None:
        choices = {
            "law": ("dbap", "vbap"),
            "sources": ("people", "notes", "both"),
            "output": tuple(DEFAULT_TARGETS),
            "encoder": ("multi", "stereo"),
        }
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ValueError(f"{key}: expected one of {', '.join(allowed)}, got {getattr(self, key)!r}")
        for key in ("rolloff_db", "room_m"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key}: expected a positive number, got {getattr(self, key)!r}")
        if not self.blur_m >= 0 or not self.note_hold_s >= 0:
            raise ValueError("blur_m and note_hold_s: expected numbers >= 0")
        if self.announce and self.output != "gains":
            raise ValueError(
                f"announce: only output=gains announces its objects (output={self.output} has its own mute)"
            )


@dataclass
class _Source:
    obj: int
    position: np.ndarray
    gains: np.ndarray
    until: float = np.inf  # notes: when it goes
    seen: float = 0.0  # people: when last in a frame
    sent_position: np.ndarray | None = None
    pending: bool = True  # a move not yet sent (rate limit)


class SpatialView(View):
    """Sends where each source is (ADM-OSC, IEM) or its gains over the speakers (``gains``).
    ``layout`` is the speaker layout (the monitor draws it); ``pan(positions)`` the gains."""

    name = "spatial"
    description = "spatial sound: people and notes placed on speakers (ADM-OSC, IEM encoders, DBAP/VBAP gains)"
    Options = SpatialOptions
    accepts_sound = True
    accepts_scene = True

    def __init__(self, argument: str | None = None, options: Any = None, *, base: Path | None = None) -> None:
        super().__init__(argument, options)
        o = self.options
        self.layout: SpeakerLayout = load_layout(o.speakers, base)
        self.listener = parse_point(o.listener, "listener")
        self._vbap = VBAP(self.layout.positions, self.listener) if o.law == "vbap" else None
        self.target = parse_address(o.target or DEFAULT_TARGETS[o.output], what="views.spatial.target")
        listener = self.listener if self.listener is not None else self.layout.centroid
        self.output: Output = (
            AdmOsc(o.room_m)
            if o.output == "adm-osc"
            else IemEncoders(listener, o.encoder)
            if o.output == "iem"
            else RawGains(len(self.layout))
        )
        self.people: dict[int, _Source] = {}
        self.notes: dict[tuple[str, tuple[float, float, float]], _Source] = {}
        self._free: list[int] = []
        self._next = 1
        self._sent: dict[int, deque[float]] = {}  # object → times of its recent messages
        self.dropped_sources = 0
        self._sender: UdpSender | None = None

    # ------------------------------------------------------------------ panning

    def pan(self, positions: np.ndarray) -> np.ndarray:
        """Gains ``(S, N)`` of positions ``(S, 3)`` over the layout's speakers, by the law."""
        if self._vbap is not None:
            return self._vbap.gains(positions)
        return dbap_gains(
            positions, self.layout.positions, rolloff_db=self.options.rolloff_db, blur_m=self.options.blur_m
        )

    def snapshot(self) -> dict[str, Any]:
        """What the view is doing, as JSON-ready data (the monitor draws it): the speakers and
        every source with its object number, place and gains."""
        sources = [
            {
                "object": s.obj,
                "kind": "person",
                "person": uid,
                "position": s.position.tolist(),
                "gains": s.gains.tolist(),
            }
            for uid, s in self.people.items()
        ] + [
            {
                "object": s.obj,
                "kind": "note",
                "source": key[0],
                "position": s.position.tolist(),
                "gains": s.gains.tolist(),
            }
            for key, s in self.notes.items()
        ]
        return {
            **self.layout.to_dict(),
            "law": self.options.law,
            "output": self.options.output,
            "sources": sorted(sources, key=lambda d: d["object"]),
        }

    # ------------------------------------------------------------------ life

    def open(self) -> None:
        self._sender = UdpSender(self.target)

    def close(self) -> None:
        if self._sender is None:
            return
        for key in list(self.people):
            self._go(self.people.pop(key), 0.0)
        for key in list(self.notes):
            self._go(self.notes.pop(key), 0.0)
        self._sender.close()
        self._sender = None

    def _update(self, frame: SceneFrame) -> None:
        if self.options.sources == "notes":
            return
        t = frame.t
        ids = frame.user_ids.tolist()
        # A person hidden from every sensor for a moment keeps their object (no mute, no new
        # number): they go when the core reports them lost, or after ABSENT_S unseen.
        for uid in [
            u for u, s in self.people.items() if u in frame.lost_users or (u not in ids and t - s.seen > ABSENT_S)
        ]:
            self._go(self.people.pop(uid), t)
        if not ids:
            return
        spine = frame.positions[:, 0, :]  # SpineBase, the person's place on the stage
        ok = np.isfinite(spine).all(axis=1)
        if not ok.any():
            return
        rows = np.flatnonzero(ok)
        gains = self.pan(spine[rows])
        for k, row in enumerate(rows.tolist()):
            uid = ids[row]
            source = self.people.get(uid)
            if source is None:
                obj = self._allocate()
                if obj is None:
                    continue
                source = self.people[uid] = _Source(obj, spine[row], gains[k], seen=t)
                self._announce(obj, "person", uid, t)
                self._appear(source, t)
                continue
            source.position, source.gains, source.seen = spine[row], gains[k], t
            if source.sent_position is None or np.abs(source.position - source.sent_position).max() > MOVED_M:
                source.pending = True
        self._flush(t)

    def _play(self, event: SoundEvent) -> None:
        if isinstance(event, ControlEvent) and event.kind == "release":
            # A held note let go: its source fades as any note's does, from now.
            for key, source in self.notes.items():
                if key[0] == event.name:
                    source.until = min(source.until, event.t + self.options.note_hold_s)
            return
        if self.options.sources == "people" or not isinstance(event, NoteEvent) or event.position is None:
            return
        t = event.t
        self._expire(t)
        key = (event.source, tuple(float(c) for c in event.position))
        end = t + event.duration_s + self.options.note_hold_s
        source = self.notes.get(key)
        if source is not None:
            source.until = max(source.until, end)
            self._announce(source.obj, "note", event, t)
            return
        position = np.asarray(event.position, dtype=np.float64)
        if not np.isfinite(position).all():
            return
        obj = self._allocate()
        if obj is None:
            return
        source = self.notes[key] = _Source(obj, position, self.pan(position[None, :])[0], until=end)
        self._announce(obj, "note", event, t)
        self._appear(source, t)

    def _tick(self, t: float) -> None:
        self._expire(t)
        self._flush(t)

    def _expire(self, t: float) -> None:
        for key in [k for k, s in self.notes.items() if s.until <= t]:
            self._go(self.notes.pop(key), t)

    # ------------------------------------------------------------------ objects and sending

    def _allocate(self) -> int | None:
        if self._free:
            self._free.sort()
            return self._free.pop(0)
        if self._next > MAX_OBJECTS:
            self.dropped_sources += 1
            if self.dropped_sources == 1:
                log.warning(
                    "spatial: more than %d sources at once; the newest go unplaced (counting them)", MAX_OBJECTS
                )
            return None
        self._next += 1
        return self._next - 1

    def _appear(self, source: _Source, t: float) -> None:
        self._send(source.obj, self.output.appear(source.obj, source.position, source.gains), t)
        source.sent_position = source.position.copy()
        source.pending = False

    def _announce(self, obj: int, kind: str, what: Any, t: float) -> None:
        """``announce=1``: which note (or person) object ``obj`` carries, before its gains."""
        if not self.options.announce:
            return
        if kind == "note":
            e = what
            self._send(
                obj,
                [
                    encode_typed(
                        "/kuatro/gains/note", "iiifi", [obj, e.pitch, e.velocity, float(e.duration_s), e.channel]
                    )
                ],
                t,
            )
        else:
            self._send(obj, [encode_typed("/kuatro/gains/person", "ii", [obj, int(what)])], t)

    def _go(self, source: _Source, t: float) -> None:
        if self.options.announce:
            self._send(source.obj, [encode_typed("/kuatro/gains/gone", "i", [source.obj])], t)
        self._send(source.obj, self.output.go(source.obj), t)
        self._free.append(source.obj)

    def _flush(self, t: float) -> None:
        """Send the moves that the rate limit allows: at most ``MAX_MESSAGES_PER_S`` messages
        in any second per object, leaving room for a go and a new appearance (4 messages)."""
        budget = MAX_MESSAGES_PER_S - 4 - self.output.messages_per_move
        for source in (*self.people.values(), *self.notes.values()):
            if not source.pending:
                continue
            times = self._sent.get(source.obj) if self.output.rate_limited else None
            if times:
                while times and times[0] <= t - 1.0:
                    times.popleft()
                if len(times) > budget or (times and t - times[-1] < 1.0 / MAX_MESSAGES_PER_S - 1e-9):
                    continue
            self._send(source.obj, self.output.move(source.obj, source.position, source.gains), t)
            source.sent_position = source.position.copy()
            source.pending = False

    def _send(self, obj: int, datagrams: list[bytes], t: float) -> None:
        if self._sender is None or not datagrams:
            return
        for data in datagrams:
            self._sender.send(data)
        if self.output.rate_limited:
            times = self._sent.setdefault(obj, deque(maxlen=2 * MAX_MESSAGES_PER_S))
            times.extend([t] * len(datagrams))


@hookimpl
def register_views(register: Any) -> None:
    register(SpatialView)
