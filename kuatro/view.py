"""The view plugin interface: views turn the fused scene (and, for sound-capable views, the
sound events of a piece) into experience. ``View`` is the base class; ``Show`` is what a view may
read of the run that hosts it (``kuatro.viewhost.ViewHost`` sets it)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

from kuatro.scene import SceneFrame
from kuatro.sound import SoundEvent
from kuatro.support.options import NoOptions, build_options, parse_argument_options

if TYPE_CHECKING:
    import pluggy

    from kuatro.clock import Clock
    from kuatro.faces import CoreFace, PerformanceFace, ServerFace


@dataclass
class Show:
    """What a hosted view may read of the run that hosts it, through typed read-only faces
    (``kuatro.faces``: what each may be relied on for). Read it in the host's calls; do not block
    on it, and do not write to what it holds.

    **Show time.** The host hands its views show time: ``frame.t``, ``tick(t)`` and ``event.t``
    are seconds since the show began, starting at 0 — under ``kuatro server`` when the server
    started listening, under ``kuatro perform`` when the performance began (virtual under
    ``--fast``). ``t0`` is the run's clock reading at show time 0, so ``t + t0`` is clock time
    (what the core's and the server's own times, such as ``core.last_step_t``, are on). A host
    whose times are show time already leaves ``t0`` at None (read as 0).

    :param core: the fusion core (clients, tracks, people, calibration, counters), or None.
    :param server: the network server when the run listens on the network, else None.
    :param performance: the performance under ``kuatro perform``, else None; subscribe to its
        sections and triggers with ``performance.subscribe(listener)``.
    :param clock: the clock that drives the run (virtual under ``--fast``).
    :param calibration_path: the calibration file in use, or None.
    :param views: every view of the host, so that views can find each other (the monitor draws
        a spatial view's speakers).
    :param hook: the plugin manager's hook relay (``plugins.pm.hook``), or None: call
        registration hooks through it to find other plugins' classes.
    :param t0: the clock time of show time 0, or None (the host's times are show time).
    """

    core: CoreFace | None = None
    server: ServerFace | None = None
    performance: PerformanceFace | None = None
    clock: Clock | None = None
    calibration_path: str | None = None
    views: list[View] = field(default_factory=list)
    hook: pluggy.HookRelay | None = None
    t0: float | None = None


class View:
    """Base of view plugins. Override ``_update`` (and ``_play`` when ``accepts_sound``, and
    ``_tick`` for work that follows time rather than frames, such as ending notes).

    A ``kuatro.viewhost.ViewHost`` makes every call, in the order its docstring promises
    (``show`` set, ``open``, then ``update``/``play``/``tick``, then one ``close``), and guards
    each: a view's exception is logged, the view is disabled, and the show goes on. Every time
    it hands a view is show time (``Show``), starting at 0.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    Options: ClassVar[type] = NoOptions
    #: True when the view plays ``SoundEvent``s from a piece (MIDI, audio, spatialisation).
    accepts_sound: ClassVar[bool] = False
    #: True when the view wants every SceneFrame; False for views that only play sound.
    accepts_scene: ClassVar[bool] = True
    #: What the view may read of the run that hosts it; set by the host before ``open``.
    show: Show | None = None

    def __init__(self, argument: str | None = None, options: Mapping[str, Any] | None = None) -> None:
        merged = dict(options or {})
        merged.update(self._parse_argument(argument))
        self.argument = argument
        #: an instance of ``Options`` (each view's own dataclass)
        self.options: Any = build_options(self.Options, merged, f"views.{self.name}")

    def _parse_argument(self, argument: str | None) -> dict[str, Any]:
        return parse_argument_options(argument)

    def open(self) -> None:
        """Acquire ports and files. Raise ``KuatroError`` with a clear message on failure."""

    def update(self, frame: SceneFrame) -> None:
        """The fused scene at one instant."""
        self._update(frame)

    def _update(self, frame: SceneFrame) -> None:
        pass

    def play(self, event: SoundEvent) -> None:
        """One sound event from a piece, at or just before its time ``event.t``."""
        self._play(event)

    def _play(self, event: SoundEvent) -> None:
        pass

    def tick(self, t: float) -> None:
        """Show time moves on to ``t`` (the same time as ``update``'s frames and ``play``'s
        events), once per step of the host, after that step's frames and events."""
        self._tick(t)

    def _tick(self, t: float) -> None:
        pass

    def close(self) -> None:
        """Flush and release. Called once, also after a failure; must not raise on Ctrl-C paths."""


__all__ = ["Show", "View"]
