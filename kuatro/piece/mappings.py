"""``mappings:`` of an installation file (SPEC.md §12): the dancers to MIDI, OSC and DMX with a
piece's ``control()`` semantics, no piece needed.

```yaml
mappings:
  - {source: "height(HandRight, who=0)", range: [0.8, 2.1], cc: 1, channel: 0}
  - {source: "distance(person(0), person(1))", range: [0.5, 3.0], osc: spread}
  - {source: "quantity_of_motion(who=0)", range: [0.05, 0.8], dmx: 1, universe: 0}
```

A mapping is the piece's own ``Control`` (``kuatro.piece.controls``) reading the piece's own
``Source`` (``kuatro.piece.sources``): the same range, curve, ``smooth_s`` and ``rate_hz``. The
``source`` is written as in a piece (``height("HandRight", who=1)``); joint names, axes and
sides may go without quotes. Destinations: ``cc: N`` (a control change) or ``bend: SEMITONES``
(pitch bend), on ``channel`` 0…15, to the ``midi`` view; ``aftertouch: true``; ``osc: NAME`` to
every ``osc`` view as ``/kuatro/control [s name, f value]`` (value 0…1); ``dmx: CHANNEL``
(1…512) on ``universe`` (0 first) to the lights views (``artnet``, ``sacn``), value 0…255.

``MappingView`` runs them: a view the command adds to its host, which reads every frame and
hands each change to the host's ``play`` (so each destination view is guarded as always).
"""

from __future__ import annotations

import ast
import inspect
import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from kuatro.errors import ConfigError, KuatroError
from kuatro.piece.controls import CURVES, Control
from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import MotionTracker
from kuatro.piece.sources import (
    Contraction,
    Distance,
    HandStateSource,
    Point,
    Position,
    QuantityOfMotion,
    Source,
    Speed,
)
from kuatro.piece.where import Where, did_you_mean
from kuatro.scene import SceneFrame
from kuatro.sound import ControlEvent, SoundEvent
from kuatro.view import View

log = logging.getLogger("kuatro.mappings")

DESTINATIONS = ("cc", "bend", "aftertouch", "osc", "dmx")
KEYS = ("source", *DESTINATIONS, "channel", "universe", "range", "curve", "smooth_s", "rate_hz", "name")
DMX_CHANNELS = 512


# -- sources, as text -------------------------------------------------------------------------


def _who(who: Any, where: Where) -> int:
    if isinstance(who, bool) or not isinstance(who, int) or who < 0:
        raise where.error(f"who= is a person's number in order of entry (0, 1, ...), got {who!r}")
    return who


def _height(where: Where, name: str, *, who: int = 0) -> Source:
    return Position(name, "y", who=who, where=where)


def _position(where: Where, name: str, axis: str = "y", *, who: int = 0) -> Source:
    return Position(name, axis, who=who, where=where)


def _distance(where: Where, a: Point, b: Point) -> Source:
    return Distance(a, b, where=where)


def _speed(where: Where, name: str = "SpineMid", *, who: int = 0) -> Source:
    return Speed(name, who=who, where=where)


def _quantity_of_motion(where: Where, *, who: int = 0) -> Source:
    return QuantityOfMotion(who=who, where=where)


def _contraction(where: Where, *, who: int = 0) -> Source:
    return Contraction(who=who, where=where)


def _hand_closure(where: Where, side: str = "right", *, who: int = 0) -> Source:
    return HandStateSource(side, who=who, where=where)


def _person(where: Where, who: int = 0) -> Point:
    return Point(_who(who, where), None, where)


def _joint(where: Where, name: str, who: int = 0) -> Point:
    return Point(_who(who, where), resolve_joint(name, where), where)


#: What a ``source:`` may call: the sources of docs/pieces.md and the points of ``distance``.
SOURCES: dict[str, Callable[..., Source]] = {
    "height": _height,
    "position": _position,
    "distance": _distance,
    "speed": _speed,
    "quantity_of_motion": _quantity_of_motion,
    "contraction": _contraction,
    "hand_closure": _hand_closure,
}
POINTS: dict[str, Callable[..., Point]] = {"person": _person, "joint": _joint}


