"""Cues made sound: a gesture's firing and a cue's actions become notes on the schedule.

``CuePlayer`` is the ``actions.Runtime`` of a performance. A ``play``'s parameter patterns
draw their next values (a stream per cue, seeded from the seed and the script's lines), its
phrase is realised from the performance's generator (chance material draws here), transposed,
placed on the musical clock
(quantised, scaled by the movement's dynamics), and the instrument of its channel is changed
first when the play asks for another. Each firing is recorded as a ``Trigger`` (the status) and
a ``trigger`` event. Held notes, loops and fades live on between frames (``update``) and end
with their section (``end_section``).
"""

from __future__ import annotations

import dataclasses
import logging
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kuatro.errors import PieceError
from kuatro.music.clock import MusicalClock
from kuatro.music.phrase import Phrase
from kuatro.piece.actions import Call, Hold, Loop, Moment, as_action
from kuatro.piece.controls import Control
from kuatro.piece.gestures import Fire, Motion
from kuatro.piece.material import Markov, realise
from kuatro.piece.play import endless  # a loop plays an endless pattern on, a bar a turn
from kuatro.piece.schedule import Schedule
from kuatro.piece.score import Piece, Play
from kuatro.piece.status import Status, Trigger
from kuatro.piece.where import Where, in_words, script_line
from kuatro.sound import ControlEvent, NoteEvent

log = logging.getLogger("kuatro.perform")

# A loop's next turn is queued in the frame it falls due (its notes keep their exact times, so
# the MIDI file is exact; live they sound within that frame), never ahead: a section that ends
# at that frame then ends the loop before the turn begins.
LOOKAHEAD_S = 0.0
HAND_HOLD_S = 2.0  # a hold fired by a key (no dancer holds it) lasts this long
_END = object()
# What material that cannot sound this time raises (a transposition out of range, a value a
# parameter cannot take): that cue stays silent this time.
_MATERIAL_ERRORS = (PieceError, ValueError, TypeError, ArithmeticError, LookupError)


@dataclass
class _Held:
    action: Hold
    fire: Fire
    notes: list[NoteEvent]
    ends_at: float | None = None  # by hand: a fixed end


@dataclass
class _Looping:
    action: Loop | Hold  # a hold of an endless note pattern plays on as a loop while held
    fire: Fire
    section: str
    next_at: float
    turns: int = 0
    first: bool = True
    last_start: float = 0.0  # the latest turn queued: when it starts, and its notes
    last_notes: list[NoteEvent] = field(default_factory=list)
    # An endless note pattern plays on from where it was, a bar a turn: its stream, the beat of
    # the stream the next turn starts at, and the event that crossed into the next bar.
    stream: Any = None
    base_beats: float = 0.0
    carry: Any = None
    held: _Held | None = None  # a hold's: the loop ends when the gesture is let go
    play: Play | None = None  # a hold's play, its patterns drawn once at the firing


@dataclass
class _Stream:
    """The stream a play's parameter pattern draws from, for one cue (``CuePlayer._drawn``)."""

    owner: Any  # kept, so that the ids of the key stay this cue's and this pattern's
    pattern: Any
    rng: np.random.Generator
    values: Any


@dataclass
class _Fading:
    start: float
    seconds: float


