"""The view plugin interface: views turn the fused scene (and, for sound-capable views, the
sound events of a piece) into experience."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

from kuatro.scene import SceneFrame
from kuatro.sound import SoundEvent
from kuatro.support.options import NoOptions, build_options, parse_argument_options

if TYPE_CHECKING:
    from kuatro.viewhost import Show


class View:
    """Base of view plugins. Override ``_update`` (and ``_play`` when ``accepts_sound``, and
    ``_tick`` for work that follows time rather than frames, such as ending notes).

    A ``kuatro.viewhost.ViewHost`` makes every call, in the order its docstring promises
    (``show`` set, ``open``, then ``update``/``play``/``tick``, then one ``close``), and guards
    each: a view's exception is logged, the view is disabled, and the show goes on.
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
        self.options = build_options(self.Options, merged, f"views.{self.name}")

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
        """Time moves on to ``t`` (the same clock as ``update``'s frames and ``play``'s events),
        once per step of the host, after that step's frames and events."""
        self._tick(t)

    def _tick(self, t: float) -> None:
        pass

    def close(self) -> None:
        """Flush and release. Called once, also after a failure; must not raise on Ctrl-C paths."""