def parse_source(text: Any, where: Where) -> Source:
    """A source written as in a piece (``"height(HandRight, who=0)"``) → the ``Source``.
    Only the calls of ``SOURCES`` (and ``person``/``joint`` inside ``distance``) and plain
    values are read: nothing is evaluated.

    :raises ConfigError: "file:line: mappings: ..." naming what is wrong, with a did-you-mean.
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(
            f'{where}: mappings: source: expected a source such as "height(HandRight, who=0)", got {text!r}'
        )
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError as e:
        raise ConfigError(f"{where}: mappings: source {text!r}: cannot read it ({e.msg})") from None
    try:
        value = _node(tree, where, text, SOURCES)
    except ConfigError:
        raise
    except KuatroError as e:  # a source's own check (joint, axis, who): one line at the file's line
        message = str(e).removeprefix(f"{where}: ")
        raise ConfigError(f"{where}: mappings: source {text!r}: {message}") from None
    if not isinstance(value, Source):
        raise ConfigError(
            f"{where}: mappings: source {text!r}: expected a call such as height(HandRight), got a plain value"
        )
    return value


def _node(node: ast.AST, where: Where, text: str, allowed: dict[str, Callable[..., Any]]) -> Any:
    if isinstance(node, ast.Constant) and isinstance(node.value, (str, int, float)):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) and isinstance(node.operand, ast.Constant):
        return -node.operand.value  # type: ignore[operator]
    if isinstance(node, ast.Name):
        return node.id  # a bare word: a joint name, an axis, a side
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
        name = node.func.id
        if name not in allowed:
            if name in POINTS:
                raise ConfigError(
                    f"{where}: mappings: source {text!r}: {name}() is a point for distance(), not a source"
                )
            choices = sorted(allowed)
            hint = did_you_mean(name, choices) or f" (sources: {', '.join(choices)})"
            raise ConfigError(f"{where}: mappings: source {text!r}: unknown source {name!r}{hint}")
        builder = allowed[name]
        inner = {**POINTS} if name == "distance" else {}
        args = [_node(a, where, text, inner) for a in node.args]
        kwargs: dict[str, Any] = {}
        params = [p for p in inspect.signature(builder).parameters if p != "where"]
        for kw in node.keywords:
            if kw.arg is None or kw.arg not in params:
                hint = did_you_mean(str(kw.arg), params) or f" ({name} takes {', '.join(params) or 'nothing'})"
                raise ConfigError(f"{where}: mappings: source {text!r}: {name}() has no option {kw.arg!r}{hint}")
            kwargs[kw.arg] = _node(kw.value, where, text, inner)
        try:
            inspect.signature(builder).bind(where, *args, **kwargs)
        except TypeError as e:
            raise ConfigError(f"{where}: mappings: source {text!r}: {name}(): {e}") from None
        return builder(where, *args, **kwargs)
    raise ConfigError(
        f"{where}: mappings: source {text!r}: cannot read {ast.unparse(node)!r} (a call, a name or a number)"
    )


# -- one mapping ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MappedControl(ControlEvent):
    """A change of an installation's mapping (not a piece's): every ``osc`` view sends the
    ``osc`` ones, whether or not it sends a piece's events."""

    @classmethod
    def of(cls, event: ControlEvent) -> MappedControl:
        return cls(
            t=event.t,
            value=event.value,
            control=event.control,
            channel=event.channel,
            name=event.name,
            kind=event.kind,
            level=event.level,
        )


class DmxControl(Control):
    """A ``Control`` whose destination is a DMX channel: the level 0…1 as a byte 0…255, sent
    when the byte changes (at most ``rate_hz`` a second, as every control)."""

    def __init__(self, *, dmx: int, universe: int, name: str | None, where: Where, **shaping: Any) -> None:
        super().__init__(
            osc=name or f"dmx{universe}.{dmx}", name=name or f"dmx{universe}.{dmx}", where=where, **shaping
        )
        self.kind = "dmx"
        self.cc, self.channel = dmx, universe  # ControlEvent's control and channel: DMX channel, universe

    def _data(self, level: float) -> tuple[int, float]:
        return round(level * 255), level


