"""The speakers' audio engine in a process of its own: the JACK client, its mixer and the
render threads, driven over a pipe by the performance.

Why a process: JACK calls the mixer from its own thread, and a Python callback must take the
interpreter's lock (the GIL) first. In the performance's process the fusion, the piece and the
display hold it for up to the interpreter's switch interval at a time: measured under JACK's dummy
driver at 48 kHz / 256 frames, a busy second thread made 98 xruns in 2 s (33 with a 1 ms switch
interval), the same callback in a process of its own none. The engine's process does nothing else
but wait on the pipe (which releases the GIL) and render notes (FluidSynth's C code, which
releases it too).

    engine = SpeakerEngine(names, soundfont)       # starts the process; KuatroError if it cannot
    engine.note(voice, start_frame, gains, channel)
    engine.now_frame()                             # the output's clock, read from shared memory
    engine.close()                                 # fades out; returns the final stats
"""

from __future__ import annotations

import logging
import mmap
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from kuatro.errors import KuatroError

log = logging.getLogger("kuatro.audio")

START_TIMEOUT_S = 30.0  # the process imports numpy and loads the soundfont once per render thread


def _engine(conn: Connection, clock: Any, names: list[str], soundfont: str, options: dict[str, Any]) -> None:
    """The engine process: start, say ``ready`` (or ``error``), then serve the pipe."""
    from kuatro.audio.mixer import Cut, JackSpeakers, SpatialMixer, Voice, VoiceBank

    try:
        mixer = SpatialMixer(len(names))
        jack_out = JackSpeakers(mixer, names, client_name=options.get("client", "kuatro"), clock=clock, activate=False)
        # The notes' renderers load before JACK calls the mixer: loading is no work for a period.
        try:
            bank = VoiceBank(
                Path(soundfont), jack_out.sample_rate, workers=options.get("workers", 2), gain=options.get("gain", 0.6)
            )
        except BaseException:
            jack_out.close()
            raise
        jack_out.start(connect=options.get("connect", False))
    except KuatroError as e:
        conn.send(("error", str(e)))
        return
    except Exception as e:  # anything else: said in one line, not a silent child
        conn.send(("error", f"{type(e).__name__}: {e}"))
        return
    receiving_priority()
    conn.send(("ready", jack_out.sample_rate, jack_out.blocksize, jack_out.client.name, jack_out.connected))

    def stats() -> dict[str, Any]:
        shares = jack_out.cpu_shares()
        return {
            "xruns": jack_out.xruns,
            "periods": jack_out.periods,
            "cpu": shares.copy(),
            "dropped": mixer.dropped,
            "starved": mixer.starved,
            "peak_voices": mixer.peak_voices,
            "rendered": bank.rendered,
            "reused": bank.reused,
            "render_errors": list(bank.errors),
            "scheduling": jack_out.scheduling,
        }

    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):  # the performance is gone: stop sounding
                break
            kind = msg[0]
            if kind == "note":
                _, program, drum, pitch, velocity, on_frames, frames, start, gains, channel = msg
                cut: Cut = bank.cut(Voice(program, bool(drum), pitch, velocity, on_frames, frames))
                mixer.add(cut, start, np.asarray(gains, dtype=np.float32), channel)
            elif kind == "gain":
                _, channel, gain, frame = msg
                mixer.set_channel_gain(channel, gain, frame)
            elif kind == "stats":
                conn.send(("stats", stats()))
            elif kind == "close":
                break
    finally:
        jack_out.close()
        final = stats()
        bank.close()
        try:
            conn.send(("closed", final))
        except (OSError, ValueError):
            pass


RECEIVER_PRIORITY = 5  # below the callback's (kuatro.audio.mixer.RT_PRIORITY)


