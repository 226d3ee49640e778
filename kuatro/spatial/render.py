"""The offline N-channel render (SPEC.md §6): every note of a performance through FluidSynth,
spread over the speakers by the gains at its position, one channel per speaker.

    recorder = SoundRecorder()                  # a sound view: keeps the piece's events
    ... perform with recorder among the views ...
    render_speakers(recorder.events, layout, "out.wav", pan=view.pan)

FluidSynth runs once, on a catalogue: a MIDI file that plays every distinct note (program, pitch,
velocity, duration) once, one after another with a gap for its release. Each note of the
performance is then that note's cut, times its gains, at its time, times its channel's volume
(CC 7) and expression (CC 11) as they change while it sounds. A note with no position plays
equally from every speaker (gains 1/√N). The live mixer (``kuatro.audio``) does the same.
"""

from __future__ import annotations

import io
import os
import tempfile
import wave
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import mido
import numpy as np

from kuatro.errors import KuatroError
from kuatro.music.midifile import DRUM_CHANNEL, TEMPO_US, TICKS_PER_BEAT, TICKS_PER_SECOND
from kuatro.music.render import render_wav
from kuatro.sound import ControlEvent, NoteEvent, SoundEvent
from kuatro.spatial.dbap import dbap_gains
from kuatro.spatial.layouts import SpeakerLayout
from kuatro.support.atomic import write_atomic
from kuatro.view import View

TAIL_S = 2.0  # each note's cut runs this long past its end: the release and a little reverb
#: The controls that scale a whole channel, with the GM values FluidSynth starts from.
CHANNEL_GAIN_DEFAULTS = {7: 100, 11: 127}


def expression_gain(value: int, default: int) -> float:
    """The amplitude factor of CC 7/11 at ``value`` relative to ``default``: FluidSynth's
    default modulators map them through the SoundFont concave curve, 40·log10(v/127) dB, so
    amplitude goes as (v/127)²."""
    return (max(0, min(127, value)) / default) ** 2


def channel_gains(events: Iterable[SoundEvent]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per MIDI channel that has CC 7/11 changes: their times and the channel's gain from each
    on (volume × expression relative to the defaults)."""
    state: dict[tuple[int, int], int] = {}
    out: dict[int, tuple[list[float], list[float]]] = {}
    for ev in sorted((e for e in events if isinstance(e, ControlEvent)), key=lambda e: e.t):
        if ev.kind != "midi" or ev.control not in CHANNEL_GAIN_DEFAULTS:
            continue
        state[(ev.channel, ev.control)] = ev.value
        gain = 1.0
        for cc, default in CHANNEL_GAIN_DEFAULTS.items():
            gain *= expression_gain(state.get((ev.channel, cc), default), default)
        times, gains = out.setdefault(ev.channel, ([], []))
        times.append(ev.t)
        gains.append(gain)
    return {ch: (np.asarray(t), np.asarray(g, dtype=np.float32)) for ch, (t, g) in out.items()}


HEADROOM = 0.9  # the mix is scaled so that its peak is at most this (no clipping)


class SoundRecorder(View):
    """A sound view that keeps every event it is played, for a render afterwards."""

    name = "sound-recorder"
    accepts_sound = True
    accepts_scene = False

    def __init__(self) -> None:
        super().__init__()
        self.events: list[SoundEvent] = []

    def _play(self, event: SoundEvent) -> None:
        self.events.append(event)


@dataclass(frozen=True)
class SpeakerRender:
    """What ``render_speakers`` wrote: the file, its channels and each channel's energy (the sum
    of its squared samples, in full-scale units)."""

    path: Path
    channels: tuple[str, ...]
    energy: np.ndarray  # (N,)
    notes: int
    distinct_notes: int

    def shares(self) -> np.ndarray:
        """Each channel's part of the total energy."""
        total = float(self.energy.sum())
        return self.energy / total if total > 0 else self.energy


def _voices(events: Iterable[SoundEvent]) -> list[tuple[NoteEvent, tuple[int, int, int, int, int]]]:
    """Each note with its voice ``(program, drum, pitch, velocity, duration in ticks)``, the
    program being the last program change on its channel before it (0 when none)."""
    programs: dict[int, int] = {}
    out = []
    for ev in sorted(events, key=lambda e: (e.t, 0 if isinstance(e, ControlEvent) else 1)):
        if isinstance(ev, ControlEvent):
            if ev.is_program:  # tempo, markers, bends... are not instruments
                programs[ev.channel] = ev.value
            continue
        ticks = max(1, round(ev.duration_s * TICKS_PER_SECOND))
        drum = int(ev.channel == DRUM_CHANNEL)
        out.append((ev, (0 if drum else programs.get(ev.channel, 0), drum, ev.pitch, ev.velocity, ticks)))
    return out


