"""The monitor's timeline (issue 22): the performance against its plan, live, as on
``kuatro perform --timeline``: the planned and the actual section starts, the triggers, the
mappings' values over the last seconds and the parts' planned moves.

``LiveTimeline`` is ``kuatro.piece.timeline.TimelineRecorder`` (the same events, the same
model) with bounded memory: a show may run for hours, so it keeps the last ``MAX_SECTIONS``
sections and ``MAX_TRIGGERS`` triggers and only ``window_s`` seconds of mapping values.
``timeline_state`` turns it into the snapshot's small JSON (mapping lines thinned to at most
``MAX_POINTS`` points each).
"""

from __future__ import annotations

import bisect
import math
from typing import Any

from kuatro.piece.timeline import TimelineRecorder, _moves

MAX_SECTIONS = 200
MAX_TRIGGERS = 200
MAX_POINTS = 240  # per mapping line in one snapshot
MAX_MOVES = 400  # per part


class LiveTimeline(TimelineRecorder):
    """A ``TimelineRecorder`` that forgets: bounded lists, mapping values of the last ``window_s``.

    ``phrases[k]`` is what ``triggers[k]`` played (the action's name for a stop, fade or switch).
    """

    def __init__(self, window_s: float = 60.0) -> None:
        super().__init__()
        self.window_s = float(window_s)
        self.phrases: list[str] = []

    def __call__(self, t: float, event: str, fields: dict[str, Any]) -> None:
        super().__call__(t, event, fields)
        if event in ("trigger", "action"):
            self.phrases.append(str(fields.get("phrase") or fields.get("action") or ""))
            if len(self.triggers) > MAX_TRIGGERS:  # amortised: trim a quarter at a time
                cut = len(self.triggers) - MAX_TRIGGERS * 3 // 4
                del self.triggers[:cut], self.phrases[:cut]
        elif event == "section" and len(self.sections) > MAX_SECTIONS:
            del self.sections[: len(self.sections) - MAX_SECTIONS * 3 // 4]
        elif event == "control":
            values = self.controls[fields["name"]]
            horizon = t - self.window_s
            if values[0][0] < horizon - self.window_s / 4:  # trim now and then, not at every value
                del values[: bisect.bisect_left(values, (horizon, -math.inf))]


def _r(x: float, digits: int = 2) -> float:
    return round(float(x), digits)


def _person(who: Any) -> int | None:
    return None if who is None else int(who)


def _thin(values: list[tuple[float, float]], since: float) -> list[list[float]]:
    """The values from ``since`` on, at most ``MAX_POINTS`` of them (every k-th, and the last)."""
    recent = values[bisect.bisect_left(values, (since, -math.inf)) :]
    step = max(1, math.ceil(len(recent) / MAX_POINTS))
    picked = recent[::step]
    if recent and picked[-1] is not recent[-1]:
        picked.append(recent[-1])
    return [[_r(t), _r(level, 3)] for t, level in picked]


def plan_state(performance: Any) -> dict[str, Any]:
    """What does not change during a performance: the planned section starts (from where this
    performance began, ``--from-section``), the planned end and each part's moves."""
    piece = performance.piece
    offset = float(piece.planned_starts.get(getattr(performance, "from_section", None) or "", 0.0))
    planned = sorted((t - offset, name) for name, t in piece.planned_starts.items() if t - offset >= 0)
    end = getattr(piece, "planned_end_s", None)
    parts = []
    for part in list(getattr(piece, "choreographies", None) or ())[:16]:
        moves = [(at - offset, length, label) for at, length, label in _moves(part) if at - offset + length >= 0]
        parts.append([{"at": _r(at), "length": _r(length), "move": label} for at, length, label in moves[:MAX_MOVES]])
    return {
        "sections": [s.name for s in piece.sections],
        "planned": [{"t": _r(t), "section": name} for t, name in planned],
        "planned_end": None if end is None else _r(float(end) - offset),
        "parts": parts,
    }


def timeline_state(record: LiveTimeline, plan: dict[str, Any], now: float) -> dict[str, Any]:
    """The snapshot's ``timeline``: ``plan`` (from ``plan_state``) with what happened so far."""
    return {
        **plan,
        "t": _r(now),
        "window_s": record.window_s,
        "played": [{"t": _r(t), "section": name} for t, name in record.sections[-MAX_SECTIONS:]],
        "triggers": [
            {"t": _r(t), "section": section, "gesture": gesture, "phrase": phrase, "person": _person(person)}
            for (t, section, gesture, person), phrase in zip(
                record.triggers[-MAX_TRIGGERS:], record.phrases[-MAX_TRIGGERS:], strict=True
            )
        ],
        "controls": {name: _thin(values, now - record.window_s) for name, values in sorted(record.controls.items())},
        "end": None if record.end is None else _r(record.end),
    }


__all__ = ["MAX_POINTS", "MAX_SECTIONS", "MAX_TRIGGERS", "LiveTimeline", "plan_state", "timeline_state"]