@dataclass
class MappingSpec:
    """One item of ``mappings:`` as written: its values and the file and line of each key."""

    values: dict[str, Any]
    where: Where
    lines: dict[str, int] = field(default_factory=dict)

    @classmethod
    def of(cls, entry: Any) -> MappingSpec:
        """From an installation file's ``MappingEntry`` (``kuatro.server.installation``)."""
        if isinstance(entry, MappingSpec):
            return entry
        return cls(dict(entry.values), Where(entry.file, entry.line), dict(entry.lines))

    def at(self, key: str) -> Where:
        line = self.lines.get(key)
        return Where(self.where.file, line) if line else self.where


def build_mapping(spec: MappingSpec) -> Control:
    """The ``Control`` of one ``mappings:`` item.

    :raises ConfigError: "file:line: mappings: ..." for an unknown key (with did-you-mean), no
        or two destinations, a wrong source or a value out of range.
    """
    v = spec.values
    for key in v:
        if key not in KEYS:
            raise ConfigError(
                f"{spec.at(key)}: mappings: unknown key {key!r}{did_you_mean(str(key), KEYS)}; keys: {', '.join(KEYS)}"
            )
    if "source" not in v:
        raise ConfigError(
            f'{spec.where}: mappings: each mapping needs a source:, e.g. source: "height(HandRight, who=0)"'
        )
    chosen = [d for d in DESTINATIONS if d in v]
    if len(chosen) != 1:
        raise ConfigError(
            f"{spec.where}: mappings: each mapping sends to exactly one of {', '.join(DESTINATIONS)}, "
            f"got {', '.join(chosen) if chosen else 'none'}"
        )
    source = parse_source(v["source"], spec.at("source"))
    shaping: dict[str, Any] = {"source": source}
    for key in ("range", "curve", "smooth_s", "rate_hz"):
        if key in v:
            shaping[key] = tuple(v[key]) if key == "range" and isinstance(v[key], list) else v[key]
    if isinstance(shaping.get("curve"), str) and shaping["curve"] not in CURVES:
        curve = shaping["curve"]
        raise ConfigError(
            f"{spec.at('curve')}: mappings: curve is one of {', '.join(CURVES)} or an exponent, got "
            f"{curve!r}{did_you_mean(curve, CURVES)}"
        )
    destination = chosen[0]
    misplaced = [k for k in ("channel",) if k in v and destination in ("osc", "dmx")] + [
        k for k in ("universe",) if k in v and destination != "dmx"
    ]
    if misplaced:
        raise ConfigError(
            f"{spec.at(misplaced[0])}: mappings: {misplaced[0]}: is for "
            f"{'dmx' if misplaced[0] == 'universe' else 'cc, bend and aftertouch'} mappings"
        )
    where = spec.at(destination)
    try:
        if destination == "dmx":
            channel = v["dmx"]
            if isinstance(channel, bool) or not isinstance(channel, int) or not 1 <= channel <= DMX_CHANNELS:
                raise ConfigError(f"{where}: mappings: dmx is a DMX channel 1…{DMX_CHANNELS}, got {channel!r}")
            universe = v.get("universe", 0)
            if isinstance(universe, bool) or not isinstance(universe, int) or not 0 <= universe <= 32767:
                raise ConfigError(f"{spec.at('universe')}: mappings: universe is 0…32767, got {universe!r}")
            return DmxControl(dmx=channel, universe=universe, name=v.get("name"), where=where, **shaping)
        kwargs: dict[str, Any] = {destination: v[destination]}
        if destination == "aftertouch" and v["aftertouch"] is not True:
            raise ConfigError(f"{where}: mappings: aftertouch: true, or leave it out")
        return Control(**kwargs, channel=v.get("channel", 0), name=v.get("name"), where=where, **shaping)
    except ConfigError:
        raise
    except KuatroError as e:  # Control's own checks, already "file:line: ..."
        raise ConfigError(f"{where}: mappings: {str(e).removeprefix(f'{where}: ')}") from None


