"""A view that remembers what its host asked of it, for tests of hosts, pieces and servers."""

from __future__ import annotations

from typing import Any

from kuatro.scene import SceneFrame
from kuatro.sound import NoteEvent, SoundEvent
from kuatro.view import View


class RecordingView(View):
    """Remembers every call: ``calls`` (in order: ``"open"``, ``"update"``, ``"play"``,
    ``"tick"``, ``"close"``), the ``frames``, the sound ``events`` and the ``ticks``."""

    name = "recording"
    description = "remembers every call its host makes (for tests)"
    accepts_sound = True

    def __init__(self, argument: str | None = None, options: dict[str, Any] | None = None) -> None:
        super().__init__(argument, options)
        self.calls: list[str] = []
        self.frames: list[SceneFrame] = []
        self.events: list[SoundEvent] = []
        self.ticks: list[float] = []

    @property
    def notes(self) -> list[NoteEvent]:
        return [e for e in self.events if isinstance(e, NoteEvent)]

    def open(self) -> None:
        self.calls.append("open")

    def _update(self, frame: SceneFrame) -> None:
        self.calls.append("update")
        self.frames.append(frame)

    def _play(self, event: SoundEvent) -> None:
        self.calls.append("play")
        self.events.append(event)

    def _tick(self, t: float) -> None:
        self.calls.append("tick")
        self.ticks.append(t)

    def close(self) -> None:
        self.calls.append("close")
