"""Planning a rehearsal: when each section is expected to start, so that moves timed
``in_section(name, at)`` land in their section and ``--from-section`` knows where to begin.

The plan follows the sections from the first along their transitions. A section's planned
length is the end of its last move timed in it, plus ``SETTLE_S`` for the transition's gesture
to be seen, but never shorter than its ``after_s`` nor longer than its ``timeout_s``; a
section with no move of its own lasts its ``timeout_s`` (else its ``after_s``). A walk is
counted as long as it takes at its speed from where the last walk of that dancer ended (from
the stage centre at first), plus a second to turn. The plan is a plan: the performance itself
moves on when the dancer's gesture is seen, a little earlier or later.

The plan reads the choreography through the small protocols below, never the simulator itself:
any choreography whose parts list ``pending`` moves, each ``at`` a ``SectionTime``, can be
planned (``kuatro.sim.choreography`` is one).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from kuatro.piece.where import Where, did_you_mean

SETTLE_S = 1.5  # after a section's last move: for its transition gesture to be held and seen
# The simulated dancers are watched by sensors on a circle this far round the stage centre
# (``kuatro perform``'s simulated scene): a walk beyond it leaves every sensor's view.
STAGE_RADIUS_M = 3.0
TURN_S = 1.0  # a walk turns the dancer towards its target first


def _length(move: Any, last_point: list[tuple[float, float]]) -> float:
    length = float(move.length_s())
    point = getattr(move, "point", None)
    if point is not None and getattr(move, "moves_the_body", False):
        x0, z0 = last_point[0]
        length = math.hypot(point[0] - x0, point[1] - z0) / max(float(move.speed), 1e-3) + TURN_S
        last_point[0] = (float(point[0]), float(point[1]))
    return length


class SectionTime(Protocol):
    """A time within a section: ``in_section(section, at)`` of the choreography."""

    section: str
    at: float


class TimedMove(Protocol):
    """A move of a choreography waiting for its section's start (``pending``)."""

    at: SectionTime

    def length_s(self) -> float: ...


class Ending(Protocol):
    """How a section ends, as far as the plan needs (``score.Transition``)."""

    after_s: float
    timeout_s: float | None


class PlannedSection(Protocol):
    """A section, as far as the plan needs (``score.Section``)."""

    name: str
    until: Ending | None


def check_reach(parts: Iterable[Any], where: Where, radius_m: float = STAGE_RADIUS_M) -> None:
    """Every walk of the choreography stays on the simulated stage (within ``radius_m`` of its
    centre), so that the sensors see it and the plan is not pushed back by a long walk.

    :raises PieceError: at ``where``, naming the walk, how far it goes and how long it takes.
    """
    for k, part in enumerate(parts):
        moves = [*getattr(part, "moves", ()), *getattr(part, "pending", ())]
        for m in moves:
            point = getattr(m, "point", None)
            if point is None or not getattr(m, "moves_the_body", False):
                continue
            far = math.hypot(float(point[0]), float(point[1]))
            if far > radius_m + 1e-9:
                speed = max(float(getattr(m, "speed", 1.0)), 1e-3)
                who = f"part {k} of the choreography" if k else "the choreography"
                raise where.error(
                    f"{who}: walk_to(({point[0]:g}, {point[1]:g})) goes {far:.1f} m from the stage centre, beyond the "
                    f"simulated stage ({radius_m:g} m round it, where the sensors stand); at {speed:g} m/s the walk "
                    f"alone takes {far / speed:.0f} s"
                )


@dataclass(frozen=True)
class Plan:
    """The planned start of every section the piece reaches (seconds, by name) and when the
    last one is planned to end (None: it ends with the choreography, or the sections loop)."""

    starts: dict[str, float]
    end_s: float | None


def plan_sections(
    sections: Sequence[PlannedSection],
    following: Callable[[Any], PlannedSection | None],
    parts: Iterable[Any],
    where: Where,
) -> dict[str, float]:
    """Planned start (seconds) of every section the piece reaches, by name (``plan``)."""
    return plan(sections, following, parts, where).starts


def plan(
    sections: Sequence[PlannedSection],
    following: Callable[[Any], PlannedSection | None],
    parts: Iterable[Any],
    where: Where,
) -> Plan:
    """The plan of the piece: ``sections`` in order, ``following(section)`` the one its
    transition leads to (None at the end), ``parts`` the choreography's parts (their
    ``pending`` moves are the ones timed in a section).

    :raises PieceError: at ``where``, a move timed in a section the piece does not have.
    """
    names = [s.name for s in sections]
    timed: dict[str, list[tuple[float, Any, int]]] = {}
    for k, part in enumerate(parts):
        pending: Iterable[TimedMove] = getattr(part, "pending", ())
        for m in pending:
            ref = m.at
            if ref.section not in names:
                raise where.error(
                    f"choreography: in_section({ref.section!r}) names no section{did_you_mean(ref.section, names)}"
                )
            timed.setdefault(ref.section, []).append((ref.at, m, k))
    starts: dict[str, float] = {}
    walker: dict[int, list[tuple[float, float]]] = {}
    t = 0.0
    current: PlannedSection | None = sections[0]
    while current is not None and current.name not in starts:
        starts[current.name] = t
        until = current.until
        moves = sorted(timed.get(current.name, []), key=lambda x: x[0])
        if until is None:
            break
        if moves:
            end = max(at + _length(m, walker.setdefault(k, [(0.0, 0.0)])) for at, m, k in moves) + SETTLE_S
            length = max(until.after_s, end)
            if until.timeout_s is not None:
                length = min(length, until.timeout_s)
        else:
            length = until.timeout_s if until.timeout_s is not None else until.after_s
        t += length
        current = following(current)
    return Plan(starts, t if current is None else None)
