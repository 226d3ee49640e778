"""The simulated dancers follow the performance: a section's moves begin when it really begins.

A piece's choreography times moves ``in_section(name, at)``; the plan
(``kuatro.piece.rehearsal``) says when each section should begin, but the performance moves on
when a gesture is seen, earlier or later. ``SectionFollower`` is a performance listener
(``Performance.subscribe``): on each ``section`` event it tells the scene
(``SimScene.begin_section``) where that section began in scene time, and the scene compiles the
dancers with moves in it again, those moves placed from there. The sections not begun yet wait:
their dancers hold the idle dance meanwhile. The past is never changed (the scene re-seeds the
compiler and places the moves no earlier than the last frame its sensors have produced), so a
seeded ``--fast`` run stays one run, and the real clock behaves the same. With ``--watch``, an edited
piece's parts take over from the frames already produced (``SimScene.take_edit``) when the
follower sees the performance's piece change, at an ``edit`` or a ``section`` event.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

from kuatro.errors import ConfigError
from kuatro.sim.scene import SimScene
from kuatro.sim.sensor import SimulatedSensor

log = logging.getLogger("kuatro.perform")


class SectionFollower:
    """Listener ``(t, event, fields)`` moving ``scene``'s dancers with the performance.

    :param scene: a scene that follows (``SimScene(..., begun=...)``).
    :param sensors: the scene's sensors: scene time 0 is their ``started_at``; their run is
        lengthened to end ``tail_s`` after the last move placed (never shortened).
    :param clock_of: the clock time of a performance time (``start_t + t``).
    :param piece_of: the piece being performed now (``--watch`` may give a new one): when it
        changes, its choreography takes over from the frames produced (``SimScene.take_edit``).
    """

    def __init__(
        self,
        scene: SimScene,
        sensors: Sequence[SimulatedSensor],
        clock_of: Callable[[float], float],
        *,
        tail_s: float = 5.0,
        piece_of: Callable[[], Any] | None = None,
    ) -> None:
        self.scene = scene
        self.piece_of = piece_of
        self._piece = piece_of() if piece_of is not None else None
        self.sensors = list(sensors)
        self.clock_of = clock_of
        self.tail_s = float(tail_s)
        #: ``(section, performance time it began, scene time its moves were placed at)``.
        self.placed: list[tuple[str, float, float]] = []

    def scene_time(self, t: float) -> float:
        """The scene time of performance time ``t`` (the sensors have begun)."""
        origins = [s.started_at for s in self.sensors if s.started_at is not None]
        if not origins:
            raise RuntimeError("the simulated sensors have produced no frame yet")
        return self.clock_of(t) - min(origins)

    def __call__(self, t: float, event: str, fields: dict[str, Any]) -> None:
        if event in ("section", "edit"):
            self._edited(t)
        if event != "section":
            return
        name = str(fields["section"])
        began = self.scene_time(t)
        placed = self.scene.begin_section(name, began)
        if placed is None:
            return
        self.placed.append((name, t, placed))
        planned = self.scene.planned.get(name)
        log.info(
            "section %r began at %.1f s of the choreography (planned: %s): its moves from then, none before %.2f s",
            name,
            began,
            "none" if planned is None else f"{planned:.1f} s",
            placed,  # the frames the sensors have made already stay as they are
        )
        self._lengthen()

    def _edited(self, t: float) -> None:
        """``--watch`` gave a new piece: its parts take over from the frames already produced."""
        piece = self.piece_of() if self.piece_of is not None else None
        if piece is None or piece is self._piece:
            return
        self._piece = piece
        try:
            since = self.scene.take_edit(list(piece.written_choreographies), piece.planned_starts)
        except ConfigError as e:
            log.warning("--watch: the simulated dancers keep their parts (%s)", e)
            return
        if since is not None:
            log.info(
                "--watch: the simulated dancers dance the edited choreography from %.1f s of it (t=%.1f s)",
                max(since, 0.0),
                t,
            )
            self._lengthen()

    def _lengthen(self) -> None:
        end = self.scene.end_s + self.tail_s
        for s in self.sensors:
            if s.duration_s is not None and s.duration_s < end:
                s.duration_s = end  # the last moves come later than planned: they are still seen


__all__ = ["SectionFollower"]
