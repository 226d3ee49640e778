"""Standard MIDI Files: reading a score by bars, and writing a performance with exact timing.

Reading (``read_score``, behind ``Phrase.from_midi``): beats are quarter notes
(ticks / ticks-per-quarter); bars follow the file's time signatures (4/4 when it has none), so
``bars=(1, 4)`` of a 3/4 piece is its first 12 beats. Tempo is ignored: a phrase is a score.

Writing (``performance_midi``): performance seconds map exactly onto ticks through the
performance's tempo map — 480 ticks per quarter; the ``"tempo"`` ControlEvents of the piece
(each section's tempo, and a tempo mapping's changes) become ``set_tempo`` events, so a DAW's
bars and beats are the piece's — and a ``NoteEvent`` at ``t`` lands on the tick of ``t`` in that
map (with no tempo event: 120 bpm, 960 ticks per second, ``round(t · 960)``). The ``"metre"``
event gives the time signature (4/4 without one), each ``"marker"`` a marker (the sections'
names). The bytes depend only on the set of events, not on the order they were played in: the
same events give byte-identical files.
"""

from __future__ import annotations

import bisect
import heapq
import io
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import mido

from kuatro.errors import PieceError
from kuatro.music.note import Note
from kuatro.sound import ControlEvent, NoteEvent, SoundEvent

TICKS_PER_BEAT = 480
TEMPO_US = 500_000  # 120 bpm
TICKS_PER_SECOND = TICKS_PER_BEAT * 1_000_000 // TEMPO_US  # 960
DRUM_CHANNEL = 9
ALL_NOTES_OFF = 123  # MIDI CC


# -- reading --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Score:
    """The notes of a MIDI file in beats, with its time-signature map."""

    notes: tuple[Note, ...]
    #: (beat where it starts, numerator, denominator), first at beat 0.
    meters: tuple[tuple[float, int, int], ...]
    end_beats: float
    ticks_per_beat: int

    def bar_starts(self) -> list[float]:
        """The beat at which each bar starts (bar 1 first), up to and past the last note."""
        starts: list[float] = []
        for k, (beat, num, den) in enumerate(self.meters):
            bar = num * 4 / den
            stop = self.meters[k + 1][0] if k + 1 < len(self.meters) else max(self.end_beats, beat + bar)
            b = beat
            while b < stop - 1e-9:
                starts.append(b)
                b += bar
        starts.append(b)  # where the last bar ends
        return starts

    def bar_span(self, first: int, last: int, where: str | Path = "the MIDI file") -> tuple[float, float]:
        """Where bar ``first`` starts and bar ``last`` ends, in beats (bars 1-based, both included).

        :raises PieceError: the bars do not exist.
        """
        starts = self.bar_starts()
        count = len(starts) - 1
        if not (1 <= first <= last <= count):
            raise PieceError(f"{where}: bars {first}..{last} do not exist (the file has bars 1..{count})")
        return starts[first - 1], starts[last]


def read_score(path: Path, track: int | str | None = None) -> Score:
    """All notes of ``path`` (or of one track, by index or name).

    :raises PieceError: unreadable file, no such track, a note-on without note-off is closed
        at the end of its track (not an error).
    """
    try:
        mid = mido.MidiFile(path)
    except (OSError, EOFError, ValueError, KeyError, IndexError) as e:
        raise PieceError(f"{path}: not a readable MIDI file: {e}") from e
    if mid.type == 2:
        raise PieceError(f"{path}: MIDI type 2 (independent sequences) is not supported")
    tpq = mid.ticks_per_beat
    tracks = list(enumerate(mid.tracks))
    if track is not None:
        if isinstance(track, int):
            if not 0 <= track < len(mid.tracks):
                raise PieceError(f"{path}: no track {track} (the file has {len(mid.tracks)})")
            tracks = [(track, mid.tracks[track])]
        else:
            named = [(i, t) for i, t in tracks if t.name == track]
            if not named:
                names = ", ".join(repr(t.name) for t in mid.tracks)
                raise PieceError(f"{path}: no track named {track!r} (tracks: {names})")
            tracks = named
    # Time signatures may sit in any track (usually the first), whichever track is read.
    meters: dict[int, tuple[int, int]] = {}
    end_tick = 0
    for t in mid.tracks:
        tick = 0
        for msg in t:
            tick += msg.time
            if msg.type == "time_signature":
                meters[tick] = (msg.numerator, msg.denominator)
        end_tick = max(end_tick, tick)
    notes: list[Note] = []
    for _, t in tracks:
        tick = 0
        sounding: dict[tuple[int, int], list[tuple[int, int]]] = {}
        for msg in t:
            tick += msg.time
            if msg.type == "note_on" and msg.velocity > 0:
                sounding.setdefault((msg.channel, msg.note), []).append((tick, msg.velocity))
            elif msg.type in ("note_on", "note_off"):
                started = sounding.get((msg.channel, msg.note))
                if started:
                    on, velocity = started.pop(0)
                    if tick > on:
                        notes.append(Note(msg.note, on / tpq, (tick - on) / tpq, velocity, msg.channel))
        for (channel, pitch), starts in sounding.items():
            for on, velocity in starts:
                if tick > on:
                    notes.append(Note(pitch, on / tpq, (tick - on) / tpq, velocity, channel))
    meter_map = tuple((tick / tpq, n, d) for tick, (n, d) in sorted(meters.items()))
    if not meter_map or meter_map[0][0] > 0:
        meter_map = ((0.0, 4, 4), *meter_map)
    end = max([end_tick / tpq, *(n.onset_beats + n.duration_beats for n in notes)])
    return Score(tuple(notes), meter_map, end, tpq)


