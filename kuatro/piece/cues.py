"""Cues made sound: a gesture's firing and a cue's ``play`` become notes on the schedule.

The phrase is realised from the performance's generator (chance material draws here),
transposed, placed on the musical clock (quantised, scaled by the movement's dynamics), and the
instrument of its channel is changed first when the play asks for another. Each firing is
recorded as a ``Trigger`` (the status) and a ``trigger`` event.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from kuatro.errors import PieceError
from kuatro.music.clock import MusicalClock
from kuatro.music.phrase import Phrase
from kuatro.piece.gestures import Fire
from kuatro.piece.material import realise
from kuatro.piece.schedule import Schedule
from kuatro.piece.score import Piece, Play
from kuatro.piece.status import Status, Trigger
from kuatro.sound import ControlEvent

log = logging.getLogger("kuatro.perform")


class CuePlayer:
    """Plays the actions of the cues that fire, for one performance."""

    def __init__(
        self,
        piece: Piece,
        *,
        rng: np.random.Generator,
        clock: MusicalClock,
        schedule: Schedule,
        status: Status,
        emit: Callable[..., None],
        strict: bool = False,
    ) -> None:
        self.piece = piece
        self.rng = rng
        self.clock = clock
        self.schedule = schedule
        self.status = status
        self.emit = emit
        self.strict = strict
        self.programs: dict[int, int] = {}  # channel -> the program it plays now
        self._named: dict[str, Phrase] = {}

    def trigger(self, fire: Fire, action: Play, section: str) -> None:
        """Play ``action`` for ``fire`` in ``section``; material that cannot sound this time (a
        transposition out of range) is logged and the show goes on (raised when ``strict``)."""
        try:
            self._play(fire, action, section)
        except (PieceError, ValueError, TypeError) as e:
            # Chance can draw material that cannot sound (a transposition out of range): that
            # cue stays silent this time, the show goes on.
            if self.strict:
                raise
            log.error("%s: %s → %s failed: %s", action.where, fire.name, action.phrase_name, e)

    def _play(self, fire: Fire, action: Play, section: str) -> None:
        scale = action.velocity_scale(fire.speed_m_s)
        phrase = realise(action.phrase, self.rng, self.lookup)
        semitones = action.semitones()
        if semitones:
            phrase = phrase.transpose(semitones)
        name = phrase.name or action.phrase_name
        events = self.clock.schedule(
            phrase, fire.t, velocity_scale=scale, channel=action.channel, position=fire.position,
            source=f"{section}/{fire.name}/{name}", quantise=action.quantise,
        )  # fmt: skip
        if action.program is not None and events:
            ch = events[0].channel
            if self.programs.get(ch) != action.program:
                # Before the phrase's first note (the queue keeps equal times in order).
                self.programs[ch] = action.program
                self.schedule.queue(
                    ControlEvent(t=min(e.t for e in events), value=action.program, control=None, channel=ch)
                )
        for ev in events:
            self.schedule.queue(ev)
        trigger = Trigger(fire.t, section, fire.name, name, fire.user_id, fire.position, scale, by_hand=fire.by_hand)
        self.status.triggers.appendleft(trigger)
        log.debug("trigger %s → %s (person %s, dynamics %.2f)", fire.name, name, fire.user_id, scale)
        marks: dict[str, Any] = {"by_hand": True} if fire.by_hand else {}
        if fire.part is not None:
            marks["part"] = fire.part
        self.emit(
            fire.t, "trigger", section=section, gesture=fire.name, phrase=name, person=fire.user_id,
            position=list(fire.position) if fire.position else None, dynamics=round(scale, 4), notes=len(events),
            **marks,
        )  # fmt: skip

    def lookup(self, name: str) -> Phrase:
        """The phrase the score names ``name`` (material realised now)."""
        value: Any = self.piece.phrases[name]
        if isinstance(value, Phrase):
            # The events name a phrase by its key in the score.
            if name not in self._named:
                self._named[name] = value if value.name == name else value.named(name)
            return self._named[name]
        p = realise(value, self.rng, self.lookup)
        return p if p.name else p.named(name)
