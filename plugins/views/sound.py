"""View ``sound``: the piece heard as it happens, through FluidSynth (SPEC.md §11).

    --view sound                          # FluidSynth's default audio driver, stereo
    --view sound:driver=jack,connect=1    # JACK: kuatro:left/right joined to the playback ports
    --view sound:speakers=ring8,connect=1 # JACK: kuatro:out_1 … out_8, every note through its gains
    kuatro perform liminal --sound jack --speakers ring8 --connect   # the same, from perform

Stereo: the events go to a FluidSynth synthesizer on one of its audio drivers, notes, program
changes, controls (CC), pitch bend and aftertouch alike, through FluidSynth's sequencer on the
sample clock. Tempo and markers change no synthesizer's sound: they are the MIDI file's.

Speakers: every note is rendered once (per distinct voice: program, pitch, velocity, duration)
by FluidSynth's library outside the audio thread and mixed in JACK's process callback into one
output per speaker, through the gains of the place where its gesture happened (the law and the
options of the ``spatial`` view: DBAP by default), as the offline render does
(``kuatro.spatial.render``); CC 7 and CC 11 scale their channel there as they happen. A note with
no place sounds from every speaker alike (1/√N).

Timing: every event sounds ``delay_ms`` after its time on one fixed line from performance time
to audio time, so the notes of a phrase keep their rhythm although the performance hands them
over frame by frame (up to a frame late: 33 ms at 30 frames a second). ``delay_ms=0`` sounds
each at once instead: the least latency, the frame's jitter. An event later than its line
sounds at once and is counted (``late``).

Options::

    driver: null        # FluidSynth's audio.driver: jack, pulseaudio, alsa, coreaudio, dsound, file …
    soundfont: null     # an .sf2 (default: $KUATRO_SOUNDFONT, then the system's GM soundfont)
    speakers: null      # a layout (stereo, quad, ring8 or a speakers .yaml): one JACK port each
    law: dbap           # with speakers: dbap | vbap, rolloff_db, blur_m, listener as the spatial view
    connect: false      # JACK: join the outputs to the system's playback ports, in order
    delay_ms: 50        # see Timing
    gain: 0.6           # FluidSynth's synth.gain (as the offline render)
    sample_rate: 48000  # FluidSynth's rate (JACK's own rate wins)
    period: 256         # FluidSynth's audio.period-size (stereo)
    file: null          # driver=file: the WAV FluidSynth writes, in real time
    client: kuatro      # the JACK client's name
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kuatro import hookimpl
from kuatro.music.midifile import DRUM_CHANNEL, MIDI_KINDS, TICKS_PER_SECOND, control_message
from kuatro.sound import ControlEvent, NoteEvent, SoundEvent
from kuatro.view import View

log = logging.getLogger("kuatro.view.sound")


@dataclass(frozen=True)
class SoundOptions:
    driver: str | None = None
    soundfont: str | None = None
    speakers: str | None = None
    law: str = "dbap"
    rolloff_db: float = 6.0
    blur_m: float = 0.0
    listener: Any = None
    connect: bool = False
    delay_ms: float = 50.0
    gain: float = 0.6
    sample_rate: int = 48000
    period: int = 256
    file: str | None = None
    client: str = "kuatro"
    workers: int = 2

    def __post_init__(self) -> None:
        if self.law not in ("dbap", "vbap"):
            raise ValueError(f"law: expected dbap or vbap, got {self.law!r}")
        if not 0 <= self.delay_ms <= 2000:
            raise ValueError(f"delay_ms: expected 0..2000, got {self.delay_ms!r}")
        if not 0 < self.gain <= 10:
            raise ValueError(f"gain: expected a number in (0, 10], got {self.gain!r}")
        if not 8000 <= self.sample_rate <= 192000:
            raise ValueError(f"sample_rate: expected 8000..192000 Hz, got {self.sample_rate!r}")
        if not 16 <= self.period <= 8192:
            raise ValueError(f"period: expected 16..8192 frames, got {self.period!r}")
        if self.speakers and self.driver not in (None, "jack"):
            raise ValueError(
                f"speakers: the outputs per speaker are JACK ports; driver {self.driver!r} cannot carry them"
            )
        if not 1 <= self.workers <= 8:
            raise ValueError(f"workers: expected 1..8, got {self.workers!r}")


class SoundView(View):
    """The piece through FluidSynth, stereo or one JACK port per speaker; see the module doc.

    After ``open``: ``mode`` (``stereo`` or ``speakers``), ``description_line`` (where it
    sounds, for the display and the log), ``late`` (events that sounded after their line).
    """

    name = "sound"
    description = "the piece heard live through FluidSynth: stereo on an audio driver, or one JACK port per speaker"
    Options = SoundOptions
    accepts_sound = True
    accepts_scene = False

    def __init__(self, argument: str | None = None, options: Any = None, *, base: Path | None = None) -> None:
        super().__init__(argument, options)
        o = self.options
        self.layout = None
        self.pan = None
        if o.speakers:
            from kuatro.spatial import VBAP, dbap_gains, load_layout

            self.layout = load_layout(o.speakers, base)
            positions = self.layout.positions
            if o.law == "vbap":
                from kuatro.plugins.views.spatial import parse_point

                vbap = VBAP(positions, parse_point(o.listener, "listener"))
                self.pan = vbap.gains
            else:
                self.pan = lambda p: dbap_gains(p, positions, rolloff_db=o.rolloff_db, blur_m=o.blur_m)
        self.mode = "speakers" if self.layout is not None else "stereo"
        self.description_line = ""
        self.soundfont: Path | None = None
        self._out: Any = None  # FluidOutput (stereo)
        self._engine: Any = None  # SpeakerEngine (speakers)
        self._offset: float | None = None  # audio seconds − performance seconds (the fixed line)
        self._pending: list[tuple[float, int, int, int]] = []  # stereo note-offs: (t, seq, ch, pitch)
        self._sounding: dict[tuple[int, int], tuple[int, float, float]] = {}
        self._programs: dict[int, int] = {}
        self._controls: dict[tuple[int, int], int] = {}
        self._seq = 0
        self._opened = False
        self.late = 0
        self.notes = 0
        self.xruns = 0
        self.final: dict[str, Any] = {}  # the engine's last figures (speakers), after close
        self.sample_rate = float(self.options.sample_rate)

    # ------------------------------------------------------------------ life

    def open(self) -> None:
        """Start the synthesizer and its output. :raises KuatroError: no FluidSynth library,
        no soundfont, no audio device or JACK server (one line saying which)."""
        if self._opened:
            return
        from kuatro.music.render import find_soundfont

        o = self.options
        self.soundfont = find_soundfont(o.soundfont)
        if self.mode == "stereo":
            from kuatro.audio.fluid import FluidOutput

            self._out = FluidOutput(
                self.soundfont,
                o.driver,
                sample_rate=float(o.sample_rate),
                gain=o.gain,
                period=o.period,
                file=o.file,
                client_name=o.client,
                connect=o.connect,
            )
            where = (
                f"{o.file or 'kuatro-live.wav'} (FluidSynth's file driver)"
                if o.driver == "file"
                else f"FluidSynth's {self._out.driver_name} audio driver"
            )
            self.description_line = f"sound: {where}, stereo, {self.soundfont.name}"
        else:
            from kuatro.audio.engine import SpeakerEngine
            from kuatro.audio.fluid import library
            from kuatro.audio.mixer import jack_module

            library()  # both libraries before anything starts: one line for what is missing
            jack_module()
            assert self.layout is not None
            self._engine = SpeakerEngine(
                self.layout.names, self.soundfont, client=o.client, connect=o.connect, workers=o.workers, gain=o.gain
            )
            self.sample_rate = float(self._engine.sample_rate)
            joined = f", joined to {', '.join(t for _, t in self._engine.connected)}" if self._engine.connected else ""
            name = self._engine.client_name
            self.description_line = (
                f"sound: JACK {name}:out_1…out_{len(self.layout)} for the speakers of "
                f"{self.layout.source or o.speakers} "
                f"({self.options.law}){joined}, {self.soundfont.name}"
            )
        self._opened = True
        log.info("%s", self.description_line)

    def close(self) -> None:
        """Let what is scheduled sound (``delay_ms``: the performance's last notes are still on
        their way), then silence every note and release the driver or the JACK client (safe
        twice)."""
        if self.notes and (self._out is not None or self._engine is not None):
            time.sleep(min(0.5, self.options.delay_ms / 1000.0))
        if self._out is not None:
            out, self._out = self._out, None
            try:
                out.silence()
                time.sleep(0.05)  # the last period carries the note-offs before the driver stops
            finally:
                out.close()
        if self._engine is not None:
            engine, self._engine = self._engine, None
            self.final = engine.close()
            self.xruns = int(self.final.get("xruns", 0))
        if self._opened and (self.late or getattr(self, "xruns", 0)):
            log.debug("sound: %d events sounded after their time; %d xruns", self.late, self.xruns)

    # ------------------------------------------------------------------ time

    def _perf_now(self, t: float) -> float:
        """Performance time now: from the show's clock and the performance's start, else ``t``."""
        show = self.show
        performance = getattr(show, "performance", None)
        start = getattr(performance, "start_t", None)
        clock = getattr(show, "clock", None)
        if clock is None or start is None:
            return t
        return clock.now() - start

    def _audio_now(self) -> float:
        if self._out is not None:
            return self._out.now_ms() / 1000.0
        return self._engine.now_frame() / self.sample_rate

    def _audio_time(self, t: float) -> float:
        """Audio seconds at which an event of performance time ``t`` sounds (see Timing)."""
        now = self._audio_now()
        if self._offset is None:
            self._offset = now - self._perf_now(t) + self.options.delay_ms / 1000.0
        at = t + self._offset
        if self.options.delay_ms == 0 or at < now - 1e-4:
            if self.options.delay_ms and at < now - 1e-3:
                self.late += 1
            return now
        return at

    # ------------------------------------------------------------------ events

    def _play(self, event: SoundEvent) -> None:
        if not self._opened:
            self.open()
        if self.mode == "stereo":
            self._play_stereo(event)
        else:
            self._play_speakers(event)

    def _tick(self, t: float) -> None:
        if self.mode == "stereo":
            self._offs(t)

    # -- stereo

    def _send(self, msg: Any, t: float) -> None:
        self._out.send(msg, round(self._audio_time(t) * 1000.0))

    def _play_stereo(self, event: SoundEvent) -> None:
        import heapq

        import mido

        self._offs(event.t)
        if isinstance(event, ControlEvent):
            if event.kind in MIDI_KINDS:
                self._send(control_message(event), event.t)
            return
        assert isinstance(event, NoteEvent)
        channel, pitch = min(15, max(0, event.channel)), min(127, max(0, event.pitch))
        off = event.t + max(0.0, event.duration_s)
        key = (channel, pitch)
        self._seq += 1
        if key in self._sounding:
            _, started, until = self._sounding[key]
            if started == event.t:  # a unison: one note, as long as the longer (as the MIDI view)
                self._sounding[key] = (self._seq, started, max(off, until))
                heapq.heappush(self._pending, (max(off, until), self._seq, channel, pitch))
                return
            self._send(mido.Message("note_off", channel=channel, note=pitch), event.t)
        self._sounding[key] = (self._seq, event.t, off)
        self._send(
            mido.Message("note_on", channel=channel, note=pitch, velocity=min(127, max(1, event.velocity))), event.t
        )
        self.notes += 1
        heapq.heappush(self._pending, (off, self._seq, channel, pitch))

    def _offs(self, t: float) -> None:
        """The note-offs due by ``t``, each at its own time on the line."""
        import heapq

        import mido

        while self._pending and self._pending[0][0] <= t:
            off, seq, channel, pitch = heapq.heappop(self._pending)
            if self._sounding.get((channel, pitch), (None,))[0] == seq:
                del self._sounding[(channel, pitch)]
                self._send(mido.Message("note_off", channel=channel, note=pitch), off)

    # -- speakers

    def _play_speakers(self, event: SoundEvent) -> None:
        from kuatro.spatial.render import CHANNEL_GAIN_DEFAULTS as DEFAULTS
        from kuatro.spatial.render import TAIL_S, expression_gain

        engine = self._engine
        rate = self.sample_rate
        if isinstance(event, ControlEvent):
            if event.is_program:
                self._programs[event.channel] = event.value
            elif event.kind == "midi" and event.control in DEFAULTS:
                self._controls[(event.channel, event.control)] = event.value
                gain = 1.0
                for cc, default in DEFAULTS.items():
                    gain *= expression_gain(self._controls.get((event.channel, cc), default), default)
                engine.channel_gain(event.channel, gain, round(self._audio_time(event.t) * rate))
            return
        assert isinstance(event, NoteEvent)
        ticks = max(1, round(event.duration_s * TICKS_PER_SECOND))
        tail = round(TAIL_S * TICKS_PER_SECOND)
        drum = event.channel == DRUM_CHANNEL
        n = len(self.layout)  # type: ignore[arg-type]
        if event.position is not None and np.isfinite(event.position).all():
            gains = self.pan(np.asarray(event.position, dtype=np.float64)[None, :])[0]  # type: ignore[misc]
        else:
            gains = np.full(n, 1.0 / np.sqrt(n))
        engine.note(
            0 if drum else self._programs.get(event.channel, 0),
            drum,
            min(127, max(0, event.pitch)),
            min(127, max(1, event.velocity)),
            round(ticks * rate / TICKS_PER_SECOND),
            round((ticks + tail) * rate / TICKS_PER_SECOND),
            round(self._audio_time(event.t) * rate),
            gains,
            event.channel,
        )
        self.notes += 1

    # ------------------------------------------------------------------ for the display, bench

    def stats(self) -> dict[str, Any]:
        """What the output did: notes and late events; with speakers also the engine's xruns,
        periods, callback time per period as a share of the period (``cpu``: median, p99),
        notes dropped (no free slot) and periods that found a note not yet rendered."""
        out: dict[str, Any] = {"mode": self.mode, "notes": self.notes, "late": self.late}
        if self._out is not None:
            out["late"] += self._out.late
        engine_stats = self._engine.stats() if self._engine is not None else self.final
        if engine_stats:
            cpu = np.asarray(engine_stats.get("cpu", ()), dtype=np.float64)
            out.update({k: v for k, v in engine_stats.items() if k != "cpu"})
            if len(cpu):
                out.update(cpu_median=float(np.median(cpu)), cpu_p99=float(np.percentile(cpu, 99)))
        return out


@hookimpl
def register_views(register: Any) -> None:
    register(SoundView)
