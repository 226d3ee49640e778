"""The performance: scene frames in, sections and sound out.

For each ``SceneFrame``: the current section's gestures are evaluated; a firing transition moves
to the next section; firing cues schedule their phrases on the musical clock; the notes that are
due go to the sound views, the frame to the scene views, through one ``ViewHost`` (every call
guarded: a failing view is logged and disabled, the show goes on). A stop for any reason (end of
the piece, ``--duration``, Ctrl-C) closes the views so that no note is left hanging.

Time is performance time: seconds since the performance began on the run's clock (virtual under
``--fast``), so the same seed gives the same events and the same MIDI bytes.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import logging
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kuatro.clock import Clock
from kuatro.errors import PieceError
from kuatro.music.clock import MusicalClock
from kuatro.music.midifile import seconds_to_tick
from kuatro.music.phrase import Phrase
from kuatro.piece.gestures import Fire, Motion, MotionTracker
from kuatro.piece.material import realise
from kuatro.piece.score import Piece, Play, Section
from kuatro.scene import SceneFrame
from kuatro.sound import ControlEvent, NoteEvent, SoundEvent
from kuatro.view import View
from kuatro.viewhost import Show, ViewHost

log = logging.getLogger("kuatro.perform")

NEAR_MISS = 0.7  # a rise this close to the threshold that falls back is a near miss …
NEAR_MISS_RESET = 0.3  # … once it has fallen back this far

Listener = Callable[[float, str, dict[str, Any]], None]
"""Called with (performance time, event kind, fields) for every event of the performance."""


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
    """What the live display shows."""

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


class Performance:
    """One performance of ``piece``.

    :param seed: seeds every stochastic choice of the piece (``np.random.default_rng``).
    :param views: the views; sound-capable ones get notes, scene-capable ones get frames, every
        one a ``tick`` per frame (``kuatro.viewhost`` has the contract).
    :param listeners: event callbacks (the events file, the display).
    :param strict: re-raise a view's exception instead of disabling it (tests).
    :param show: what the views may read of the run (core, server, clock, ...); the
        performance adds itself.
    :param reload: called at each section boundary; returns a new ``Piece`` to continue with
        (``--watch``), or None.
    :param from_section: begin at this section instead of the first (a rehearsal).
    :param keys: polled once per frame for the keys pressed since (``kuatro.piece.keys``):
        a digit fires that cue of the section by hand, ``n`` its transition.
    """

    def __init__(
        self,
        piece: Piece,
        *,
        seed: int = 0,
        views: Iterable[View] = (),
        listeners: Iterable[Listener] = (),
        strict: bool = False,
        reload: Callable[[], Piece | None] | None = None,
        show: Show | None = None,
        from_section: str | None = None,
        keys: Callable[[], list[str]] | None = None,
    ) -> None:
        self.piece = piece
        if from_section is not None:
            names = [s.name for s in piece.sections]
            if from_section not in names:
                from kuatro.piece.where import did_you_mean

                raise PieceError(f"--from-section {from_section!r}: no such section{did_you_mean(from_section, names)} (sections: {', '.join(names)})")
        self.from_section = from_section
        self.keys = keys
        self.played: list[tuple[str, float, str]] = []  # (section, entered at, how it ended)
        piece.reset()  # a piece object may be performed more than once in a process
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        show = show if show is not None else Show()
        show.performance = self
        self.host = ViewHost(views, strict=strict, show=show)
        self.listeners = list(listeners)
        self.strict = strict
        self.reload = reload
        self.tracker = MotionTracker()
        self.clock = MusicalClock(piece.tempo, beats_per_bar=piece.beats_per_bar, quantise=piece.quantise)
        self.status = Status(title=piece.title, sections=len(piece.sections))
        self.section: Section | None = None
        self.section_start = 0.0
        self.start_t: float | None = None
        self.ended: str = ""
        self._pending: list[tuple[float, int, SoundEvent]] = []
        self._seq = itertools.count()
        self._last_motion: Motion | None = None
        self._closed = False
        self.notes_played = 0  # notes that sound: a unison (below) is not one more
        self.notes_merged = 0
        self._struck: dict[tuple[int, int], tuple[int, NoteEvent]] = {}  # (channel, pitch) -> (tick, note)
        self._sounding_until = 0.0
        self._named: dict[str, Phrase] = {}
        self._programs: dict[int, int] = {}  # channel -> the program it plays now
        self._peaks: dict[str, float] = {}  # gesture -> the highest closeness since it was low
        self._followers = piece.followers()  # what the plays read, updated every frame
        self.summary = ""
        #: Per gesture of the section: (level, threshold, unit) when it has a measure (``--debug``).
        self.near: dict[str, tuple[float, float]] = {}

    # ------------------------------------------------------------------ events

    def _emit(self, t: float, event: str, **fields: Any) -> None:
        for listener in list(self.listeners):
            listener(t, event, fields)

    # ------------------------------------------------------------------ the loop

    def run(self, frames: Iterable[SceneFrame], clock: Clock, *, duration_s: float | None = None) -> str:
        """Perform over ``frames`` (from a ``Pipeline``), then let the last notes ring and close
        the views. Returns why it ended: ``piece`` (the last section ended), ``duration``,
        ``frames`` (the sensors or the choreography ended) or ``interrupted`` (Ctrl-C). Any other
        exception propagates after the views are closed."""
        self.begin(clock.now())
        iterator = iter(frames)
        reason = "frames"
        try:
            try:
                for frame in iterator:
                    self.step(frame)
                    if self.ended:
                        reason = self.ended
                        break
                    if duration_s is not None and self.now(frame.t) >= duration_s - 1e-9:
                        reason = "duration"
                        break
            finally:
                close = getattr(iterator, "close", None)
                if close is not None:
                    close()  # stops the pipeline's sensors
            if reason == "piece":
                self.ring_out(clock)
        except KeyboardInterrupt:
            reason = "interrupted"
        except BaseException:
            reason = "error"
            raise
        finally:
            # Whatever happened, the views close: every sounding note ends.
            self.finish(clock.now(), reason)
        return reason

    def now(self, t: float) -> float:
        """Performance time of clock time ``t``."""
        return t - (self.start_t if self.start_t is not None else t)

    def begin(self, start_t: float) -> None:
        """The performance starts at clock time ``start_t``."""
        self.start_t = start_t
        try:
            # A port or file the user asked for that cannot be had (KuatroError) is theirs to
            # fix, before the show rather than silently during it: the host closes the views
            # already open and re-raises.
            self.host.open()
        except BaseException:
            self._closed = True
            raise
        self._emit(
            0.0, "start", piece=self.piece.title, seed=self.seed, sections=[s.name for s in self.piece.sections],
            tempo=self.piece.tempo,
        )  # fmt: skip
        piece = self.piece
        # What a DAW reads off the file: the metre, then each channel's instrument before any
        # note (the piece's own, never a view's default first).
        bpb = piece.beats_per_bar
        num, den = (int(bpb), 4) if float(bpb).is_integer() else (int(round(bpb * 2)), 8)
        self._queue(ControlEvent(t=0.0, value=num, control=den, kind="metre", name="metre"))
        channels = sorted({p.channel or 0 for s in piece.sections for p in s.plays()} | set(piece.programs) or {0})
        for ch in channels:
            program = piece.programs.get(ch, piece.program)
            if program is not None:
                self._programs[ch] = program
                self._queue(ControlEvent(t=0.0, value=program, control=None, channel=ch))

    def step(self, frame: SceneFrame) -> None:
        """One scene frame: gestures, transitions, cues, due notes, views."""
        if self.start_t is None:
            self.begin(frame.t)
        t = self.now(frame.t)
        m = self.tracker.update(_at(frame, t))
        self._last_motion = m
        # Notes that fell due since the last frame go first, so that the events stay in time
        # order; the notes of this frame's triggers that are due at once follow below.
        self._deliver(t)
        if self.section is None and not self.ended:
            first = self.piece.section(self.from_section) if self.from_section else self.piece.sections[0]
            self._enter(first, m)
        elif self.section is not None:
            self._transition(m, by_hand="n" in self._keys_now(m))
        if self.section is not None and not self.ended:
            by_hand = self._keys_now(m)
            for k, cue in enumerate(self.section.cues):
                fires = cue.gesture.fires(m)
                if str(k + 1) in by_hand and not fires:
                    fires = [self._hand_fire(cue.gesture, m)]
                for fire in fires:
                    for action in cue.actions:
                        self._trigger(fire, action)
            self._continuous(m)
            self._near_misses(m)
        self._deliver(t)
        self.host.update(frame if frame.t == t else _at(frame, t))
        self.host.tick(t)
        self._status(t, m)

    def _keys_now(self, m: Motion) -> set[str]:
        """The keys pressed since the last frame (polled once per frame)."""
        if getattr(self, "_keys_step", None) != m.step:
            self._keys_step = m.step
            self._keys_pressed = set(self.keys()) if self.keys is not None else set()
        return self._keys_pressed

    def _hand_fire(self, gesture: Any, m: Motion) -> Fire:
        """A firing made by hand (a key): at the first person's focus joint, at mid dynamics."""
        pos = None
        if len(m):
            focus = getattr(gesture, "focus", 0)
            p = m.positions[0, focus]
            pos = None if np.isnan(p).any() else (float(p[0]), float(p[1]), float(p[2]))
        log.info("by hand: %s", gesture.name)
        return Fire(gesture, m.t, int(m.user_ids[0]) if len(m) else None, pos, 1.0)

    def _near_misses(self, m: Motion) -> None:
        """How close each thresholded gesture of the section is to holding (``status.near``:
        0 at its release level, 1 at its threshold); under ``--debug`` a near miss — a rise to
        within ``NEAR_MISS`` of the threshold that falls back without firing — is logged."""
        assert self.section is not None
        near = self.status.near
        near.clear()
        for top in self.section.gestures():
            for g in top.walk():
                closeness = getattr(g, "closeness", None)
                if closeness is None:
                    continue
                c = closeness()
                if c != c:  # NaN: no one seen
                    continue
                near[g.name] = c
                peak = self._peaks.get(g.name, 0.0)
                if c >= 1.0:
                    self._peaks[g.name] = 0.0  # it held: not a miss
                elif c > peak:
                    self._peaks[g.name] = c
                elif c < NEAR_MISS_RESET and peak >= NEAR_MISS:
                    self._peaks[g.name] = 0.0
                    if log.isEnabledFor(logging.DEBUG):  # --debug: in the log and the events file
                        log.debug("near miss at %.1f s: %s reached %.0f%% of its threshold", m.t, g.name, 100 * peak)
                        self._emit(m.t, "near-miss", gesture=g.name, closeness=round(peak, 3))
                elif c < NEAR_MISS_RESET:
                    self._peaks[g.name] = 0.0

    def _continuous(self, m: Motion) -> None:
        """The piece's and the section's continuous mappings, and every ``follow`` of a play:
        read once per frame (smoothing needs every frame), sent at their bounded rates."""
        assert self.section is not None
        for f in self._followers:
            f.update(m)
        for c in [*self.piece.controls, *self.section.controls]:
            ev = c.step(m)
            if ev is None:
                continue
            if ev.kind == "tempo":
                self.clock.set_tempo(ev.level, at_s=m.t)
            self._queue(ev)  # the views have it (the MIDI file, /kuatro/control); not the events file

    def _status(self, t: float, m: Motion) -> None:
        s = self.status
        s.t = t
        s.section_t = t - self.section_start
        s.people = len(m)
        s.notes = self.notes_played

    # ------------------------------------------------------------------ sections

    def _enter(self, section: Section, m: Motion) -> None:
        self.section = section
        self.section_start = m.t
        tempo = section.tempo or self.piece.tempo
        if tempo != self.clock.tempo_at(m.t):
            self.clock.set_tempo(tempo, at_s=m.t)
        at = m.t if self.played else 0.0  # the first section begins the file
        self._queue(ControlEvent(t=at, value=round(tempo), kind="tempo", name="tempo", level=float(tempo)))
        self._queue(ControlEvent(t=at, value=0, kind="marker", name=section.name))
        self.played.append((section.name, m.t, ""))
        for c in section.controls:
            c.reset()  # a section's mapping starts afresh each time it is active
        for g in section.gestures():
            g.prime(m)
        index = self.piece.sections.index(section)
        self.status.section, self.status.section_index = section.name, index
        log.info("section %d/%d: %s (t=%.1f s)", index + 1, len(self.piece.sections), section.name, m.t)
        self._emit(m.t, "section", section=section.name, index=index)

    def _transition(self, m: Motion, *, by_hand: bool = False) -> None:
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
            fire = self._hand_fire(until.gesture if until and until.gesture else _TIMEOUT, m)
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
        self._emit(
            m.t, "transition", section=section.name, to=nxt.name if nxt else None,
            gesture=fire.name if fire else "timeout",
        )  # fmt: skip
        if until is not None and until.play is not None:
            self._trigger(fire or Fire(until.gesture or _TIMEOUT, m.t, None, None, 0.0), until.play)  # type: ignore[arg-type]
        if nxt is not None and self.reload is not None:
            nxt = self._reloaded(nxt)
        if nxt is None:
            self.section = None
            self.ended = "piece"
            self.status.ended = "piece"
            return
        self._enter(nxt, m)

    def _reloaded(self, nxt: Section) -> Section:
        assert self.reload is not None
        piece = self.reload()
        if piece is None:
            return nxt
        log.info("piece reloaded from %s", piece.path)
        piece.reset()
        names = [s.name for s in piece.sections]
        self.piece = piece
        self._followers = piece.followers()
        self.status.title, self.status.sections = piece.title, len(piece.sections)
        if nxt.name in names:
            return piece.section(nxt.name)
        return piece.sections[min(len(piece.sections) - 1, max(0, self.status.section_index + 1))]

    # ------------------------------------------------------------------ sound

    def _trigger(self, fire: Fire, action: Play) -> None:
        try:
            self._play(fire, action)
        except (PieceError, ValueError, TypeError) as e:
            # Chance can draw material that cannot sound (a transposition out of range): that
            # cue stays silent this time, the show goes on.
            if self.strict:
                raise
            log.error("%s: %s → %s failed: %s", action.where, fire.name, action.phrase_name, e)

    def _play(self, fire: Fire, action: Play) -> None:
        section = self.section.name if self.section is not None else ""
        scale = action.velocity_scale(fire.speed_m_s)
        phrase = realise(action.phrase, self.rng, self._lookup)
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
            if self._programs.get(ch) != action.program:
                # Before the phrase's first note (the queue keeps equal times in order).
                self._programs[ch] = action.program
                self._queue(ControlEvent(t=min(e.t for e in events), value=action.program, control=None, channel=ch))
        for ev in events:
            self._queue(ev)
        trigger = Trigger(fire.t, section, fire.name, name, fire.user_id, fire.position, scale)
        self.status.triggers.appendleft(trigger)
        log.debug("trigger %s → %s (person %s, dynamics %.2f)", fire.name, name, fire.user_id, scale)
        self._emit(
            fire.t, "trigger", section=section, gesture=fire.name, phrase=name, person=fire.user_id,
            position=list(fire.position) if fire.position else None, dynamics=round(scale, 4), notes=len(events),
        )  # fmt: skip

    def _lookup(self, name: str) -> Phrase:
        value = self.piece.phrases[name]
        if isinstance(value, Phrase):
            # The events name a phrase by its key in the score.
            if name not in self._named:
                self._named[name] = value if value.name == name else value.named(name)
            return self._named[name]
        p = realise(value, self.rng, self._lookup)
        return p if p.name else p.named(name)

    def _queue(self, ev: SoundEvent) -> None:
        heapq.heappush(self._pending, (ev.t, next(self._seq), ev))

    def _deliver(self, t: float) -> None:
        """Every queued sound event due by ``t``, in time order, to the sound views."""
        while self._pending and self._pending[0][0] <= t + 1e-9:
            _, _, ev = heapq.heappop(self._pending)
            if isinstance(ev, NoteEvent) and self._unison(ev):
                continue
            self.host.play(ev)
            if isinstance(ev, NoteEvent):
                self.notes_played += 1
                self.status.notes = self.notes_played
                self._sounding_until = max(self._sounding_until, ev.t + ev.duration_s)
                self._emit(
                    ev.t, "note", pitch=ev.pitch, velocity=ev.velocity, duration=ev.duration_s,
                    channel=ev.channel, source=ev.source,
                )  # fmt: skip

    def _unison(self, ev: NoteEvent) -> bool:
        """Whether ``ev`` strikes a key that a note struck at the same MIDI tick holds: MIDI
        cannot sound one key twice, so the two are one note, as long as the longer (as in the
        MIDI file, ``note_schedule``). It is then played to the views at the first note's time
        (so that a live port merges it too), but not counted or written as a note, and the log
        says so: one count of notes everywhere (issue 11)."""
        key = (min(15, max(0, ev.channel)), min(127, max(0, ev.pitch)))
        tick = seconds_to_tick(ev.t)
        struck = self._struck.get(key)
        if struck is None or struck[0] != tick:
            self._struck[key] = (tick, ev)
            return False
        first = struck[1]
        self.notes_merged += 1
        log.info(
            "t=%.3f s: pitch %d on channel %d struck twice at once (%s and %s): one note, %.3f s long",
            ev.t, ev.pitch, ev.channel, first.source or "?", ev.source or "?", max(first.duration_s, ev.duration_s),
        )  # fmt: skip
        if ev.duration_s > first.duration_s:
            self.host.play(dataclasses.replace(ev, t=first.t))
            self._sounding_until = max(self._sounding_until, first.t + ev.duration_s)
        return True

    def ring_out(self, clock: Clock) -> None:
        """After the last section: play what is still queued, each at its time, and wait for the
        last note to end, so that the MIDI file and the audio hold the whole tail."""
        assert self.start_t is not None
        while self._pending:
            t_next = self._pending[0][0]
            clock.sleep_until(self.start_t + t_next)
            self._deliver(t_next)
            self.host.tick(t_next)
        end = max(self.now(clock.now()), self._sounding_until)
        clock.sleep_until(self.start_t + end)
        self._deliver(end)
        self.host.tick(end)

    def finish(self, now: float, reason: str) -> None:
        """End: flush the views' note-offs, close them, emit ``end``. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        t = max(self.now(now), self.status.t)
        self.host.tick(t)
        self.ended = self.ended or reason
        self.status.ended = reason
        self.status.t = t
        self.status.notes = self.notes_played
        # Before the views close: an osc view sends /kuatro/end, so a patch can release its voices.
        self._emit(t, "end", reason=reason, section=self.section.name if self.section else None, notes=self.notes_played)
        self.host.close()
        merged = f" ({self.notes_merged} more merged into unisons)" if self.notes_merged else ""
        log.info("end (%s) at t=%.1f s: %d notes%s", reason, t, self.notes_played, merged)
        self.summary = self.summarise(reason, t)


    def summarise(self, reason: str, t: float) -> str:
        """In words: why the performance ended, which sections played (and how each ended),
        and which never did."""
        why = {
            "piece": "the last section ended", "duration": "--duration was reached",
            "frames": "the choreography (or the sensors) ended", "interrupted": "it was interrupted",
            "error": "of an error",
        }.get(reason, reason)  # fmt: skip
        lines = [f"{self.piece.title}: ended at {t:.1f} s because {why}; {self.notes_played} notes."]
        planned = self.piece.planned_starts
        offset = planned.get(self.from_section, 0.0) if self.from_section else 0.0
        for name, entered, how in self.played:
            # The choreography's plan, where it has one: how far the dancers drifted from it.
            plan = f" (planned {planned[name] - offset:.1f} s)" if name in planned and self.piece.plans_sections else ""
            lines.append(f"  played {name!r} from {entered:.1f} s{plan}, {how or 'still playing at the end'}")
        seen = {name for name, _, _ in self.played}
        missing = [s.name for s in self.piece.sections if s.name not in seen]
        if missing:
            lines.append("  never played: " + ", ".join(repr(n) for n in missing))
        else:
            lines.append("  every section played")
        return "\n".join(lines)


class _Timeout:
    name = "timeout"


_TIMEOUT = _Timeout()


def _at(frame: SceneFrame, t: float) -> SceneFrame:
    """The frame with its time replaced by performance time."""
    return SceneFrame(
        t=t, user_ids=frame.user_ids, positions=frame.positions, confidence=frame.confidence, hands=frame.hands,
        new_users=frame.new_users, lost_users=frame.lost_users, new_user_centres=frame.new_user_centres,
    )  # fmt: skip


