"""The performance: scene frames in, sections and sound out.

For each ``SceneFrame``: the current section's gestures are evaluated; a firing transition moves
to the next section; firing cues schedule their phrases on the musical clock; the notes that are
due go to the sound views, the frame to the scene views, through one ``ViewHost`` (every call
guarded: a failing view is logged and disabled, the show goes on). A stop for any reason (end of
the piece, ``--duration``, Ctrl-C) closes the views so that no note is left hanging.

Time is performance time: seconds since the performance began on the run's clock (virtual under
``--fast``), so the same seed gives the same events and the same MIDI bytes.

``Performance`` is the one object commands and views use; its parts live by concern in
``sections`` (the section state machine and transitions), ``cues`` (firings made sound),
``schedule`` (sound events in time order, delivered to the views), ``byhand`` (keys) and
``near_misses`` (``--debug``), ``summary`` (the end in words), ``status`` (what the displays
read) and ``listeners`` (``subscribe``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from kuatro.clock import Clock
from kuatro.music.clock import MusicalClock
from kuatro.piece.byhand import HandKeys
from kuatro.piece.cues import CuePlayer
from kuatro.piece.gestures import Fire, Motion, MotionTracker
from kuatro.piece.listeners import Listener, Listeners
from kuatro.piece.live_edit import changes, graft
from kuatro.piece.near_misses import NearMisses
from kuatro.piece.outages import Outages
from kuatro.piece.people import People
from kuatro.piece.schedule import Schedule
from kuatro.piece.score import Piece, Play, Section
from kuatro.piece.sections import Sections
from kuatro.piece.status import Status, Trigger
from kuatro.piece.summary import error_words, stop_words, summarise
from kuatro.scene import SceneFrame
from kuatro.sound import ControlEvent
from kuatro.view import View
from kuatro.viewhost import Show, ViewHost

log = logging.getLogger("kuatro.perform")

WATCH_S = 0.5  # --watch looks at the script this often (performance seconds) during a section

__all__ = ["Listener", "Performance", "Status", "Trigger"]


class Performance:
    """One performance of ``piece``.

    :param seed: seeds every stochastic choice of the piece (``np.random.default_rng``).
    :param views: the views; sound-capable ones get notes, scene-capable ones get frames, every
        one a ``tick`` per frame (``kuatro.viewhost`` has the contract).
    :param listeners: event callbacks (the events file, the display); more with ``subscribe``.
    :param strict: re-raise a view's exception instead of disabling it (tests).
    :param show: what the views may read of the run (core, server, clock, ...); the
        performance adds itself.
    :param reload: called at each section boundary; returns a new ``Piece`` to continue with
        (``--watch``), or None.
    :param from_section: begin at this section instead of the first (a rehearsal).
    :param keys: polled once per frame for the keys pressed since (``kuatro.piece.keys``):
        a digit fires that cue of the section by hand, ``n`` its transition.
    :param source_ends: what the end of the frames means, for the summary ("the choreography
        ended", "the sensors ended (replay:take.json)"); by default ``summary.REASONS``' words.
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
        source_ends: str | None = None,
    ) -> None:
        self.piece = piece
        self.source_ends = source_ends
        self.why = ""  # the words of the end's reason when more is known (summary.summarise)
        if from_section is not None:
            # A name, a number (2) or the numeral a name begins with (II): the full name from here on.
            from_section = piece.find_section(from_section).name
        self.from_section = from_section
        self.keys = keys
        piece.reset()  # a piece object may be performed more than once in a process
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        show = show if show is not None else Show()
        show.performance = self
        self.host = ViewHost(views, strict=strict, show=show)
        # With a fusion core behind the frames: what the performance went without (issue 18).
        self.outages = Outages(show.core, self._emit, self.now) if show.core is not None else None
        self._listeners = Listeners(listeners)
        self.strict = strict
        self.tracker = MotionTracker()
        self.clock = MusicalClock(piece.tempo, beats_per_bar=piece.beats_per_bar, quantise=piece.quantise)
        self.status = Status(title=piece.title, sections=len(piece.sections), planned_s=piece.planned_length_s)
        self.start_t: float | None = None
        self.last_motion: Motion | None = None
        self._keys_told = -1
        self._closed = False
        self._followers = piece.followers()  # what the plays read, updated every frame
        self.summary = ""
        self.schedule = Schedule(self.host, self._emit)
        self.cues = CuePlayer(
            piece,
            rng=self.rng,
            clock=self.clock,
            schedule=self.schedule,
            status=self.status,
            emit=self._emit,
            strict=strict,
        )
        self.hand = HandKeys(keys)
        self.near_misses = NearMisses(self._emit)
        self.people = People(self._emit, _minutes)
        self.sections = Sections(
            piece,
            clock=self.clock,
            schedule=self.schedule,
            status=self.status,
            emit=self._emit,
            trigger=self._trigger,
            hand_fire=self.hand.fire,
            reload=reload,
            on_piece=self._reloaded,
            on_enter=self.cues.start_section,
            on_leave=self.cues.end_section,
        )
        self._fired: dict[int, int] = {}  # cue (by id) -> how many times it has fired
        self._watched_at = 0.0

    # ------------------------------------------------------------------ what others read

    @property
    def section(self) -> Section | None:
        """The section playing now (None before the first and after the last)."""
        return self.sections.section

    @property
    def section_start(self) -> float:
        return self.sections.section_start

    @property
    def played(self) -> list[tuple[str, float, str]]:
        """``(section, entered at, how it ended)`` of every section so far."""
        return self.sections.played

    @property
    def ended(self) -> str:
        """Why the performance ended ("" while it runs)."""
        return self.sections.ended

    @property
    def notes_played(self) -> int:
        return self.schedule.notes_played

    @property
    def notes_merged(self) -> int:
        return self.schedule.notes_merged

    @property
    def reload(self) -> Callable[[], Piece | None] | None:
        return self.sections.reload

    @property
    def near(self) -> dict[str, float]:
        """Per gesture of the section: how close it is to holding (``--debug``)."""
        return self.status.near

    @property
    def listeners(self) -> tuple[Listener, ...]:
        """The listeners, in order (read only: ``subscribe`` adds one and gives its removal)."""
        return tuple(self._listeners.entries)

    @property
    def _last_motion(self) -> Motion | None:  # the name the display read before ``last_motion``
        return self.last_motion

    # ------------------------------------------------------------------ events

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(t, event, fields)`` for every event of the performance from now on
        (the events of ``kuatro.piece.events``); returns the call that unsubscribes it
        (idempotent). The one way for views and commands to follow a performance."""
        return self._listeners.subscribe(listener)

    def _emit(self, t: float, event: str, **fields: Any) -> None:
        self._listeners.emit(t, event, **fields)

    # ------------------------------------------------------------------ the loop

    def run(self, frames: Iterable[SceneFrame], clock: Clock, *, duration_s: float | None = None) -> str:
        """Perform over ``frames`` (from a ``Pipeline``), then let the last notes ring and close
        the views. Returns why it ended: ``piece`` (the last section ended), ``duration``,
        ``frames`` (the sensors or the choreography ended) or ``interrupted`` (Ctrl-C, or a
        ``summary.Stopped`` signal). Any other exception propagates after the views are closed
        (``error``, the summary naming it)."""
        self.begin(clock.now())
        iterator = iter(frames)
        reason = "frames"
        last_t = gap = None
        try:
            try:
                for frame in iterator:
                    self.step(frame)
                    if last_t is not None:
                        gap = frame.t - last_t
                    last_t = frame.t
                    if self.ended:
                        reason = self.ended
                        break
                    if duration_s is not None and self.now(frame.t) >= duration_s - 1e-9:
                        reason = "duration"
                        break
                else:
                    # Frames that stop at --duration stop short of it by up to a frame (a fixed
                    # tick that does not divide it, or frames that follow the network's datagrams
                    # and end when the time is up): that is still the duration's end, not the
                    # sensors' (issue 18: "--duration 70" said "the choreography ended").
                    if duration_s is not None and last_t is not None:
                        reached = max(clock.now(), last_t + (gap or 0.0))
                        if self.now(reached) >= duration_s - 1e-9:
                            reason = "duration"
            finally:
                close = getattr(iterator, "close", None)
                if close is not None:
                    close()  # stops the pipeline's sensors
            if reason == "frames" and self.source_ends:
                self.why = self.source_ends
            if reason == "piece":
                self.ring_out(clock)
        except KeyboardInterrupt as e:
            reason = "interrupted"
            self.why = stop_words(e)
        except BaseException as e:
            reason = "error"
            self.why = error_words(e)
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
        piece = self.piece
        self._emit(
            0.0,
            "start",
            piece=piece.title,
            seed=self.seed,
            sections=[s.name for s in piece.sections],
            tempo=piece.tempo,
        )
        # What a DAW reads off the file: the metre, then each channel's instrument before any
        # note (the piece's own, never a view's default first).
        bpb = piece.beats_per_bar
        num, den = (int(bpb), 4) if float(bpb).is_integer() else (int(round(bpb * 2)), 8)
        self.schedule.queue(ControlEvent(t=0.0, value=num, control=den, kind="metre", name="metre"))
        channels = sorted(
            {c for s in piece.sections for p in s.plays() for c in p.channels()} | set(piece.programs) or {0}
        )
        for ch in channels:
            program = piece.programs.get(ch, piece.program)
            if program is not None:
                self.cues.programs[ch] = program
                self.schedule.queue(ControlEvent(t=0.0, value=program, control=None, channel=ch))

    def step(self, frame: SceneFrame) -> None:
        """One scene frame: gestures, transitions, cues, due notes, views."""
        if self.start_t is None:
            self.begin(frame.t)
        t = self.now(frame.t)
        if self.outages is not None:
            self.outages.update(t)
        m = self.tracker.update(_at(frame, t))
        self.last_motion = m
        self.people.update(frame, m)
        # Notes that fell due since the last frame go first, so that the events stay in time
        # order; the notes of this frame's triggers that are due at once follow below.
        self.schedule.deliver(t)
        sections = self.sections
        if sections.section is None and not sections.ended:
            first = self.piece.section(self.from_section) if self.from_section else self.piece.sections[0]
            sections.enter(first, m)
        elif sections.section is not None:
            sections.transition(m, by_hand="n" in self.hand.now(m))
        if self.reload is not None and sections.section is not None and t - self._watched_at >= WATCH_S - 1e-9:
            self._watched_at = t
            edited = self.reload()
            if edited is not None:
                self.live_edit(edited, m)
        section = sections.section
        if section is not None and not sections.ended:
            by_hand = self.hand.now(m)
            if by_hand:
                self._unknown_keys(by_hand, section, m)
            for k, cue in enumerate(section.cues):
                fires = cue.gesture.fires(m)
                if str(k + 1) in by_hand and not fires:
                    fires = [self.hand.fire(cue.gesture, m)]
                for fire in fires:
                    count = self._fired[id(cue)] = self._fired.get(id(cue), 0) + 1
                    self.cues.fire_cue(fire, cue.actions, count, section.name)
            self.cues.update(m)
            self._continuous(m, section)
            self.near_misses.update(section.gestures(), m, self.status.near, section.name)
        self.schedule.deliver(t)
        self.host.update(frame if frame.t == t else _at(frame, t))
        self.host.tick(t)
        self._status(t, m)

    def _unknown_keys(self, keys: set[str], section: Section, m: Motion) -> None:
        """A digit with no cue behind it says so (once per press), rather than doing nothing."""
        if self._keys_told == m.step:
            return
        self._keys_told = m.step
        n = len(section.cues)
        for key in sorted(k for k in keys if k.isdigit() and not 1 <= int(k) <= n):
            which = f"its cues are 1–{n}" if n > 1 else ("its one cue is 1" if n == 1 else "it has no cues")
            log.warning("key %s: section %r has no cue %s (%s)", key, section.name, key, which)

    def _trigger(self, fire: Fire, action: Play) -> None:
        self.cues.trigger(fire, action, self.section.name if self.section is not None else "")

    def _reloaded(self, piece: Piece) -> None:
        """``--watch`` gave a new piece at a section boundary."""
        self.piece = piece
        self.cues.piece = piece
        self.cues.forget_phrases()
        self._followers = piece.followers()
        self.status.planned_s = piece.planned_length_s

    def live_edit(self, piece: Piece, m: Motion) -> None:
        """``--watch`` gave an edited script in the middle of a section: its phrases, mappings,
        loops and cue actions take over now; the section's gestures keep their state
        (``kuatro.piece.live_edit``). Without the playing section the edit waits for the boundary."""
        old_piece, old = self.piece, self.section
        assert old is not None
        names = [s.name for s in piece.sections]
        if old.name not in names:
            log.warning(
                "--watch: section %r is gone from the edited script: it plays on, the edit applies at its end", old.name
            )
            self.sections.pending = piece
            return
        piece.reset()
        new = piece.section(old.name)
        what = changes(old_piece, piece, old, new)
        graft(old, new, m)
        off = {c.name for c in old_piece.all_controls() if not self.cues.enabled(c)}
        self.sections.piece = piece
        self.sections.section = new
        self._reloaded(piece)
        self.cues.disabled = {id(c) for c in piece.all_controls() if c.name in off}
        self.cues.adopt(new, m)
        self.sections.show(new)
        said = "; ".join(what) or "nothing that plays changed"
        log.info("--watch: %r now plays the edit (t=%.1f s): %s", new.name, m.t, said)
        self._emit(m.t, "edit", section=new.name, changed=what)

    def _continuous(self, m: Motion, section: Section) -> None:
        """The piece's and the section's continuous mappings, and every ``follow`` of a play:
        read once per frame (smoothing needs every frame), sent at their bounded rates."""
        for f in self._followers:
            f.update(m)
        for c in [*self.piece.controls, *section.controls]:
            if not self.cues.enabled(c):
                continue  # switched off by disable(...): it sends nothing
            ev = c.step(m)
            if ev is None:
                continue
            if ev.kind == "tempo":
                self.clock.set_tempo(ev.level, at_s=m.t)
            self.schedule.queue(ev)  # the views have it (the MIDI file, /kuatro/control)
            self._emit(
                ev.t,
                "control",
                name=ev.name,
                kind=ev.kind,
                value=ev.value,
                level=round(c.follow.level, 4),
                channel=ev.channel,
                **({"control": ev.control} if ev.control is not None else {}),
            )

    def _status(self, t: float, m: Motion) -> None:
        s = self.status
        s.t = t
        s.section_t = t - self.section_start
        s.people = len(m)
        # The order the identity gives people who enter together (docs/pieces.md, "Choreography").
        s.left_to_right = m.user_ids[np.argsort(-m.centres[:, 0], kind="stable")].tolist() if len(m) else []
        s.notes = self.notes_played
        s.tempo = self.clock.tempo_at(t)
        s.voices = self.cues.lasting()
        section = self.section
        s.mappings = {
            c.name: (c.follow.level, c.last_value)
            for c in [*self.piece.controls, *(section.controls if section else ())]
        }

    # ------------------------------------------------------------------ the end

    def ring_out(self, clock: Clock) -> None:
        """After the last section: play what is still queued, each at its time, and wait for the
        last note to end, so that the MIDI file and the audio hold the whole tail."""
        assert self.start_t is not None
        self.schedule.ring_out(clock, self.start_t)
        self.status.notes = self.notes_played

    def finish(self, now: float, reason: str) -> None:
        """End: flush the views' note-offs, close them, emit ``end``. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        t = max(self.now(now), self.status.t)
        self.cues.end_performance(t)
        self.host.tick(t)
        self.sections.ended = self.sections.ended or reason
        self.status.ended = reason
        self.status.t = t
        self.status.notes = self.notes_played
        if self.outages is not None:
            self.outages.finish(t)
        # Before the views close: an osc view sends /kuatro/end, so a patch can release its voices.
        self._emit(
            t,
            "end",
            reason=reason,
            section=self.section.name if self.section else None,
            notes=self.notes_played,
            **({"why": self.why} if self.why else {}),
        )
        self.host.close()
        merged = f" ({self.notes_merged} more merged into unisons)" if self.notes_merged else ""
        log.info("end (%s) at t=%.1f s: %d notes%s", reason, t, self.notes_played, merged)
        self.summary = self.summarise(reason, t)

    def summarise(self, reason: str, t: float) -> str:
        """In words: why the performance ended, which sections played (and how each ended),
        and which never did."""
        piece = self.piece
        words = summarise(
            piece.title,
            reason,
            t,
            self.notes_played,
            self.played,
            [s.name for s in piece.sections],
            planned=piece.planned_starts if piece.plans_sections else None,
            from_section=self.from_section,
            why=self.why or None,
            outages=self.outages.lines() if self.outages is not None else (),
        )
        return "\n".join([words, *self.people.losses()])


def _minutes(t: float) -> str:
    m, s = divmod(max(0.0, t), 60)
    return f"{int(m)}:{s:04.1f}"


def _at(frame: SceneFrame, t: float) -> SceneFrame:
    """The frame with its time replaced by performance time."""
    return SceneFrame(
        t=t,
        user_ids=frame.user_ids,
        positions=frame.positions,
        confidence=frame.confidence,
        hands=frame.hands,
        new_users=frame.new_users,
        lost_users=frame.lost_users,
        new_user_centres=frame.new_user_centres,
        returned_users=frame.returned_users,
    )