def build_mappings(specs: Iterable[Any]) -> list[Control]:
    """Every mapping of ``specs`` (``MappingSpec``s or the installation's entries; the first
    error raises)."""
    return [build_mapping(MappingSpec.of(s)) for s in specs]


# -- running them -----------------------------------------------------------------------------


class MappingView(View):
    """Runs an installation's mappings: each frame, each mapping's change (if any) goes to
    ``emit`` (the host's ``play``: the ``midi`` view plays cc/bend, every ``osc`` view sends
    ``osc``, the lights views send ``dmx``). The command sets ``emit`` once the host exists."""

    name = "mappings"
    description = "the installation's mappings: (SPEC §12)"
    accepts_scene = True
    accepts_sound = False

    def __init__(self, controls: Sequence[Control], emit: Callable[[SoundEvent], None] | None = None) -> None:
        super().__init__()
        self.controls = list(controls)
        self.emit = emit
        self.sent = 0
        self._tracker = MotionTracker()

    def dmx_channels(self) -> list[tuple[int, int]]:
        """``(universe, channel)`` of every dmx mapping: the lights views send these universes
        from the start, and at least once a second."""
        return [(c.channel, int(c.cc or 1)) for c in self.controls if c.kind == "dmx"]

    def osc_names(self) -> list[str]:
        """The names of the osc mappings: an ``osc`` view listens for them when there are any."""
        return [c.name for c in self.controls if c.kind == "osc"]

    def kinds(self) -> set[str]:
        return {c.kind for c in self.controls}

    def open(self) -> None:
        for c in self.controls:
            c.reset()
        self._tracker = MotionTracker()

    def _update(self, frame: SceneFrame) -> None:
        motion = self._tracker.update(frame)
        for control in self.controls:
            event = control.step(motion)
            if event is not None and self.emit is not None:
                self.sent += 1
                self.emit(MappedControl.of(event))

    def describe(self) -> str:
        return "; ".join(f"{c.follow.source.describe()} → {_destination(c)}" for c in self.controls)


def _destination(c: Control) -> str:
    if c.kind == "dmx":
        return f"dmx {c.cc} universe {c.channel}"
    if c.kind == "osc":
        return f"osc {c.name}"
    if c.kind == "midi":
        return f"cc {c.cc} channel {c.channel}"
    return f"{c.kind} channel {c.channel}"


def mapping_view(specs: Sequence[Any], views: Sequence[View]) -> MappingView | None:
    """The view that runs ``specs`` among ``views`` (None without mappings). Checks that each
    kind of destination has a view to go to.

    :raises ConfigError: dmx mappings and no lights view, or osc mappings and no osc view.
    """
    if not specs:
        return None
    specs = [MappingSpec.of(s) for s in specs]
    view = MappingView(build_mappings(specs))
    names = {v.name for v in views}
    kinds = view.kinds()
    if "dmx" in kinds and not names & {"artnet", "sacn"}:
        raise ConfigError(
            f"{specs[0].where.file}: mappings: dmx needs a lights view: add `- artnet: {{target: HOST}}` (or sacn) to "
            "views:, or --view artnet:target=HOST"
        )
    if "osc" in kinds and "osc" not in names:
        raise ConfigError(
            f"{specs[0].where.file}: mappings: osc needs an osc view: add `- osc: {{host: HOST, port: PORT}}` to "
            "views:, or --view osc:HOST:PORT"
        )
    log.info("mappings: %s", view.describe())
    return view


__all__ = [
    "DmxControl",
    "MappedControl",
    "MappingSpec",
    "MappingView",
    "build_mapping",
    "build_mappings",
    "mapping_view",
    "parse_source",
]
