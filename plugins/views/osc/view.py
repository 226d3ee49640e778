"""View ``osc``: forwards the fused scene to HOST:PORT as OSC — by default in the Server→View
format of SPEC.md §2, or in the messages a tool already expects (``preset=``, SPEC.md §7), or in
the user's own ``templates``; with ``events=1``, also the piece's sections, triggers, notes and
controls, for patches that make the sound themselves.

``--view osc:HOST:PORT[,preset=NAME][,events=1]`` or, in an installation file::

    views:
      - osc: {host: 127.0.0.1, port: 6448, preset: wekinator}
      - osc: {host: 127.0.0.1, port: 57120, events: true, scene: false}
      - osc: {host: 127.0.0.1, port: 9000, templates: ["/{user}/{joint} {x:f} {y:f} {z:f}"]}
"""

from __future__ import annotations

import difflib
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from kuatro.piece.mappings import MappedControl
from kuatro.plugins.views.osc.events import performance_message, sound_message
from kuatro.plugins.views.osc.presets import PRESETS, Preset
from kuatro.plugins.views.osc.templates import Templates, parse_templates
from kuatro.scene import SceneFrame
from kuatro.sound import SoundEvent
from kuatro.support.options import parse_argument_options
from kuatro.support.validate import host_port, port, resolvable
from kuatro.view import View
from kuatro.wire.osc import pack_bundles
from kuatro.wire.scene import SceneEncoder
from kuatro.wire.udp import UdpSender

log = logging.getLogger("kuatro.view")

DEFAULT_PORT = 7001
COORDINATES = ("osceleton", "metres")


@dataclass(frozen=True)
class OscOptions:
    host: str = "127.0.0.1"
    #: default: the preset's own (wekinator 6448, kinectv2-osc 12345, osceleton 7110), else 7001
    port: int | None = None
    #: wekinator, touchdesigner, kinectv2-osc or osceleton (SPEC.md §7); none: SPEC.md §2
    preset: str | None = None
    #: the user's own messages (see ``osc_templates``), sent besides any preset; on the command
    #: line ``templates=/a {x:f};/b {y:f}`` (``;`` between templates)
    templates: list[str] | str = field(default_factory=list)
    #: send the piece's events (``/kuatro/section``, ``/trigger``, ``/note``, ``/control``)
    events: bool = False
    #: send the scene at all (``scene: false`` with ``events: true``: only the piece's events)
    scene: bool = True
    #: osceleton only: ``osceleton`` (its own 0…1 scaling, the default) or ``metres``
    coordinates: str | None = None
    #: pack each frame's messages into bundles of at most 1400 bytes (fewer datagrams)
    bundle: bool = False
    #: resend hand states at least this often, so that a patch opened late learns them (§2)
    hand_refresh_s: float = 1.0

    def __post_init__(self) -> None:
        if self.preset is not None and self.preset not in PRESETS:
            close = difflib.get_close_matches(self.preset, list(PRESETS), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"preset: unknown preset {self.preset!r}{hint}; known: {', '.join(PRESETS)}")
        if self.coordinates is not None:
            if self.preset != "osceleton":
                raise ValueError("coordinates: only the osceleton preset has a choice of coordinates")
            if self.coordinates not in COORDINATES:
                raise ValueError(f"coordinates: expected {' or '.join(COORDINATES)}, got {self.coordinates!r}")
        if isinstance(self.templates, str):
            object.__setattr__(self, "templates", [t.strip() for t in self.templates.split(";") if t.strip()])
        parse_templates(self.templates)  # raises TemplateError (a ValueError) naming the template
        # Checked when the view is configured, before the show: a port of 99999 must not
        # become 34463, nor a mistyped host a failure at the first frame (issue 11).
        if self.port is not None:
            port(self.port, "port")
            resolvable(self.host, self.port, f"host {self.host}")


