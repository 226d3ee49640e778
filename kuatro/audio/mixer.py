"""The live spatial mixer: every note rendered once through FluidSynth (outside the audio
callback), then mixed into one output per speaker through its gains inside it.

    bank = VoiceBank(soundfont, sample_rate)         # render threads and the cache of notes
    mixer = SpatialMixer(n_speakers)                 # preallocated slots and buffers
    jack_out = JackSpeakers(mixer, names)            # kuatro:out_1 … out_N, the process callback
    mixer.add(bank.cut(voice), start_frame, gains, channel)   # from the performance's thread

Why this design (measured on a 2-core machine, 48 kHz, 256-frame periods, 8 speakers): FluidSynth
renders a 3 s note in about 20 ms, far faster than real time, so a note's cut is published after
its first 4096 frames and its rest is rendered while it already plays; the callback then only
copies the sounding cuts into the columns of one preallocated matrix and multiplies it by the
gains (one BLAS call): a small, steady cost per period, whatever the number of voices, and the
same computation as the offline render (``kuatro.spatial.render``), so live and offline give the
same energy per speaker. Synthesising live inside the callback would put FluidSynth's cost (and
Python's GIL held for it) in the one place that must never be late.

The callback allocates no arrays and takes no lock. The handoff from the producer (the
performance's thread) is a fixed array of slots: the producer fills a free slot and then marks
it ``LIVE``; the callback alone moves a ``LIVE`` slot on and marks it ``DONE`` when its cut has
played out; only then does the producer reuse it. Channel gain changes (CC 7 volume and CC 11
expression, which scale a whole channel as FluidSynth's default modulators do) go through a
single-producer ring of preallocated entries, applied at the first period that reaches their
frame. Under CPython the GIL makes each of these reads and writes whole; none waits for another.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kuatro.errors import KuatroError
from kuatro.support.logs import quiet_stderr

log = logging.getLogger("kuatro.audio")

FREE, LIVE, DONE = 0, 1, 2
MAX_BLOCK = 8192  # frames per period the buffers hold (JACK periods are 16 … 4096)
HEAD_FRAMES = 4096  # a new note is published once this much of it is rendered
FADE_FRAMES = 256
RT_PRIORITY = 10  # the callback thread's SCHED_FIFO priority where allowed (JACK's clients run at 5..70)


@dataclass(frozen=True, slots=True)
class Voice:
    """What makes one note's sound: the offline render's voice (``kuatro.spatial.render``)."""

    program: int
    drum: bool
    pitch: int
    velocity: int
    on_frames: int  # held this long (frames), then released
    frames: int  # the whole cut: held, then the release and the reverb's tail


class Cut:
    """One note's samples, rendered progressively: ``ready`` frames of ``data`` are final."""

    __slots__ = ("data", "ready", "voice")

    def __init__(self, voice: Voice) -> None:
        self.voice = voice
        self.data = np.zeros(voice.frames, dtype=np.float32)
        self.ready = 0