def _catalogue(voices: list[tuple[int, int, int, int, int]], tail_ticks: int) -> tuple[mido.MidiFile, list[int]]:
    """A MIDI file that plays each voice once, in turn; and the tick at which each starts."""
    track = mido.MidiTrack()
    track.append(mido.MetaMessage("set_tempo", tempo=TEMPO_US, time=0))
    starts, now, last = [], 0, 0
    for program, drum, pitch, velocity, ticks in voices:
        channel = DRUM_CHANNEL if drum else 0
        starts.append(now)
        if not drum:
            track.append(mido.Message("program_change", channel=0, program=program, time=now - last))
            last = now
        track.append(mido.Message("note_on", channel=channel, note=pitch, velocity=velocity, time=now - last))
        track.append(mido.Message("note_off", channel=channel, note=pitch, velocity=0, time=ticks))
        last = now + ticks
        now += ticks + tail_ticks
    track.append(mido.MetaMessage("end_of_track", time=now - last))
    midi = mido.MidiFile(type=0, ticks_per_beat=TICKS_PER_BEAT)
    midi.tracks.append(track)
    return midi, starts


def _read_mono(path: Path) -> tuple[np.ndarray, int]:
    with wave.open(str(path), "rb") as w:
        if w.getsampwidth() != 2:
            raise KuatroError(f"{path}: expected 16-bit samples from FluidSynth, got {8 * w.getsampwidth()}-bit")
        frames = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.float32) / 32768.0
        channels, rate = w.getnchannels(), w.getframerate()
    return frames.reshape(-1, channels).mean(axis=1), rate


def render_speakers(
    events: Iterable[SoundEvent],
    layout: SpeakerLayout,
    wav_path: str | os.PathLike[str],
    *,
    pan: Callable[[np.ndarray], np.ndarray] | None = None,
    soundfont: str | os.PathLike[str] | None = None,
    sample_rate: int = 44100,
) -> SpeakerRender:
    """Render the notes of ``events`` to a WAV file of ``len(layout)`` 16-bit channels, in the
    layout's channel order, written atomically.

    :param pan: positions ``(M, 3)`` → gains ``(M, N)``; default DBAP with its defaults.
    :raises KuatroError: FluidSynth or a soundfont missing, or FluidSynth failing.
    """
    pan = pan or (lambda p: dbap_gains(p, layout.positions))
    events = list(events)
    notes = _voices(events)
    scaled = channel_gains(events)
    n_speakers = len(layout)
    distinct = sorted({voice for _, voice in notes})
    index = {voice: k for k, voice in enumerate(distinct)}
    tail_ticks = round(TAIL_S * TICKS_PER_SECOND)
    mono = np.zeros(0, dtype=np.float32)
    starts: list[int] = []
    if distinct:
        midi, starts = _catalogue(distinct, tail_ticks)
        with tempfile.TemporaryDirectory(prefix="kuatro-render-") as tmp:
            mid, wav = Path(tmp) / "catalogue.mid", Path(tmp) / "catalogue.wav"
            midi.save(mid)
            render_wav(mid, wav, soundfont, sample_rate)
            mono, rate = _read_mono(wav)
        if rate != sample_rate:
            raise KuatroError(f"FluidSynth rendered at {rate} Hz, not the {sample_rate} Hz asked for")

    def samples(ticks: int) -> int:
        return round(ticks * sample_rate / TICKS_PER_SECOND)

    placed = np.array(
        [ev.position if ev.position is not None else (np.nan,) * 3 for ev, _ in notes], dtype=np.float64
    ).reshape(-1, 3)
    gains = np.full((len(notes), n_speakers), 1.0 / np.sqrt(n_speakers))
    has_place = np.isfinite(placed).all(axis=1)
    if has_place.any():
        gains[has_place] = pan(placed[has_place])
    end_s = max((ev.t + ev.duration_s for ev, _ in notes), default=0.0) + TAIL_S
    mix = np.zeros((n_speakers, samples(round(end_s * TICKS_PER_SECOND)) + 1), dtype=np.float32)
    for (ev, voice), g in zip(notes, gains):
        k = index[voice]
        first = samples(starts[k])
        cut = mono[first : first + samples(voice[4] + tail_ticks)]
        at = samples(round(max(ev.t, 0.0) * TICKS_PER_SECOND))
        cut = cut[: mix.shape[1] - at]
        if ev.channel in scaled:  # the channel's volume × expression, sample by sample
            times, levels = scaled[ev.channel]
            k = np.searchsorted(times, (at + np.arange(len(cut))) / sample_rate, side="right") - 1
            cut = cut * np.where(k >= 0, levels[np.maximum(k, 0)], np.float32(1.0))
        mix[:, at : at + len(cut)] += g[:, None].astype(np.float32) * cut[None, :]
    peak = float(np.abs(mix).max()) if mix.size else 0.0
    if peak > HEADROOM:
        mix *= HEADROOM / peak
    pcm = np.clip(np.round(mix.T * 32767.0), -32768, 32767).astype("<i2")
    buffer = io.BytesIO()
    with wave.open(buffer, "wb") as w:
        w.setnchannels(n_speakers)
        w.setsampwidth(2)
        w.setframerate(sample_rate)
        w.writeframes(pcm.tobytes())
    path = Path(wav_path)
    write_atomic(path, buffer.getvalue())
    energy = (mix.astype(np.float64) ** 2).sum(axis=1)
    return SpeakerRender(path, layout.names, energy, len(notes), len(distinct))
