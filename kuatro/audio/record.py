"""A JACK client that records other clients' output ports, frame-exact: what the tests and
``bench/sound.py`` listen to Kuatro's live sound with.

    with JackRecorder(["kuatro:out_1", "kuatro:out_2"], seconds=30) as rec:
        ...                                   # the ports are joined as soon as they appear
    rec.audio                                 # (channels, frames) float32, from rec.first_frame

Its callback copies each period into a preallocated buffer (no allocation of arrays, no lock);
``frame_now()`` is JACK's own estimate of the current frame, for timing events against the
recording.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from kuatro.audio.mixer import jack_module, realtime_thread
from kuatro.errors import KuatroError
from kuatro.support.logs import quiet_stderr


class JackRecorder:
    """Records ``sources`` (JACK port names) into ``audio`` for up to ``seconds``.

    :raises KuatroError: no JACK library or server.
    """

    def __init__(self, sources: Sequence[str], seconds: float, *, name: str = "kuatro-recorder") -> None:
        jack = jack_module()
        try:
            with quiet_stderr():
                self.client = jack.Client(name, no_start_server=True)
        except jack.JackError as e:
            raise KuatroError(f"no JACK server answers ({e})") from None
        self.sources = list(sources)
        self.sample_rate = float(self.client.samplerate)
        self.blocksize = int(self.client.blocksize)
        self._buffer = np.zeros((len(sources), int(seconds * self.sample_rate) + self.blocksize), dtype=np.float32)
        self.frames = 0  # frames recorded
        # Each period's JACK frame time and where it went in the buffer: a period skipped by an
        # xrun leaves a gap in JACK's clock that the buffer does not have.
        self._cycle_frame = np.zeros(self._buffer.shape[1] // max(1, self.blocksize) + 2, dtype=np.int64)
        self._cycle_pos = np.zeros_like(self._cycle_frame)
        self.cycles = 0
        self.first_frame = -1  # JACK's frame time of the first recorded frame
        self.xruns = 0
        self.ports = [self.client.inports.register(f"in_{i + 1}") for i in range(len(sources))]
        self.joined: set[str] = set()
        self.client.set_process_callback(self._process)
        self.client.set_xrun_callback(self._xrun)
        self.client.activate()

    def _process(self, frames: int) -> None:
        if self.first_frame < 0:
            realtime_thread()  # as the mixer's: an ordinary thread would xrun the whole graph
            self.first_frame = self.client.last_frame_time
        room = self._buffer.shape[1] - self.frames
        n = frames if frames < room else room
        if n <= 0 or self.cycles >= len(self._cycle_frame):
            return
        self._cycle_frame[self.cycles] = self.client.last_frame_time
        self._cycle_pos[self.cycles] = self.frames
        self.cycles += 1
        for i, port in enumerate(self.ports):
            self._buffer[i, self.frames : self.frames + n] = port.get_array()[:n]
        self.frames += n

    def _xrun(self, delay_usecs: float) -> None:
        self.xruns += 1

    def frame_now(self) -> int:
        """JACK's estimate of the frame being processed now."""
        return int(self.client.frame_time)

    def join(self) -> int:
        """Connect every source that exists now and is not yet joined; returns how many are."""
        jack = jack_module()
        existing = {p.name for p in self.client.get_ports(is_output=True, is_audio=True)}
        for port, source in zip(self.ports, self.sources):
            if source in existing and source not in self.joined:
                try:
                    self.client.connect(source, port)
                except jack.JackError:
                    continue  # registered, its client not yet active: the next look joins it
                self.joined.add(source)
        return len(self.joined)

    def wait_joined(self, timeout_s: float, poll_s: float = 0.05) -> bool:
        """Join the sources as they appear (sleeping between looks: never a busy loop beside
        jackd); True when all are joined in time."""
        deadline = time.monotonic() + timeout_s
        while self.join() < len(self.sources):
            if time.monotonic() > deadline:
                return False
            time.sleep(poll_s)
        return True

    def frame_of(self, index: int) -> int:
        """JACK's frame time of the recording's sample ``index`` (the period that began then)."""
        k = int(np.searchsorted(self._cycle_pos[: self.cycles], index, side="right")) - 1
        if k < 0:
            return int(self.first_frame + index)
        return int(self._cycle_frame[k] + index - self._cycle_pos[k])

    def index_of(self, frame: int) -> int:
        """The recording's sample index of JACK frame ``frame`` (clipped to the recording)."""
        k = int(np.searchsorted(self._cycle_frame[: self.cycles], frame, side="right")) - 1
        if k < 0:
            return 0
        return int(min(self.frames, self._cycle_pos[k] + frame - self._cycle_frame[k]))

    @property
    def audio(self) -> np.ndarray:
        """What was recorded, ``(channels, frames)``."""
        return self._buffer[:, : self.frames]

    def close(self) -> None:
        if self.client is not None:
            self.client.deactivate()
            self.client.close()
            self.client = None  # type: ignore[assignment]

    def __enter__(self) -> JackRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def energy_shares(audio: np.ndarray) -> np.ndarray:
    """Each channel's part of the total energy of ``audio`` ``(channels, frames)``."""
    energy = (audio.astype(np.float64) ** 2).sum(axis=1)
    total = float(energy.sum())
    return energy / total if total > 0 else energy


def onsets(
    mono: np.ndarray, sample_rate: float, *, hop_s: float = 0.0025, rise_db: float = 12.0, gap_s: float = 0.08
) -> np.ndarray:
    """Onset times (s) of the notes in ``mono``: where the energy in ``hop_s`` windows rises by
    ``rise_db`` over the quietest of the 50 ms before, at most one per ``gap_s``."""
    hop = max(1, int(hop_s * sample_rate))
    n = len(mono) // hop
    if n < 2:
        return np.zeros(0)
    power = (mono[: n * hop].astype(np.float64).reshape(n, hop) ** 2).mean(axis=1) + 1e-12
    level = 10 * np.log10(power)
    back = max(1, int(0.05 / hop_s))
    padded = np.concatenate([np.full(back, level[0]), level])
    floor = np.lib.stride_tricks.sliding_window_view(padded[:-1], back).min(axis=1)[: len(level)]
    rising = (level - floor > rise_db) & (level > level.max() - 50)
    found: list[float] = []
    for k in np.flatnonzero(rising):
        t = k * hop / sample_rate
        if not found or t - found[-1] >= gap_s:
            found.append(t)
    return np.asarray(found)
