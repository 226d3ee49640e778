"""The performance's schedule: every sound event it has decided on (notes, programs, controls,
markers), queued in time order and delivered to the sound views when due.

Notes are counted as they are delivered: that count is the one the log, the status, the events
file and the MIDI file agree on (issue 11). Where a sound view cannot sound one key twice at
once (MIDI), it says how two strikes of one key become one note: a view that implements
``MergesUnisons`` is asked about every note first (``plugins/views/midi.py`` does).
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

from kuatro.clock import Clock
from kuatro.sound import RELEASE, NoteEvent, SoundEvent, release_of
from kuatro.viewhost import ViewHost


@runtime_checkable
class MergesUnisons(Protocol):
    """A sound view for which two notes on one key at once are one note (MIDI)."""

    def merge_unison(self, event: NoteEvent) -> tuple[bool, NoteEvent | None]:
        """``(False, None)``: ``event`` is a note of its own. ``(True, note)``: it strikes a key
        already struck at once, so it is no new note; ``note`` (or None) is what to play in its
        place so that the one note lasts as long as the longer of the two."""
        ...


Emit = Callable[..., None]


class Schedule:
    """The queue of sound events in time order (equal times keep their order) and their
    delivery to the views of ``host``; ``emit`` announces each note (``note`` events)."""

    def __init__(self, host: ViewHost, emit: Emit) -> None:
        self.host = host
        self.emit = emit
        # (time, order, event, voice): the voice (a play's, a loop's or a hold's name) lets
        # ``stop`` and ``fade`` find the notes it made
        self._pending: list[tuple[float, int, SoundEvent, str]] = []
        self._seq = itertools.count()
        self.notes_played = 0  # notes that sound: a unison is not one more
        self.notes_merged = 0
        self.sounding_until = 0.0  # when the last note delivered ends
        #: Notes delivered that may still sound: (end time, note, voice).
        self.sounding: list[tuple[float, NoteEvent, str]] = []
        #: Held notes (``hold``) announced without a duration: they end with a release.
        self.held: set[int] = set()
        #: Applied to every note as it falls due: the note to play (changed), or None to drop
        #: it (``fade``).
        self.shape: Callable[[NoteEvent, str], NoteEvent | None] | None = None

    def __len__(self) -> int:
        return len(self._pending)

    def queue(self, ev: SoundEvent, voice: str = "") -> None:
        """Play ``ev`` at its time ``ev.t``; ``voice`` names what made it (for ``stop``)."""
        heapq.heappush(self._pending, (ev.t, next(self._seq), ev, voice))

    def release(self, note: NoteEvent, t: float, voice: str = "") -> None:
        """End ``note`` at ``t``: a queued one is dropped, a sounding one gets a ``release``
        event at ``t`` (``kuatro.sound``: the MIDI view sends its note-off then, and the MIDI
        file's note ends there); one that already ended is left alone."""
        if self._still_sounding(note, t):
            self.queue(release_of(note, t), voice)

    def _still_sounding(self, note: NoteEvent, t: float) -> bool:
        """Whether ``note`` sounds at ``t`` and so needs a ``release`` (it leaves ``sounding``);
        a note still queued is dropped instead, and one that already ended is left alone."""
        if note.t > t + 1e-9:
            self.drop(lambda ev: ev is not note)
            return False
        if note.t + note.duration_s <= t + 1e-9:
            return False
        self.sounding = [item for item in self.sounding if item[1] is not note]
        return True

    def next_t(self) -> float | None:
        """When the next queued event is due (None when nothing is queued)."""
        return self._pending[0][0] if self._pending else None

    def release_now(self, note: NoteEvent, t: float, voice: str = "") -> None:
        """``release`` played at once (the performance is stopping: nothing more is delivered)."""
        if not self._still_sounding(note, t):
            return
        ev = release_of(note, t)
        self.host.play(ev)
        self.emit(t, "release", pitch=ev.value, channel=ev.channel, source=ev.name)

    def drop_voice(self, voice: str) -> int:
        """Forget the queued notes of ``voice``; returns how many."""
        return self._drop_items(lambda item: not (item[3] == voice and isinstance(item[2], NoteEvent)))

    def _drop_items(self, keep: Callable[[tuple[float, int, SoundEvent, str]], bool]) -> int:
        kept = [item for item in self._pending if keep(item)]
        dropped = len(self._pending) - len(kept)
        if dropped:
            heapq.heapify(kept)
            self._pending = kept
        return dropped

    def drop(self, keep: Callable[[SoundEvent], bool]) -> int:
        """Forget the queued events for which ``keep`` is false; returns how many."""
        return self._drop_items(lambda item: keep(item[2]))

    def pending(self) -> list[SoundEvent]:
        """The queued events, in time order (a copy)."""
        return [item[2] for item in sorted(self._pending, key=lambda item: item[:2])]

    def _mergers(self) -> list[Any]:
        return [v for v in self.host.views if isinstance(v, MergesUnisons) and v not in self.host.failed]

    def deliver(self, t: float) -> None:
        """Every queued sound event due by ``t``, in time order, to the sound views."""
        while self._pending and self._pending[0][0] <= t + 1e-9:
            _, _, ev, voice = heapq.heappop(self._pending)
            if isinstance(ev, NoteEvent):
                held = id(ev) in self.held
                if self.shape is not None:
                    shaped = self.shape(ev, voice)
                    if shaped is None:
                        self.held.discard(id(ev))
                        continue
                    ev = shaped
                if self._unison(ev):
                    continue
                self.host.play(ev)
                self.notes_played += 1
                self.sounding.append((ev.t + ev.duration_s, ev, voice))
                if not held:
                    self.sounding_until = max(self.sounding_until, ev.t + ev.duration_s)
                marks = {"held": True} if held else {}
                self.emit(
                    ev.t,
                    "note",
                    pitch=ev.pitch,
                    velocity=ev.velocity,
                    duration=None if held else ev.duration_s,
                    channel=ev.channel,
                    source=ev.source,
                    **marks,
                )
                continue
            self.host.play(ev)
            if ev.kind == RELEASE:
                self.sounding_until = max(self.sounding_until, ev.t)
                self.emit(ev.t, "release", pitch=ev.value, channel=ev.channel, source=ev.name)
        if len(self.sounding) > 256:
            self.sounding = [item for item in self.sounding if item[0] > t]  # now and then, not every note

    def _unison(self, ev: NoteEvent) -> bool:
        """Whether a view that merges unisons takes ``ev`` as part of a note already struck;
        the note it plays instead (if any) goes to every view."""
        answers = [m.merge_unison(ev) for m in self._mergers()]
        if not answers or not answers[0][0]:
            return False
        self.notes_merged += 1
        instead = answers[0][1]
        if instead is not None:
            self.host.play(instead)
            self.sounding_until = max(self.sounding_until, instead.t + instead.duration_s)
        return True

    def sounding_now(self, t: float, voice: str | None = None) -> list[tuple[NoteEvent, str]]:
        """The notes delivered that still sound at ``t`` (of ``voice`` only, when given)."""
        return [(ev, v) for end, ev, v in self.sounding if end > t + 1e-9 and (voice is None or v == voice)]

    def ring_out(self, clock: Clock, start_t: float) -> None:
        """After the last section: play what is still queued, each at its time, and wait for the
        last note to end, so that the MIDI file and the audio hold the whole tail. ``start_t``
        is the clock time the performance began."""
        while self._pending:
            t_next = self._pending[0][0]
            clock.sleep_until(start_t + t_next)
            self.deliver(t_next)
            self.host.tick(t_next)
        end = max(clock.now() - start_t, self.sounding_until)
        clock.sleep_until(start_t + end)
        self.deliver(end)
        self.host.tick(end)
