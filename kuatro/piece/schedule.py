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
from kuatro.sound import NoteEvent, SoundEvent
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
        self._pending: list[tuple[float, int, SoundEvent]] = []
        self._seq = itertools.count()
        self.notes_played = 0  # notes that sound: a unison is not one more
        self.notes_merged = 0
        self.sounding_until = 0.0  # when the last note delivered ends
        self.on_note: Callable[[NoteEvent], None] | None = None

    def __len__(self) -> int:
        return len(self._pending)

    def queue(self, ev: SoundEvent) -> None:
        """Play ``ev`` at its time ``ev.t``."""
        heapq.heappush(self._pending, (ev.t, next(self._seq), ev))

    def next_t(self) -> float | None:
        """When the next queued event is due (None when nothing is queued)."""
        return self._pending[0][0] if self._pending else None

    def drop(self, keep: Callable[[SoundEvent], bool]) -> int:
        """Forget the queued events for which ``keep`` is false; returns how many."""
        kept = [item for item in self._pending if keep(item[2])]
        dropped = len(self._pending) - len(kept)
        if dropped:
            heapq.heapify(kept)
            self._pending = kept
        return dropped

    def pending(self) -> list[SoundEvent]:
        """The queued events, in time order (a copy)."""
        return [ev for _, _, ev in sorted(self._pending)]

    def _mergers(self) -> list[Any]:
        return [v for v in self.host.views if isinstance(v, MergesUnisons) and v not in self.host.failed]

    def deliver(self, t: float) -> None:
        """Every queued sound event due by ``t``, in time order, to the sound views."""
        while self._pending and self._pending[0][0] <= t + 1e-9:
            _, _, ev = heapq.heappop(self._pending)
            if isinstance(ev, NoteEvent) and self._unison(ev):
                continue
            self.host.play(ev)
            if isinstance(ev, NoteEvent):
                self.notes_played += 1
                self.sounding_until = max(self.sounding_until, ev.t + ev.duration_s)
                if self.on_note is not None:
                    self.on_note(ev)
                self.emit(
                    ev.t, "note", pitch=ev.pitch, velocity=ev.velocity, duration=ev.duration_s,
                    channel=ev.channel, source=ev.source,
                )  # fmt: skip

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
