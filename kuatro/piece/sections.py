"""The section state machine: which section plays, when it began, how each one ended, and the
transition to the next (on its gesture once ``after_s`` has passed, at its ``timeout_s``, or by
hand), with ``--watch``'s reload at the boundary."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from kuatro.music.clock import MusicalClock
from kuatro.piece.gestures import Fire, Motion
from kuatro.piece.schedule import Schedule
from kuatro.piece.score import Piece, Play, Section
from kuatro.piece.status import CueLine, Status
from kuatro.sound import ControlEvent

log = logging.getLogger("kuatro.perform")


class Timeout:
    """What a transition made by its timeout (or by hand without a gesture) is named after."""

    name = "timeout"


TIMEOUT = Timeout()


class Sections:
    """Where the performance is in ``piece``.

    :param trigger: plays a transition's ``play`` (``CuePlayer.trigger`` for the section).
    :param hand_fire: a firing made by hand (``HandKeys.fire``).
    :param reload: ``--watch``: a new ``Piece`` at a boundary, or None.
    :param on_piece: told of the new piece after a reload.
    """

    def __init__(
        self,
        piece: Piece,
        *,
        clock: MusicalClock,
        schedule: Schedule,
        status: Status,
        emit: Callable[..., None],
        trigger: Callable[[Fire, Play], None],
        hand_fire: Callable[[Any, Motion], Fire],
        reload: Callable[[], Piece | None] | None = None,
        on_piece: Callable[[Piece], None] | None = None,
        on_enter: Callable[[Section, Motion], None] | None = None,
        on_leave: Callable[[float], None] | None = None,
    ) -> None:
        self.piece = piece
        self.clock = clock
        self.schedule = schedule
        self.status = status
        self.emit = emit
        self.trigger = trigger
        self.hand_fire = hand_fire
        self.reload = reload
        self.on_piece = on_piece
        self.on_enter = on_enter
        self.on_leave = on_leave
        self.section: Section | None = None
        self.section_start = 0.0
        self.played: list[tuple[str, float, str]] = []  # (section, entered at, how it ended)
        self.ended = ""
        #: An edit that could not apply mid-section (its section is gone): for the boundary.
        self.pending: Piece | None = None

    def enter(self, section: Section, m: Motion) -> None:
        """``section`` begins at ``m``: its tempo and marker, its mappings and gestures afresh."""
        self.section = section
        self.section_start = m.t
        tempo = section.tempo or self.piece.tempo
        if tempo != self.clock.tempo_at(m.t):
            self.clock.set_tempo(tempo, at_s=m.t)
        at = m.t if self.played else 0.0  # the first section begins the file
        self.schedule.queue(ControlEvent(t=at, value=round(tempo), kind="tempo", name="tempo", level=float(tempo)))
        self.schedule.queue(ControlEvent(t=at, value=0, kind="marker", name=section.name))
        self.played.append((section.name, m.t, ""))
        for c in section.controls:
            c.reset()  # a section's mapping starts afresh each time it is active
        for g in section.gestures():
            g.prime(m)
        index = self.show(section)
        log.info("section %d/%d: %s (t=%.1f s)", index + 1, len(self.piece.sections), section.name, m.t)
        self.emit(m.t, "section", section=section.name, index=index)
        if self.on_enter is not None:
            self.on_enter(section, m)

    def show(self, section: Section) -> int:
        """Put ``section`` in the status (its index, cues and ending); returns its index."""
        index = self.piece.sections.index(section)
        self.status.section, self.status.section_index = section.name, index
        self.status.cues = [
            CueLine(str(k + 1), cue.gesture.name, ", ".join(a.describe() for a in cue.actions))
            for k, cue in enumerate(section.cues)
        ]
        self.status.until = describe_until(section)
        return index

    def transition(self, m: Motion, *, by_hand: bool = False) -> None:
        """The section's transition, if it happens at ``m`` (``by_hand``: the ``n`` key)."""
        section = self.section
        assert section is not None
        until = section.until
        if until is None and not by_hand:
            return
        elapsed = m.t - self.section_start
        fires = until.gesture.fires(m) if until is not None and until.gesture is not None else []
        fire: Fire | None = None
        how = ""
        if by_hand:
            fire = self.hand_fire(until.gesture if until and until.gesture else TIMEOUT, m)
            how = "by hand"
        elif until is not None and elapsed + 1e-9 >= until.after_s and fires:
            fire = fires[0]
            how = f"on {fire.name!r}"
        elif until is None or until.timeout_s is None or elapsed + 1e-9 < until.timeout_s:
            return
        else:
            how = f"at its timeout ({until.timeout_s:g} s)"
        name, entered, _ = self.played[-1]
        self.played[-1] = (name, entered, f"ended {how} after {m.t - entered:.1f} s")
        nxt = self.piece.next_section(section)
        # A transition made with the ``n`` key is recorded as such, not as its gesture.
        gesture = "key n" if by_hand else (fire.name if fire else "timeout")
        marks = {"by_hand": True} if by_hand else {}
        self.emit(m.t, "transition", section=section.name, to=nxt.name if nxt else None, gesture=gesture, **marks)
        if until is not None and until.play is not None:
            self.trigger(fire or Fire(until.gesture or TIMEOUT, m.t, None, None, 0.0), until.play)
        if self.on_leave is not None:
            self.on_leave(m.t)  # held notes end with their section, loops play no further turn
        if nxt is not None and self.reload is not None:
            nxt = self._reloaded(nxt)
        if nxt is None:
            self.section = None
            self.ended = "piece"
            self.status.ended = "piece"
            return
        self.enter(nxt, m)

    def _reloaded(self, nxt: Section) -> Section:
        assert self.reload is not None
        piece, self.pending = self.pending, None
        piece = self.reload() or piece
        if piece is None:
            return nxt
        log.info("piece reloaded from %s", piece.path)
        piece.reset()
        names = [s.name for s in piece.sections]
        self.piece = piece
        if self.on_piece is not None:
            self.on_piece(piece)
        self.status.title, self.status.sections = piece.title, len(piece.sections)
        if nxt.name in names:
            return piece.section(nxt.name)
        return piece.sections[min(len(piece.sections) - 1, max(0, self.status.section_index + 1))]


def describe_until(section: Section) -> str:
    """How ``section`` ends, in a few words (the display's ``n`` line)."""
    until = section.until
    if until is None:
        return "the end of the piece"
    parts = []
    if until.gesture is not None:
        parts.append(until.gesture.name + (f" after {until.after_s:g} s" if until.after_s else ""))
    if until.timeout_s is not None:
        parts.append(f"at {until.timeout_s:g} s")
    return " or ".join(parts)
