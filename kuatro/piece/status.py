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
    notes: int = 0
    triggers: deque[Trigger] = field(default_factory=lambda: deque(maxlen=8))
    ended: str = ""
    #: gesture name -> how close it is to holding now (1 at its threshold), for ``--debug``
    near: dict[str, float] = field(default_factory=dict)
