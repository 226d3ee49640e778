"""Sound events: what pieces produce and sound-capable views (MIDI, spatialisation) play."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class NoteEvent:
    """One note. Times are performance seconds (virtual under ``--fast``).

    ``position`` is where the gesture that caused it happened (output frame, metres), so a
    spatialisation view can place the sound; None when the note has no place.
    """

    t: float
    pitch: int  # MIDI note number 0..127
    velocity: int  # 1..127
    duration_s: float
    channel: int = 0  # 0..15
    position: tuple[float, float, float] | None = None
    source: str = ""  # e.g. "intro/left-hand-rises/opening-chord"


@dataclass(frozen=True, slots=True)
class ControlEvent:
    """A MIDI control or program change at time ``t`` (``control=None`` → program change)."""

    t: float
    value: int
    control: int | None = None
    channel: int = 0


SoundEvent = NoteEvent | ControlEvent