class SpatialMixer:
    """N speaker outputs from up to ``voices`` sounding cuts, each times its gains (and its MIDI
    channel's volume × expression). ``process(n)`` is the audio callback's work."""

    def __init__(self, n_speakers: int, *, voices: int = 96, ring: int = 1024) -> None:
        self.n = n_speakers
        self.voices = voices
        # Slots (producer writes a FREE/DONE slot, then state LIVE; the callback owns it then).
        self.state = [FREE] * voices
        self.cut: list[Cut | None] = [None] * voices
        self.start = [0] * voices  # output frame of the cut's first sample
        self.pos = [0] * voices  # the callback's read position in the cut
        self.channel = [0] * voices
        self.gains = np.zeros((voices, n_speakers), dtype=np.float32)
        # Channel gains (16 MIDI channels), changed through the ring at their frames.
        self.chan_gain = np.ones(16, dtype=np.float32)
        self._ring_frame = [0] * ring
        self._ring_chan = [0] * ring
        self._ring_gain = [1.0] * ring
        self._ring_w = 0  # producer's count of entries written
        self._ring_r = 0  # callback's count of entries applied
        # The callback's buffers.
        self._stack = np.zeros((voices, MAX_BLOCK), dtype=np.float32)
        self._g = np.zeros((voices, n_speakers), dtype=np.float32)
        self.out = np.zeros((n_speakers, MAX_BLOCK), dtype=np.float32)
        self.frame = 0  # frames produced so far (the callback's clock)
        self.wall = time.monotonic()  # when the last period began (for the producer's estimate)
        self.sample_rate = 48000.0
        self._ramp = np.linspace(1.0, 0.0, FADE_FRAMES, dtype=np.float32)
        self.fading = 0  # frames of the fade-out still to come (close)
        self.stopped = False
        self.dropped = 0  # notes with no free slot (counted by the producer)
        self.starved = 0  # periods where a cut was not rendered in time (counted by the callback)
        self.peak_voices = 0

    # -- producer side ------------------------------------------------------------------

    def now_frame(self) -> int:
        """The output frame now (the last period's start plus the time since)."""
        return self.frame + int((time.monotonic() - self.wall) * self.sample_rate)

    def add(self, cut: Cut, start_frame: int, gains: np.ndarray, channel: int = 0) -> int:
        """Sound ``cut`` from output frame ``start_frame`` through ``gains`` (N,). Returns the
        slot, or -1 (counted in ``dropped``) when every slot sounds."""
        for s in range(self.voices):
            if self.state[s] != LIVE:
                break
        else:
            self.dropped += 1
            return -1
        self.cut[s] = cut
        self.start[s] = int(start_frame)
        self.pos[s] = 0
        self.channel[s] = int(channel) & 15
        self.gains[s] = gains
        self.state[s] = LIVE  # last: the callback reads the slot only from now on
        return s

    def set_channel_gain(self, channel: int, gain: float, at_frame: int) -> None:
        """Scale MIDI ``channel`` by ``gain`` from output frame ``at_frame`` on."""
        size = len(self._ring_frame)
        if self._ring_w - self._ring_r >= size:
            return  # the callback has stalled for a whole ring: a later change will follow
        k = self._ring_w % size
        self._ring_frame[k], self._ring_chan[k], self._ring_gain[k] = int(at_frame), int(channel) & 15, float(gain)
        self._ring_w += 1

    def sounding(self) -> int:
        return sum(1 for s in self.state if s == LIVE)

    def fade_out(self) -> None:
        """End everything over one short fade (no click), then silence."""
        self.fading = FADE_FRAMES

    # -- the callback -------------------------------------------------------------------

    def process(self, n: int) -> np.ndarray:
        """The next ``n`` frames of every speaker, ``(N, n)`` (a view of a preallocated buffer,
        valid until the next call). No allocation of arrays, no lock."""
        self.wall = time.monotonic()
        frame0 = self.frame
        end = frame0 + n
        out = self.out[:, :n]
        if self.stopped:
            out.fill(0.0)
            self.frame = end
            return out
        size = len(self._ring_frame)
        while self._ring_r < self._ring_w and self._ring_frame[self._ring_r % size] < end:
            k = self._ring_r % size
            self.chan_gain[self._ring_chan[k]] = self._ring_gain[k]
            self._ring_r += 1
        stack, g, state = self._stack, self._g, self.state
        k = 0
        for s in range(self.voices):
            if state[s] != LIVE:
                continue
            cut = self.cut[s]
            begin = self.start[s] - frame0
            if begin >= n or cut is None:
                continue
            off = begin if begin > 0 else 0
            p = self.pos[s]
            m = n - off
            left = cut.voice.frames - p
            if m > left:
                m = left
            ready = cut.ready - p
            if ready < m:  # the render thread is behind: play what there is (counted)
                self.starved += 1
                m = ready if ready > 0 else 0
            row = stack[k]
            if off > 0 or m < n:
                row[:n].fill(0.0)
            if m > 0:
                row[off : off + m] = cut.data[p : p + m]
            np.multiply(self.gains[s], self.chan_gain[self.channel[s]], out=g[k])
            k += 1
            self.pos[s] = p + m
            if p + m >= cut.voice.frames:
                state[s] = DONE
        if k > self.peak_voices:
            self.peak_voices = k
        if k == 0:
            out.fill(0.0)
        else:
            np.matmul(g[:k].T, stack[:k, :n], out=out)
        if self.fading:
            ramp = min(self.fading, n)
            # A linear fade over the first `ramp` frames, then silence: in place, no temporary.
            out[:, :ramp] *= self._ramp[:ramp]
            out[:, ramp:] = 0.0
            self.fading = 0
            self.stopped = True
            for s in range(self.voices):
                if state[s] == LIVE:
                    state[s] = DONE
        self.frame = end
        return out