# -- writing --------------------------------------------------------------------------------


def seconds_to_tick(t: float) -> int:
    """Performance seconds → tick of ``performance_midi`` without tempo events (times before 0
    go to tick 0)."""
    return max(0, round(t * TICKS_PER_SECOND))


class TempoMap:
    """Seconds ↔ ticks through tempo changes ``[(t, bpm), ...]`` (120 bpm before the first)."""

    def __init__(self, changes: Iterable[tuple[float, float]] = ()) -> None:
        merged: dict[float, float] = {}
        for t, bpm in sorted(changes, key=lambda c: c[0]):
            merged[max(0.0, float(t))] = float(bpm)  # the last change at one time wins
        if 0.0 not in merged:
            merged[0.0] = 120.0
        self.times = sorted(merged)
        self.bpms = [merged[t] for t in self.times]
        self.start_ticks = [0.0]
        for k in range(1, len(self.times)):
            self.start_ticks.append(self.start_ticks[-1] + (self.times[k] - self.times[k - 1]) * self._rate(k - 1))

    def _rate(self, k: int) -> float:
        return TICKS_PER_BEAT * self.bpms[k] / 60.0  # ticks per second

    def tick(self, t: float) -> int:
        """The tick of performance time ``t`` (times before 0 go to tick 0)."""
        t = max(0.0, t)
        k = bisect.bisect_right(self.times, t) - 1
        return round(self.start_ticks[k] + (t - self.times[k]) * self._rate(k))

    def meta(self) -> list[tuple[int, mido.MetaMessage]]:
        """The ``set_tempo`` events, at their ticks."""
        out = []
        for k, bpm in enumerate(self.bpms):
            if k and bpm == self.bpms[k - 1]:
                continue
            out.append((round(self.start_ticks[k]), mido.MetaMessage("set_tempo", tempo=round(60_000_000 / bpm))))
        return out


def _clamp(x: int, lo: int, hi: int) -> int:
    return min(hi, max(lo, int(x)))


def note_schedule(
    notes: Iterable[NoteEvent], tick: Callable[[float], int] = seconds_to_tick
) -> list[tuple[int, mido.Message]]:
    """Note events → ``(tick, message)`` in playing order (note-offs before note-ons at a tick).

    A note that starts while the same key still sounds on its channel first ends the sounding
    one (MIDI cannot hold one key twice), and the earlier note's own note-off is dropped, so
    every note-on has exactly one note-off and nothing is cut short by a stale one. Two notes on
    one key at the same tick sound as one, as long as the longer. Each note lasts at least one
    tick.
    """
    ordered = sorted(
        notes, key=lambda e: (e.t, e.channel, e.pitch, e.duration_s, e.velocity, e.source, e.position or ())
    )
    out: list[tuple[int, mido.Message]] = []
    pending: list[tuple[int, int, int, int]] = []  # heap of (off tick, seq, channel, pitch)
    current: dict[tuple[int, int], tuple[int, int, int]] = {}  # key -> (seq, on tick, off tick)

    def off_until(tick: float) -> None:
        while pending and pending[0][0] <= tick:
            off, seq, channel, pitch = heapq.heappop(pending)
            if current.get((channel, pitch), (None,))[0] == seq:
                del current[(channel, pitch)]
                out.append((off, mido.Message("note_off", channel=channel, note=pitch, velocity=0)))

    for seq, e in enumerate(ordered):
        channel, pitch = _clamp(e.channel, 0, 15), _clamp(e.pitch, 0, 127)
        key = (channel, pitch)
        on = tick(e.t)
        off = max(on + 1, tick(e.t + max(0.0, e.duration_s)))
        off_until(on)
        if key in current:
            _, started, until = current[key]
            if started == on:  # a unison: one note, as long as the longer
                off = max(off, until)
                current[key] = (seq, on, off)
                heapq.heappush(pending, (off, seq, channel, pitch))
                continue
            out.append((on, mido.Message("note_off", channel=channel, note=pitch, velocity=0)))  # retrigger
        current[key] = (seq, on, off)
        out.append((on, mido.Message("note_on", channel=channel, note=pitch, velocity=_clamp(e.velocity, 1, 127))))
        heapq.heappush(pending, (off, seq, channel, pitch))
    off_until(math.inf)
    return out