def receiving_priority() -> str:
    """Real-time scheduling for the thread that receives the notes, below the callback, where
    allowed. Why: woken by each note, an ordinary thread on a loaded machine waits for the CPU
    for milliseconds, and the note with it (measured: +6 ms median from note-on to the port at
    a load of 5 on 2 cores). Its work per note is small and bounded (a dictionary look-up and
    a slot's few fields), unlike the render threads', which stay ordinary (see VoiceBank)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RECEIVER_PRIORITY))
        return "SCHED_FIFO"
    except (OSError, AttributeError):
        return "normal"


class SpeakerEngine:
    """The performance's side of the engine process.

    :raises KuatroError: the process could not start its JACK client or its synthesizers (the
        message is the engine's own one line).
    """

    def __init__(
        self,
        names: Sequence[str],
        soundfont: Path,
        *,
        client: str = "kuatro",
        connect: bool = False,
        workers: int = 2,
        gain: float = 0.6,
    ) -> None:
        # A fresh interpreter (`python -m kuatro.audio.engine`): no copy of the performance's
        # threads, and nothing of its main module re-run. A socket pair carries the messages.
        ours, theirs = socket.socketpair()
        # frame, wall time (CLOCK_MONOTONIC, one clock for both processes) of the last period.
        # A 16-byte file that both processes map (an unlinked temporary: nothing to clean up).
        self._clock_file = tempfile.TemporaryFile(prefix="kuatro-clock-")
        self._clock_file.truncate(16)
        self._map: mmap.mmap | None = mmap.mmap(self._clock_file.fileno(), 16)
        self._clock = np.ndarray((2,), dtype=np.float64, buffer=self._map)
        options = {"client": client, "connect": connect, "workers": workers, "gain": gain}
        self._conn = Connection(os.dup(ours.fileno()))
        ours.close()
        self._process = subprocess.Popen(
            [sys.executable, "-m", "kuatro.audio.engine", str(theirs.fileno()), str(self._clock_file.fileno())],
            pass_fds=(theirs.fileno(), self._clock_file.fileno()),
            stdin=subprocess.DEVNULL,
        )
        theirs.close()
        self._conn.send((list(names), str(soundfont), options))
        if not self._conn.poll(START_TIMEOUT_S):
            self._kill()
            raise KuatroError(f"the sound engine did not start within {START_TIMEOUT_S:g} s")
        try:
            reply = self._conn.recv()
        except EOFError:
            self._kill()
            raise KuatroError("the sound engine exited at start (its error is above)") from None
        if reply[0] == "error":
            self._wait(5.0)
            raise KuatroError(reply[1])
        _, self.sample_rate, self.blocksize, self.client_name, self.connected = reply
        self.final: dict[str, Any] | None = None

    def now_frame(self) -> int:
        """The output frame now (the last period's start plus the time since)."""
        frame, wall = self._clock[0], self._clock[1]
        if wall == 0.0:
            return 0
        return int(frame + (time.monotonic() - wall) * self.sample_rate)

    def note(
        self,
        program: int,
        drum: bool,
        pitch: int,
        velocity: int,
        on_frames: int,
        frames: int,
        start: int,
        gains: np.ndarray,
        channel: int,
    ) -> None:
        """Sound one note's voice from output frame ``start`` through ``gains``."""
        self._conn.send(
            ("note", program, int(drum), pitch, velocity, on_frames, frames, int(start), gains.tolist(), channel)
        )

    def channel_gain(self, channel: int, gain: float, frame: int) -> None:
        """Scale MIDI ``channel`` by ``gain`` from output frame ``frame`` on."""
        self._conn.send(("gain", channel, float(gain), int(frame)))

    def stats(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """The engine's figures now (after ``close``: its final ones)."""
        if self.final is not None:
            return self.final
        self._conn.send(("stats",))
        if not self._conn.poll(timeout_s):
            raise KuatroError("the sound engine does not answer")
        return self._conn.recv()[1]

    def close(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """Fade out, stop the process; the final stats. Safe to call twice."""
        if self.final is not None:
            return self.final
        self.final = {}
        try:
            self._conn.send(("close",))
            while self._conn.poll(timeout_s):
                reply = self._conn.recv()
                if reply[0] == "closed":
                    self.final = reply[1]
                    break
        except (EOFError, OSError):
            pass
        if not self._wait(timeout_s):
            self._kill()
        self._conn.close()
        self._free()
        return self.final

    def _wait(self, timeout_s: float) -> bool:
        try:
            self._process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return False
        return True

    def _kill(self) -> None:
        self._process.terminate()
        self._wait(5.0)
        self._free()

    def _free(self) -> None:
        shared, self._map = getattr(self, "_map", None), None
        if shared is not None:
            self._clock = np.zeros(2)  # the view of the map goes before the map closes
            shared.close()
            self._clock_file.close()


def main(argv: list[str]) -> int:
    """``python -m kuatro.audio.engine SOCKET_FD CLOCK_FD``: the engine process (started by
    SpeakerEngine, which passes it the two descriptors)."""
    # Its warnings (speakers left unconnected, a note that cannot render) read as the command's own.
    logging.basicConfig(level=logging.WARNING, format="kuatro: %(message)s")
    conn = Connection(int(argv[0]))
    shared = mmap.mmap(int(argv[1]), 16)
    clock = np.ndarray((2,), dtype=np.float64, buffer=shared)
    try:
        names, soundfont, options = conn.recv()
        _engine(conn, clock, names, soundfont, options)
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        del clock
        shared.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