class VoiceBank:
    """The cuts of the notes: a cache by voice, and render threads (each with its own
    FluidSynth, loaded once) that fill new cuts head first.

    :param workers: render threads; two let a chord's notes render side by side on two cores.
    :param cache_mb: cuts kept for notes that come back; the oldest go first past this.
    """

    def __init__(
        self, soundfont: Path, sample_rate: float, *, workers: int = 2, cache_mb: float = 768.0, gain: float = 0.6
    ) -> None:
        from kuatro.audio.fluid import VoiceRenderer

        self.sample_rate = sample_rate
        self.cache: OrderedDict[Voice, Cut] = OrderedDict()
        self.cache_bytes = 0
        self.cache_limit = int(cache_mb * 1e6)
        self.rendered = 0
        self.reused = 0
        self._jobs: queue.Queue[Cut | None] = queue.Queue()
        self._renderers = [VoiceRenderer(soundfont, sample_rate=sample_rate, gain=gain) for _ in range(max(1, workers))]
        self._threads = [
            threading.Thread(target=self._work, args=(r,), name=f"kuatro-render-{i}", daemon=True)
            for i, r in enumerate(self._renderers)
        ]
        self.errors: list[str] = []
        for t in self._threads:
            t.start()

    def cut(self, voice: Voice) -> Cut:
        """The cut of ``voice``: from the cache, or a new one queued to render (returned at
        once; its ``ready`` grows as it renders)."""
        found = self.cache.get(voice)
        if found is not None:
            self.cache.move_to_end(voice)
            self.reused += 1
            return found
        cut = Cut(voice)
        self.cache[voice] = cut
        self.cache_bytes += cut.data.nbytes
        while self.cache_bytes > self.cache_limit and len(self.cache) > 1:
            _, old = self.cache.popitem(last=False)  # a slot that still plays it keeps it alive
            self.cache_bytes -= old.data.nbytes
        self._jobs.put(cut)
        self.rendered += 1
        return cut

    def wait(self, cut: Cut, timeout_s: float = 10.0) -> bool:
        """Block until ``cut`` is fully rendered (tests and benchmarks)."""
        deadline = time.monotonic() + timeout_s
        while cut.ready < cut.voice.frames:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def _work(self, renderer: Any) -> None:
        # The render threads keep the ordinary priority, on purpose (measured at 48 kHz / 256
        # frames, a load of 4 on 2 cores, 10 s of Liminal): niced, one preempted while it holds
        # the interpreter's lock makes the callback wait for it (14-18 xruns); real-time, they
        # starve a server started --no-realtime (6-8 xruns); ordinary, none.
        while True:
            cut = self._jobs.get()
            if cut is None:
                return
            v = cut.voice

            def progress(done: int, cut: Cut = cut) -> None:
                cut.ready = done

            try:
                renderer.render(
                    cut.data,
                    program=v.program,
                    drum=v.drum,
                    pitch=v.pitch,
                    velocity=v.velocity,
                    on_frames=v.on_frames,
                    progress=progress,
                )
            except Exception as e:  # a note that cannot render is silence, not a stopped show
                self.errors.append(f"{v}: {e}")
                log.exception("audio: could not render %s", v)
                cut.ready = v.frames

    def close(self) -> None:
        for _ in self._threads:
            self._jobs.put(None)
        for t in self._threads:
            t.join(timeout=5.0)
        for r in self._renderers:
            r.close()
        self._renderers = []