class OscView(View):
    """Sends the scene (and, with ``events``, the piece's events) to one OSC receiver."""

    name = "osc"
    description = (
        "sends the fused skeletons to HOST:PORT as OSC (Max/Pd, TouchDesigner, SuperCollider, Wekinator; "
        "preset=, templates, events=1)"
    )
    Options = OscOptions

    def __init__(self, argument: str | None = None, options: dict[str, Any] | None = None) -> None:
        super().__init__(argument, options)
        o = self.options
        # Instance attributes: whether this view plays sound or wants scenes depends on options.
        self.accepts_sound = o.events
        self.accepts_scene = o.scene
        preset = PRESETS[o.preset] if o.preset else None
        self.port = o.port if o.port is not None else (preset.default_port if preset else DEFAULT_PORT)
        self._encoders: list[Preset | SceneEncoder] = []
        if o.scene:
            if preset is not None:
                self._encoders.append(preset(coordinates=o.coordinates) if o.coordinates else preset())
            if o.templates:
                self._encoders.append(Templates(parse_templates(o.templates)))
            if not self._encoders:
                self._encoders.append(SceneEncoder(o.hand_refresh_s))
        self._sender: UdpSender | None = None
        self._sent = self._dropped = 0  # kept after close
        self._unsubscribe: Callable[[], None] | None = None  # from the performance, while subscribed
        self._mapped = False

    @property
    def address(self) -> tuple[str, int]:
        """Where the view sends (the monitor lists it)."""
        return self.options.host, self.port

    @property
    def sent(self) -> int:
        return self._sender.sent if self._sender is not None else self._sent

    @property
    def dropped(self) -> int:
        return self._sender.dropped if self._sender is not None else self._dropped

    def _parse_argument(self, argument: str | None) -> dict[str, Any]:
        """``HOST:PORT``, ``HOST:PORT,key=value,...`` or ``key=value,...``."""
        if not argument:
            return {}
        first, _, rest = argument.partition(",")
        out: dict[str, Any] = {}
        if "=" not in first:
            host, number = host_port(first, "osc view")
            out = {"host": host, "port": number}
        else:
            rest = argument
        out.update(parse_argument_options(rest))
        return out

    def open(self) -> None:
        self._sender = UdpSender((self.options.host, self.port))
        # OSCeleton's 0…1 hold in a stage frame too (presets.Osceleton says how).
        calibration = getattr(getattr(self.show, "core", None), "calibration", None)
        for encoder in self._encoders:
            if hasattr(encoder, "stage"):
                encoder.stage = getattr(calibration, "stage", None) is not None
        # The installation's osc mappings (SPEC §12) go to every osc view, events or not.
        self._mapped = any(
            callable(getattr(v, "osc_names", None)) and v.osc_names() for v in getattr(self.show, "views", None) or []
        )
        if self._mapped:
            self.accepts_sound = True
        performance = self.show.performance if self.show is not None else None
        if self.options.events and performance is not None:
            # Sections and triggers are the performance's events, not sound: subscribe to them.
            self._unsubscribe = performance.subscribe(self.on_event)
        elif self.options.events:
            log.warning(
                "osc view %s:%d: events=1, but no piece is performed here (events come under kuatro perform)",
                *self.address,
            )

    def _send(self, datagrams: list[bytes]) -> None:
        assert self._sender is not None, "open() first"
        if self.options.bundle and len(datagrams) > 1:
            datagrams = pack_bundles(datagrams)
        for data in datagrams:
            self._sender.send(data)

    def _update(self, frame: SceneFrame) -> None:
        for encoder in self._encoders:
            self._send(encoder.encode(frame))

    def _play(self, event: SoundEvent) -> None:
        if self.options.events or (self._mapped and isinstance(event, MappedControl) and event.kind == "osc"):
            data = sound_message(event)
            if data is not None:
                self._send([data])

    def on_event(self, t: float, event: str, fields: dict[str, Any]) -> None:
        """A listener of the ``Performance`` (SPEC.md §5 events): sections and triggers go out."""
        try:
            data = performance_message(event, fields)
            if data is not None and self._sender is not None:
                self._send([data])
        except Exception:  # a listener must not stop the show: log, stop listening, go on
            log.exception("osc view: cannot send the %s event; the piece's events stop here", event)
            self._stop_listening()

    def _stop_listening(self) -> None:
        unsubscribe, self._unsubscribe = self._unsubscribe, None
        if unsubscribe is not None:
            unsubscribe()

    def close(self) -> None:
        self._stop_listening()
        if self._sender is not None:
            self._sent, self._dropped = self._sender.sent, self._sender.dropped
            self._sender.close()
            self._sender = None
