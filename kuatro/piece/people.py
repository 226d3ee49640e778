"""Who is on stage: each person who enters, is lost or comes back, said in one log line and in
the events (``enter``, ``leave``, ``return``, with the person and where, stage ``x, z`` metres),
and kept for the end summary ("who was lost when")."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from kuatro.piece.gestures import Gesture, Motion
from kuatro.piece.sources import Source
from kuatro.scene import SceneFrame

log = logging.getLogger("kuatro.perform")


@dataclass(frozen=True, slots=True)
class Passage:
    """One person entering, leaving or returning at ``t`` (performance seconds), at ``where``
    (stage ``(x, z)`` metres; NaN when nothing of her was seen)."""

    t: float
    event: str  # "enter", "leave", "return"
    person: int
    where: tuple[float, float]


def _floor(centre: Sequence[float]) -> tuple[float, float]:
    return (round(float(centre[0]), 3), round(float(centre[2]), 3))


def _centre(m: Motion, pid: int) -> np.ndarray:
    rows = np.flatnonzero(m.user_ids == int(pid))
    return m.centres[rows[0]] if len(rows) else np.full(3, np.nan)


def _at(where: tuple[float, float]) -> str:
    return "out of sight" if math.isnan(where[0]) else f"({where[0]:+.2f}, {where[1]:+.2f})"


class People:
    """Follows the people of a performance frame by frame (``update``); ``passages`` in order."""

    def __init__(self, emit: Callable[..., None], clock: Callable[[float], str]) -> None:
        self._emit = emit
        self._clock = clock
        self.passages: list[Passage] = []

    def update(self, frame: SceneFrame, m: Motion) -> None:
        """The passages of one frame (``m`` is its motion, at performance time)."""
        if not (frame.new_users or frame.lost_users or frame.returned_users):
            return
        t = m.t
        centres = frame.new_user_centres
        for i, pid in enumerate(frame.new_users):
            self._say(Passage(t, "enter", int(pid), _floor(centres[i] if i < len(centres) else _centre(m, pid))))
        for pid, centre in m.lost:
            self._say(Passage(t, "leave", int(pid), _floor(centre)))
        for pid in frame.returned_users:
            self._say(Passage(t, "return", int(pid), _floor(_centre(m, pid))))

    def _say(self, p: Passage) -> None:
        self.passages.append(p)
        verb = {"enter": "enters", "leave": "is lost", "return": "is back"}[p.event]
        log.info("%s  person %d %s at %s", self._clock(p.t), p.person, verb, _at(p.where))
        self._emit(p.t, p.event, person=p.person, x=p.where[0], z=p.where[1])

    def losses(self) -> list[str]:
        """The summary's lines: each loss, and whether and when she came back."""
        lines: list[str] = []
        open_: dict[int, int] = {}
        for p in self.passages:
            if p.event == "leave":
                open_[p.person] = len(lines)
                lines.append(f"  person {p.person} was lost at {p.t:.1f} s {_at(p.where)} and did not come back")
            elif p.event == "return" and p.person in open_:
                k = open_.pop(p.person)
                lines[k] = lines[k].replace(" and did not come back", f", back at {p.t:.1f} s as person {p.person}")
        return lines


__all__ = ["Passage", "People"]


def unknown_people(roots: Iterable[object], parts: int) -> list[str]:
    """A warning (``file:line: ...``) for each gesture or source of ``roots`` (the sections, the
    piece's mappings) that names a person the choreography's ``parts`` do not have: in the
    simulated performance nobody ever is that person, so it never fires or moves."""
    found: dict[tuple[str, int], str] = {}
    seen: set[int] = set()
    stack: list[object] = list(roots)
    while stack:
        obj = stack.pop()
        if id(obj) in seen or isinstance(obj, (str, bytes, int, float, np.ndarray)) or obj is None:
            continue
        seen.add(id(obj))
        if isinstance(obj, (list, tuple, set, frozenset)):
            stack.extend(obj)
            continue
        if isinstance(obj, dict):
            stack.extend(obj.values())
            continue
        if not type(obj).__module__.startswith("kuatro.piece") and not isinstance(obj, (Gesture, Source)):
            continue  # phrases, numbers, the composer's own helpers: no person in them
        who, where = getattr(obj, "who", None), getattr(obj, "where", None)
        if isinstance(who, int) and not isinstance(who, bool) and who >= parts and where is not None:
            point = type(obj).__name__ == "Point" and getattr(obj, "joint", 0) is None  # person(k) of a distance
            what = f"person({who})" if point else f"who={who}"
            name = getattr(obj, "name", None)
            label = f"{what} of {name!r}" if isinstance(obj, Gesture) and name else what
            found.setdefault(
                (str(where), who),
                f"{where}: {label} names person {who}, but the choreography has "
                f"{parts} part{'s' if parts != 1 else ''} (persons 0..{parts - 1}): in the simulated "
                "performance nobody is that person",
            )
        attrs = getattr(obj, "__dict__", None)
        if attrs is not None:
            stack.extend(v for k, v in attrs.items() if k != "where")
        for slot in getattr(type(obj), "__slots__", ()):
            stack.append(getattr(obj, slot, None))
    return [found[k] for k in sorted(found)]
