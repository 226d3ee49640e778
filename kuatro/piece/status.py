"""What a performance shows while it runs: the ``Status`` the live display, the monitor and the
views read, and the ``Trigger`` records of the cues that fired."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class Trigger:
    """A cue that fired: for the display and the events."""

    t: float
    section: str
    gesture: str
    phrase: str
    user_id: int | None
    position: tuple[float, float, float] | None
    dynamics: float  # the velocity scale from the movement
    by_hand: bool = False  # fired by a key, not by the gesture


@dataclass(frozen=True, slots=True)
class CueLine:
    """One cue of the section as the display numbers it: key ``1`` fires cue 1."""

    key: str
    gesture: str
    actions: str


@dataclass
class Status:
    """What the live display shows. ``triggers`` holds the last ones, newest first (the
    displays list them oldest first)."""

    title: str
    section: str = ""
    section_index: int = -1
    sections: int = 0
    t: float = 0.0
    section_t: float = 0.0
    people: int = 0
    #: the people's ids left to right as the audience sees them (the stage frame's +x is its left)
    left_to_right: list[int] = field(default_factory=list)
    notes: int = 0
    triggers: deque[Trigger] = field(default_factory=lambda: deque(maxlen=8))
    ended: str = ""
    #: gesture name -> how close it is to holding now (1 at its threshold), for ``--debug``
    near: dict[str, float] = field(default_factory=dict)
    #: the tempo now (beats per minute)
    tempo: float = 0.0
    #: how long the piece is planned to last (seconds), None when the plan cannot say
    planned_s: float | None = None
    #: the section's cues, numbered as their keys, and how the section ends
    cues: list[CueLine] = field(default_factory=list)
    until: str = ""
    #: mapping name -> (level 0..1, the value it last sent, None before one) of the active mappings
    mappings: dict[str, tuple[float, float | None]] = field(default_factory=dict)
    #: what lasts now: held voices, loops (and whether each is fading), by name
    voices: list[str] = field(default_factory=list)