def realtime_thread() -> str:
    """Called once from JACK's thread: ask for real-time scheduling, as JACK gives its clients
    when its server runs real time. A server started ``--no-realtime`` (CI, the dummy driver)
    leaves the callback an ordinary thread that any busy process can hold off. Without the
    permission: a higher priority (lower niceness), else as it is. Returns which."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))  # 0: this thread
        return "SCHED_FIFO"
    except (OSError, AttributeError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), -10)
        return "nice -10"
    except (OSError, AttributeError):
        return "normal"


JACK_HINT = (
    "install the JACK client binding: pip install '.[sound]' from the checkout (or pip install JACK-Client), "
    "and JACK (Debian/Ubuntu: apt install jackd2)"
)


def jack_module() -> Any:
    """The ``jack`` module (JACK-Client). :raises KuatroError: it or libjack is missing."""
    try:
        import jack
    except (ImportError, OSError) as e:
        raise KuatroError(f"no JACK client library ({e}): {JACK_HINT}") from None
    return jack


class JackSpeakers:
    """A JACK client with one output port per speaker (``kuatro:out_1`` …), fed by a mixer in
    its process callback. Counts xruns and times every period.

    :param connect: join the outputs to the system's playback ports, in order.
    :param clock: a shared array of two doubles: each period's first frame and its start
        (``time.monotonic``), for a producer in another process.
    :param activate: start at once (else ``start()`` later, once what the callback needs is ready).
    :raises KuatroError: no JACK library or no JACK server.
    """

    def __init__(
        self,
        mixer: SpatialMixer,
        names: Sequence[str],
        *,
        client_name: str = "kuatro",
        connect: bool = False,
        periods: int = 1 << 16,
        clock: Any = None,
        activate: bool = True,
    ) -> None:
        jack = jack_module()
        try:
            with quiet_stderr():
                self.client = jack.Client(client_name, no_start_server=True)
        except jack.JackError as e:
            raise KuatroError(
                f"no JACK server answers ({e}): start one (qjackctl, or jackd -d alsa; jackd --no-realtime -d dummy "
                "without a sound card)"
            ) from None
        self.mixer = mixer
        self.names = list(names)
        self.sample_rate = float(self.client.samplerate)
        self.blocksize = int(self.client.blocksize)
        if self.blocksize > MAX_BLOCK:
            self.client.close()
            raise KuatroError(f"JACK's period of {self.blocksize} frames is more than the {MAX_BLOCK} the mixer holds")
        mixer.sample_rate = self.sample_rate
        self.ports = [self.client.outports.register(f"out_{i + 1}") for i in range(len(names))]
        self.xruns = 0
        self.cpu_s = np.zeros(periods, dtype=np.float64)  # each period's callback time, a ring
        self.periods = 0
        self.clock = clock
        self.connected: list[tuple[str, str]] = []
        self._active = False
        self.scheduling = ""  # what the callback's thread got: see realtime_thread
        self.client.set_process_callback(self._process)
        self.client.set_xrun_callback(self._xrun)
        if activate:
            self.start(connect=connect)

    def start(self, *, connect: bool = False) -> None:
        """Activate the client (JACK starts calling the mixer), then connect when asked."""
        self.client.activate()
        self._active = True
        if connect:
            self.connect_playback()

    def _process(self, frames: int) -> None:
        if not self.scheduling:
            self.scheduling = realtime_thread()
        t0 = time.perf_counter()
        out = self.mixer.process(frames)
        for i, port in enumerate(self.ports):
            port.get_array()[:] = out[i]
        clock = self.clock
        if clock is not None:
            clock[0] = self.mixer.frame - frames
            clock[1] = self.mixer.wall
        self.cpu_s[self.periods % len(self.cpu_s)] = time.perf_counter() - t0
        self.periods += 1

    def _xrun(self, delay_usecs: float) -> None:
        self.xruns += 1

    def connect_playback(self) -> list[tuple[str, str]]:
        """Join out_k to the k-th physical playback port (a warning when there are fewer)."""
        playback = self.client.get_ports(is_physical=True, is_input=True, is_audio=True)
        for port, target in zip(self.ports, playback):
            self.client.connect(port, target)
            self.connected.append((port.name, target.name))
        if len(playback) < len(self.ports):
            log.warning(
                "sound: %d speakers but %d playback ports; out_%d… are not connected",
                len(self.ports),
                len(playback),
                len(playback) + 1,
            )
        return self.connected

    def cpu_shares(self) -> np.ndarray:
        """Each timed period's callback time as a share of the period."""
        n = min(self.periods, len(self.cpu_s))
        return self.cpu_s[:n] / (self.blocksize / self.sample_rate)

    def close(self, fade_s: float = 0.05) -> None:
        """Fade out, then deactivate and close the client."""
        if getattr(self, "client", None) is None:
            return
        if self._active:
            self.mixer.fade_out()
            deadline = time.monotonic() + max(fade_s, 4 * self.blocksize / self.sample_rate)
            while not self.mixer.stopped and time.monotonic() < deadline:
                time.sleep(self.blocksize / self.sample_rate)
        try:
            if self._active:
                self.client.deactivate()
            self.client.close()
        finally:
            self.client = None


def wait_until(predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.01) -> bool:
    """Poll ``predicate`` with sleeps in between (never a busy loop beside jackd)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(step_s)
    return True