@dataclass
class _Cue:
    count: int = 0
    vars: dict[str, Any] = field(default_factory=dict)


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
        self.section = ""
        self.held: list[_Held] = []
        self.loops: dict[str, _Looping] = {}
        self.fades: dict[str, _Fading] = {}
        self.disabled: set[int] = set()  # ids of the mappings switched off
        self.vars: dict[str, Any] = {}  # the composer's variables (``Moment.vars``)
        self._count = 0
        # The parameters' patterns (``play(transpose=seq(...))``): a stream per cue, pattern and
        # parameter, each seeded from the performance's seed and where it was written (never
        # from the shared generator: a pattern added to one cue changes no other cue's chance).
        self._streams: dict[tuple[int, int, str, int], _Stream] = {}
        self._labels: dict[str, int] = {}
        self._entropy = rng.bit_generator.seed_seq.entropy  # type: ignore[attr-defined]
        self._owner: Any = None  # the cue (its actions) whose firing is being done
        schedule.shape = self._shape

    # ------------------------------------------------------------------ from the performance

    def fire_cue(self, fire: Fire, actions: tuple[Any, ...], count: int, section: str) -> None:
        """A cue fired (its ``count``-th time): do each of its actions in order."""
        self._count = count
        for action in actions:
            self.trigger(fire, action, section, owner=actions)

    def trigger(self, fire: Fire, action: Any, section: str, *, owner: Any = None) -> None:
        """Do ``action`` for ``fire`` in ``section`` (for the cue ``owner``: its actions, whose
        patterns draw from streams of its own; None: the action's own); material that cannot
        sound this time (a transposition out of range) or a composer's function that fails is
        logged and the show goes on (raised when ``strict``)."""
        self.section = section
        self._owner = owner
        # The composer's own function may fail in any way (a NameError, an AttributeError): it
        # is isolated as a failing plugin is.
        caught = Exception if isinstance(action, Call) else _MATERIAL_ERRORS
        try:
            action.run(self, fire)
        except caught as e:
            # Chance can draw material that cannot sound (a transposition out of range): that
            # cue stays silent this time, the show goes on.
            if self.strict:
                raise
            what = getattr(action, "phrase_name", None) or type(action).__name__.lower()
            # The line of the composer's function that failed, when it is in the script; said
            # in words, as the loader says a script's mistakes.
            line = script_line(e, action.where.file) if action.where.line else str(action.where)
            if line == action.where.file:
                line = str(action.where)
            namespace = getattr(getattr(action, "f", None), "__globals__", None)
            log.error("%s: %s → %s failed: %s", line, fire.name, what, in_words(e, namespace))

    def start_section(self, section: Any, m: Motion) -> None:
        """The loops given to the section itself start with it."""
        start = Fire(_SectionStart(section.name), m.t, None, None, 0.0)
        for lp in section.loops:
            self.trigger(start, lp, section.name)

    def end_section(self, t: float) -> None:
        """The section ends at ``t``: held notes are released, loops play no further turn (a
        turn queued ahead that has not begun is dropped; one under way plays to its end)."""
        for h in self.held:
            self._release(h, t)
        self.held.clear()
        ahead = {id(e) for lp in self.loops.values() if lp.last_start >= t - 1e-9 for e in lp.last_notes}
        if ahead:
            self.schedule.drop(lambda ev: id(ev) not in ahead)
        self.loops.clear()

    def update(self, m: Motion) -> None:
        """Once per frame: held notes whose gesture was let go end; loops queue their next
        turn; fades that are done stop their notes."""
        t = m.t
        still: list[_Held] = []
        for h in self.held:
            if self._still_held(h, m):
                still.append(h)
            else:
                self._release(h, t)
        self.held = still
        for name, lp in list(self.loops.items()):
            if lp.held is not None and not self._still_held(lp.held, m, by_dancer=not lp.held.fire.by_hand):
                log.info("hold %r ends: released", name)
                self._stop(name, t)
                continue
            until = lp.action.until
            if until is not None and until.fires(m):
                log.info("loop %r ends on %r", name, until.name)
                del self.loops[name]
                continue
            while name in self.loops and lp.next_at <= t + LOOKAHEAD_S:
                self._turn(name, lp)
        for name, fading in list(self.fades.items()):
            if t >= fading.start + fading.seconds - 1e-9:
                del self.fades[name]
                self._stop(name, t)

    def adopt(self, section: Any, m: Motion) -> None:
        """An edited script took over ``section`` mid-way: running loops take the new loop of
        their name (from their next turn), the section's own new loops start, and those the
        edit removed stop."""
        loops = {a.voice: a for a in section.actions() if isinstance(a, Loop)}
        own = {lp.voice for lp in section.loops}
        for name, running in list(self.loops.items()):
            if name in loops:
                running.action = loops[name]
            elif isinstance(running.fire.gesture, _SectionStart):
                self._stop(name, m.t)
        start = Fire(_SectionStart(section.name), m.t, None, None, 0.0)
        for lp in section.loops:
            if lp.voice in own and lp.voice not in self.loops:
                self.trigger(start, lp, section.name)

    def end_performance(self, t: float) -> None:
        """The performance stops at ``t``: every held or looping note ends there at once."""
        for h in self.held:
            for ev in h.notes:
                self.schedule.release_now(ev, t, h.action.voice)
        self.held.clear()
        self.loops.clear()

    def forget_phrases(self) -> None:
        """The piece was reloaded: names may now mean other phrases."""
        self._named.clear()

    def lasting(self) -> list[str]:
        """What sounds on between frames, for the display: ``drone (held)``, ``ostinato (loop,
        fading)``, or a mapping switched off."""
        out = [f"{h.action.voice} (held)" for h in self.held]
        for name in self.loops:
            out.append(f"{name} (loop{', fading' if name in self.fades else ''})")
        out += [f"{c.name} (off)" for c in self.piece.all_controls() if id(c) in self.disabled]
        return list(dict.fromkeys(out))

    def enabled(self, control: Control) -> bool:
        return id(control) not in self.disabled

    # ------------------------------------------------------------------ the runtime

    def count(self) -> int:
        return self._count

    def play(self, fire: Fire, action: Play) -> None:
        self._play(fire, action, self.section)

    def hold(self, fire: Fire, action: Hold) -> None:
        ends_at = fire.t + HAND_HOLD_S if fire.by_hand else None
        if endless(self._material(action.play)):
            # An endless note pattern plays on, a bar a turn, while the gesture is held.
            name = action.voice
            if name in self.loops:
                log.debug("hold %r is already playing", name)
                return
            held = _Held(action, fire, [], fire.t + action.max_s if ends_at is None else ends_at)
            lp = _Looping(action, fire, self.section, fire.t, held=held, play=self._drawn(action.play, self._owner))
            self.loops[name] = lp
            self._turn(name, lp)
            return
        events, _ = self._play(fire, action.play, self.section, hold_s=action.max_s)
        self.held.append(_Held(action, fire, events, ends_at))

    def loop(self, fire: Fire, action: Loop) -> None:
        name = action.voice
        if name in self.loops:
            log.debug("loop %r is already running", name)
            return
        lp = _Looping(action, fire, self.section, fire.t)
        self.loops[name] = lp
        self._turn(name, lp)

    def stop(self, name: str, fire: Fire) -> None:
        log.info("stop %r (t=%.1f s)", name, fire.t)
        self._stop(name, fire.t)
        self._action(fire, f"stop {name}")

    def fade(self, name: str, seconds: float, fire: Fire) -> None:
        log.info("fade %r over %g s (t=%.1f s)", name, seconds, fire.t)
        self.fades[name] = _Fading(fire.t, seconds)
        self._action(fire, f"fade {name} {seconds:g} s")

    def _action(self, fire: Fire, what: str) -> None:
        """A cue's action that plays nothing itself, in the events (``action``)."""
        marks: dict[str, Any] = {"by_hand": True} if fire.by_hand else {}
        self.emit(fire.t, "action", section=self.section, gesture=fire.name, action=what, person=fire.user_id, **marks)

    def set_enabled(self, mapping: Control | str, on: bool, fire: Fire | None = None) -> None:
        controls = self.piece.all_controls()
        chosen = [c for c in controls if c is mapping or (isinstance(mapping, str) and c.name == mapping)]
        for c in chosen:
            if on:
                self.disabled.discard(id(c))
            else:
                self.disabled.add(id(c))
        names = ", ".join(c.name for c in chosen) or str(mapping)
        log.info("mapping %s %s", names, "on" if on else "off")
        if fire is not None:
            self._action(fire, f"{'enable' if on else 'disable'} {names}")

    def call(self, action: Call, fire: Fire) -> None:
        closeness = getattr(fire.gesture, "closeness", None)
        level = float(closeness()) if callable(closeness) else 1.0
        moment = Moment(
            t=fire.t,
            section=self.section,
            gesture=fire.name,
            person=fire.user_id,
            part=fire.part,
            position=fire.position,
            speed=fire.speed_m_s,
            level=1.0 if level != level else level,
            count=self._count,
            by_hand=fire.by_hand,
            vars=self.vars,
        )
        result = action.f(moment) if action.takes_moment else action.f()
        if result is None:
            return
        owner = self._owner  # the actions it returns draw their patterns as the cue's
        for a in result if isinstance(result, (list, tuple)) else [result]:
            self.trigger(fire, as_action(a, action.where, f"the result of {action.label}()"), self.section, owner=owner)

    # ------------------------------------------------------------------ notes

    def _play(
        self,
        fire: Fire,
        action: Play,
        section: str,
        *,
        hold_s: float | None = None,
        at: float | None = None,
        quantise: Any = "play",
        voice: str | None = None,
        phrase: Phrase | None = None,
        owner: Any = None,
    ) -> tuple[list[NoteEvent], Phrase]:
        """Queue ``action``'s phrase (or ``phrase``, already made) for ``fire`` (at ``at`` instead
        of the firing's time, on ``quantise`` instead of the play's grid), its parameters'
        patterns drawn for ``owner`` (default: the cue firing); returns its notes and the phrase
        realised."""
        action = self._drawn(action, owner if owner is not None else self._owner)
        scale = action.velocity_scale(fire.speed_m_s)
        if phrase is None:
            phrase = realise(action.phrase, self.rng, self.lookup)
        semitones = action.semitones()
        if semitones:
            phrase = phrase.transpose(semitones)
        name = phrase.name or action.phrase_name
        if _generic(action.phrase, phrase):  # markov(...) written in the cue: say where
            name = f"{phrase.name} (line {action.phrase.where.line})"
        events = self.clock.schedule(
            phrase,
            fire.t if at is None else at,
            velocity_scale=scale,
            channel=action.channel,
            position=fire.position,
            source=f"{section}/{fire.name}/{name}",
            quantise=action.quantise if quantise == "play" else quantise,
        )
        if hold_s is not None:  # held: each note lasts until the release (at most hold_s)
            events = [dataclasses.replace(e, duration_s=hold_s) for e in events]
        voice = voice or action.voice
        if action.program is not None and events:
            ch = events[0].channel
            if self.programs.get(ch) != action.program:
                # Before the phrase's first note (the queue keeps equal times in order).
                self.programs[ch] = action.program
                self.schedule.queue(
                    ControlEvent(t=min(e.t for e in events), value=action.program, control=None, channel=ch)
                )
        for ev in events:
            if hold_s is not None:
                self.schedule.held.add(id(ev))
            self.schedule.queue(ev, voice)
        if at is None:  # a loop's later turns are not new triggers
            self._record(fire, section, name, scale, len(events))
        return events, phrase

    def _record(self, fire: Fire, section: str, name: str, scale: float, notes: int) -> None:
        trigger = Trigger(fire.t, section, fire.name, name, fire.user_id, fire.position, scale, by_hand=fire.by_hand)
        self.status.triggers.appendleft(trigger)
        log.debug("trigger %s → %s (person %s, dynamics %.2f)", fire.name, name, fire.user_id, scale)
        marks: dict[str, Any] = {"by_hand": True} if fire.by_hand else {}
        if fire.part is not None:
            marks["part"] = fire.part
        self.emit(
            fire.t,
            "trigger",
            section=section,
            gesture=fire.name,
            phrase=name,
            person=fire.user_id,
            position=list(fire.position) if fire.position else None,
            dynamics=round(scale, 4),
            notes=notes,
            **marks,
        )

    def _turn(self, name: str, lp: _Looping) -> None:
        """Queue the loop's next turn (the first on the play's grid, the others end to end)."""
        action = lp.action
        times = action.times
        if times is not None and lp.turns >= times:
            del self.loops[name]
            return
        # Each turn of a loop draws the play's parameter patterns afresh, from the loop's own
        # streams; a held pattern keeps what its firing drew.
        play = lp.play or self._drawn(action.play, action)
        grid = play.quantise if lp.first else None
        if grid == "default":
            grid = self.clock.quantise_default
        start = self.clock.quantise(lp.next_at, grid) if grid is not None else lp.next_at
        made = self._next_bar(lp) if endless(self._material(play)) else None
        if made is not None and not made.notes and lp.stream is None:
            del self.loops[name]  # an endless pattern that ran dry
            return
        if lp.first:
            notes, phrase = self._play(lp.fire, play, lp.section, quantise=grid, phrase=made, owner=action)
        else:
            notes, phrase = self._play(lp.fire, play, lp.section, at=start, quantise=None, phrase=made, owner=action)
        lp.last_start, lp.last_notes = start, notes
        lp.first = False
        lp.turns += 1
        # The phrase's own length (its rests count), and the gap: the next turn starts there.
        length = self.clock.seconds_at(self.clock.beats_at(start) + phrase.length_beats + action.gap_beats) - start
        if length <= 1e-6:
            log.error("%s: loop %r has nothing to repeat (a phrase of no length): it stops", action.where, name)
            del self.loops[name]
            return
        lp.next_at = start + length

    def _drawn(self, action: Play, owner: Any) -> Play:
        """``action`` with the next value of each of its parameters' patterns (as is without)."""
        if not action.patterns:
            return action
        owner = action if owner is None else owner
        values = {}
        for param, pattern in action.patterns.items():
            # A play returned by call(f) is made afresh at each firing: its line, not the object,
            # tells it apart, so that its pattern goes on where it was.
            key = (id(owner), id(pattern), param, action.where.line)
            stream = self._streams.get(key)
            if stream is None:
                rng = self._stream_rng(owner, action, param)
                stream = self._streams[key] = _Stream(owner, pattern, rng, pattern.stream(rng))
            value = next(stream.values, _END)
            if value is _END:  # a finite pattern comes round again
                stream.values = pattern.stream(stream.rng)
                value = next(stream.values, None)
            values[param] = value
        return action.drawn(values)

    def _stream_rng(self, owner: Any, action: Play, param: str) -> np.random.Generator:
        """A generator of its own for a parameter's pattern: from the performance's seed and
        the lines the cue and the play were written on (not the script's path: the same piece
        run by name or by path draws the same)."""
        lines = owner if isinstance(owner, tuple) else (owner,)
        label = "|".join([self.section, *(str(getattr(a, "where", Where()).line) for a in lines)])
        label += f"|{action.where.line}|{param}"
        n = self._labels[label] = self._labels.get(label, -1) + 1
        seq = np.random.SeedSequence(self._entropy, spawn_key=(zlib.crc32(f"{label}#{n}".encode()),))
        return np.random.default_rng(seq)

    def _material(self, action: Play) -> Any:
        return self.piece.phrases.get(action.phrase) if isinstance(action.phrase, str) else action.phrase

    def _next_bar(self, lp: _Looping) -> Phrase:
        """The next bar of an endless note pattern (``kuatro.music.patterns``' protocol: events
        with ``onset_beats`` from the stream's start and ``notes()``), from where the last turn
        left it; an event that starts in a bar belongs to it (it may sound into the next). A
        held pattern's turn is its next event."""
        material = self._material(lp.action.play)
        if lp.stream is None and lp.turns == 0:
            lp.stream = material.stream(self.rng)
        bar = self.clock.beats_per_bar
        start, end = lp.base_beats, lp.base_beats + bar
        # A held pattern takes one event a turn, queued in the frame it falls due: none is
        # queued beyond the frame its gesture is let go in.
        one = lp.held is not None
        notes = []
        while lp.stream is not None:
            ev, lp.carry = lp.carry, None
            if ev is None:
                ev = next(lp.stream, None)
            if ev is None:
                lp.stream = None  # it ended after all
                break
            if ev.onset_beats >= end - 1e-9:
                lp.carry = ev
                break
            notes += [n._replace(onset_beats=n.onset_beats - start) for n in ev.notes()]
            if one:
                end = ev.onset_beats + ev.duration_beats
                break
        lp.base_beats = end
        return Phrase(notes, end - start, getattr(material, "name", "") or lp.action.voice)

    def lookup(self, name: str) -> Phrase:
        """The phrase the score names ``name`` (material realised now)."""
        value: Any = self.piece.phrases[name]
        if isinstance(value, Phrase):
            # The events name a phrase by its key in the score.
            if name not in self._named:
                self._named[name] = value if value.name == name else value.named(name)
            return self._named[name]
        p = realise(value, self.rng, self.lookup)
        return p if p.name and not _generic(value, p) else p.named(name)

    def _shape(self, ev: NoteEvent, voice: str) -> NoteEvent | None:
        """A note of a voice that fades: quieter the later it starts; None once faded out."""
        fading = self.fades.get(voice)
        if fading is None or ev.t < fading.start:
            return ev
        left = 1.0 - (ev.t - fading.start) / fading.seconds
        if left <= 0:
            return None
        return dataclasses.replace(ev, velocity=max(1, round(ev.velocity * left)))

    def _still_held(self, h: _Held, m: Motion, *, by_dancer: bool = False) -> bool:
        """Whether ``h`` sounds on at ``m``: until its fixed end (a key's hold, or
        ``max_s``), and, ``by_dancer``, while the person who made the gesture holds it."""
        if h.ends_at is not None and m.t >= h.ends_at - 1e-9:
            return False
        if h.ends_at is not None and not by_dancer:
            return True
        gesture = h.fire.gesture
        held = gesture.held(m) if hasattr(gesture, "held") else np.zeros(len(m), bool)
        if h.fire.user_id is None:  # who="all"
            return bool(len(m) and held.all())
        rows = np.flatnonzero(m.user_ids == h.fire.user_id)
        return bool(len(rows) and held[rows[0]])

    def _release(self, h: _Held, t: float) -> None:
        for ev in h.notes:
            self.schedule.release(ev, t, h.action.voice)

    def _stop(self, name: str, t: float) -> None:
        self.loops.pop(name, None)
        self.fades.pop(name, None)
        keep = []
        for h in self.held:
            if h.action.voice == name:
                self._release(h, t)
            else:
                keep.append(h)
        self.held = keep
        self.schedule.drop_voice(name)
        for ev, voice in self.schedule.sounding_now(t, name):
            self.schedule.release(ev, t, voice)


def _generic(material: Any, phrase: Phrase) -> bool:
    """Whether ``phrase`` carries only its material's default name (``markov`` for every
    ``markov(...)`` not given a ``name=``): the log and the events then name it better."""
    return isinstance(material, Markov) and material.name == "markov" and phrase.name == "markov"


class _SectionStart:
    """What a section's own loops are fired by."""

    def __init__(self, section: str) -> None:
        self.name = f"start of {section}"