#: The ControlEvent kinds a MIDI port or file plays as channel messages.
MIDI_KINDS = ("midi", "bend", "aftertouch")


def control_message(e: ControlEvent) -> mido.Message:
    """The channel message of a ControlEvent of a ``MIDI_KINDS`` kind."""
    channel = _clamp(e.channel, 0, 15)
    if e.kind == "bend":
        return mido.Message("pitchwheel", channel=channel, pitch=_clamp(e.value, -8192, 8191))
    if e.kind == "aftertouch":
        return mido.Message("aftertouch", channel=channel, value=_clamp(e.value, 0, 127))
    if e.control is None:
        return mido.Message("program_change", channel=channel, program=_clamp(e.value, 0, 127))
    return mido.Message(
        "control_change", channel=channel, control=_clamp(e.control, 0, 127), value=_clamp(e.value, 0, 127)
    )


def performance_midi(
    events: Iterable[SoundEvent],
    *,
    program: int = 42,
    programs: dict[int, int] | None = None,
    title: str = "Kuatro performance",
) -> bytes:
    """A type-0 Standard MIDI File of ``events`` (performance seconds, see the module doc).

    Every channel that plays notes gets ``programs.get(channel, program)`` at tick 0 (not the
    drum channel 10) unless the events give it a program of its own by its first note; the file
    ends with All Notes Off (CC 123) on those channels.
    """
    events = list(events)
    notes = [e for e in events if isinstance(e, NoteEvent)]
    every = [e for e in events if isinstance(e, ControlEvent)]
    controls = sorted(
        (e for e in every if e.kind in MIDI_KINDS),
        key=lambda e: (e.t, e.channel, e.kind, e.control is not None, e.control or 0, e.value),
    )
    tempo = TempoMap((e.t, e.level) for e in every if e.kind == "tempo" and e.level > 0)
    channels = sorted({_clamp(e.channel, 0, 15) for e in notes})
    programs = programs or {}
    first_note = {ch: min(e.t for e in notes if _clamp(e.channel, 0, 15) == ch) for ch in channels}
    own = {
        _clamp(e.channel, 0, 15)
        for e in controls
        if e.is_program and e.t <= first_note.get(_clamp(e.channel, 0, 15), math.inf)
    }
    items: list[tuple[int, int, int, mido.Message]] = []
    for channel in channels:
        if channel != DRUM_CHANNEL and channel not in own:
            items.append(
                (
                    0,
                    1,
                    len(items),
                    mido.Message(
                        "program_change", channel=channel, program=_clamp(programs.get(channel, program), 0, 127)
                    ),
                )
            )
    # At one tick: the tempo, metre and markers, then programs and controls, then the notes in
    # playing order.
    for tick, msg in tempo.meta():
        items.append((tick, 0, len(items), msg))
    metre = [e for e in every if e.kind == "metre"]
    num, den = (int(metre[0].value), int(metre[0].control or 4)) if metre else (4, 4)
    items.append((0, 0, len(items), mido.MetaMessage("time_signature", numerator=num, denominator=den)))
    for e in sorted((e for e in every if e.kind == "marker"), key=lambda e: (e.t, e.name)):
        items.append((tempo.tick(e.t), 0, len(items), mido.MetaMessage("marker", text=e.name)))
    for e in controls:
        items.append((tempo.tick(e.t), 1, len(items), control_message(e)))
    for tick, msg in note_schedule(notes, tempo.tick):
        items.append((tick, 2, len(items), msg))
    items.sort(key=lambda x: (x[0], x[1], x[2]))
    last = items[-1][0] if items else 0
    for channel in channels:
        items.append(
            (last, 3, len(items), mido.Message("control_change", channel=channel, control=ALL_NOTES_OFF, value=0))
        )

    track = mido.MidiTrack()
    track.append(mido.MetaMessage("track_name", name=title, time=0))
    now = 0
    for tick, _, _, msg in items:
        track.append(msg.copy(time=tick - now))
        now = tick
    track.append(mido.MetaMessage("end_of_track", time=0))
    mid = mido.MidiFile(type=0, ticks_per_beat=TICKS_PER_BEAT)
    mid.tracks.append(track)
    buffer = io.BytesIO()
    mid.save(file=buffer)
    return buffer.getvalue()


def write_performance(path: str | Path, events: Iterable[SoundEvent], **kwargs: object) -> Path:
    """``performance_midi`` written atomically to ``path``; returns the path."""
    from kuatro.support.atomic import write_atomic

    path = Path(path)
    write_atomic(path, performance_midi(events, **kwargs))  # type: ignore[arg-type]
    return path
