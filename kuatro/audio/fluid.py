"""FluidSynth through its library (the ``pyfluidsynth`` binding of Debian's ``libfluidsynth3``).

Two uses:

- ``FluidOutput``: a synthesizer on one of FluidSynth's audio drivers (``jack``, ``pulseaudio``,
  ``alsa``, ``coreaudio``, ``dsound``, ``file``, or its default), fed through FluidSynth's own
  sequencer on the *sample clock*: every message is given the audio time at which it must
  sound, so notes keep their rhythm whatever the jitter of the frames that deliver them.
- ``VoiceRenderer``: a synthesizer with no driver that renders one note at a time, from
  silence, into a buffer (the live spatial mixer's notes, as ``kuatro.spatial.render`` renders
  them offline through the ``fluidsynth`` program).

pyfluidsynth 1.4 wraps no sequencer events for controls, pitch bend or channel pressure, nor a
float render into caller buffers: those few functions are declared here on the library that
pyfluidsynth itself loaded (``fluidsynth._fl``), so there is one libfluidsynth in the process.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path
from types import ModuleType
from typing import Any

import mido
import numpy as np

from kuatro.errors import KuatroError
from kuatro.support.logs import quiet_stderr

INSTALL_HINT = (
    "install FluidSynth's library and its Python binding: pip install '.[sound]' from the checkout "
    "(or pip install pyfluidsynth), with the system's libfluidsynth3 and fluid-soundfont-gm "
    "(Debian/Ubuntu: apt install libfluidsynth3 fluid-soundfont-gm; macOS: brew install fluid-synth)"
)
DRIVERS = ("jack", "pulseaudio", "alsa", "coreaudio", "dsound", "file", "oss", "sdl2", "pipewire", "portaudio")
TICKS_PER_S = 1000  # the sequencer's time scale: milliseconds
DRUM_CHANNEL = 9


_LIB: _Lib | None = None


class _Lib:
    """The libfluidsynth functions Kuatro calls, typed once."""

    def __init__(self, module: ModuleType) -> None:
        self.module = module
        fl = module._fl
        vp, i, u = ctypes.c_void_p, ctypes.c_int, ctypes.c_uint

        def f(name: str, result: Any, *args: Any) -> Any:
            fn = getattr(fl, name)
            fn.restype, fn.argtypes = result, list(args)
            return fn

        self.new_settings = f("new_fluid_settings", vp)
        self.setint = f("fluid_settings_setint", i, vp, ctypes.c_char_p, i)
        self.setnum = f("fluid_settings_setnum", i, vp, ctypes.c_char_p, ctypes.c_double)
        self.setstr = f("fluid_settings_setstr", i, vp, ctypes.c_char_p, ctypes.c_char_p)
        self.delete_settings = f("delete_fluid_settings", None, vp)
        self.new_synth = f("new_fluid_synth", vp, vp)
        self.delete_synth = f("delete_fluid_synth", None, vp)
        self.sfload = f("fluid_synth_sfload", i, vp, ctypes.c_char_p, i)
        self.noteon = f("fluid_synth_noteon", i, vp, i, i, i)
        self.noteoff = f("fluid_synth_noteoff", i, vp, i, i)
        self.program_change = f("fluid_synth_program_change", i, vp, i, i)
        self.cc = f("fluid_synth_cc", i, vp, i, i, i)
        self.system_reset = f("fluid_synth_system_reset", i, vp)
        fp = ctypes.POINTER(ctypes.c_float)
        self.write_float = f("fluid_synth_write_float", i, vp, i, fp, i, i, fp, i, i)
        self.new_driver = f("new_fluid_audio_driver", vp, vp, vp)
        self.delete_driver = f("delete_fluid_audio_driver", None, vp)
        self.new_sequencer2 = f("new_fluid_sequencer2", vp, i)
        self.delete_sequencer = f("delete_fluid_sequencer", None, vp)
        self.register_synth = f("fluid_sequencer_register_fluidsynth", ctypes.c_short, vp, vp)
        self.get_tick = f("fluid_sequencer_get_tick", u, vp)
        self.send_at = f("fluid_sequencer_send_at", i, vp, vp, u, i)
        self.new_event = f("new_fluid_event", vp)
        self.delete_event = f("delete_fluid_event", None, vp)
        self.set_source = f("fluid_event_set_source", None, vp, ctypes.c_short)
        self.set_dest = f("fluid_event_set_dest", None, vp, ctypes.c_short)
        self.ev_noteon = f("fluid_event_noteon", None, vp, i, ctypes.c_short, ctypes.c_short)
        self.ev_noteoff = f("fluid_event_noteoff", None, vp, i, ctypes.c_short)
        self.ev_cc = f("fluid_event_control_change", None, vp, i, ctypes.c_short, i)
        self.ev_program = f("fluid_event_program_change", None, vp, i, i)
        self.ev_bend = f("fluid_event_pitch_bend", None, vp, i, i)
        self.ev_pressure = f("fluid_event_channel_pressure", None, vp, i, i)
        self.ev_all_notes_off = f("fluid_event_all_notes_off", None, vp, i)


def library() -> _Lib:
    """libfluidsynth, loaded once. :raises KuatroError: the binding or the library is missing
    (the message says what to install)."""
    global _LIB
    if _LIB is not None:
        return _LIB
    try:
        import fluidsynth
    except (ImportError, OSError) as e:
        raise KuatroError(f"no FluidSynth library ({e}): {INSTALL_HINT}") from None
    if not hasattr(fluidsynth, "_fl") or not hasattr(fluidsynth, "Synth"):
        raise KuatroError(f"the Python module 'fluidsynth' here is not pyfluidsynth: {INSTALL_HINT}")
    try:
        _LIB = _Lib(fluidsynth)
    except AttributeError as e:  # a libfluidsynth older than 2.x
        raise KuatroError(f"this libfluidsynth lacks {e}: FluidSynth 2.x is needed ({INSTALL_HINT})") from None
    return _LIB


class _Synth:
    """A settings object and a synthesizer with one soundfont loaded (the common part)."""

    def __init__(self, soundfont: Path, settings: dict[str, Any]) -> None:
        self.lib = lib = library()
        self.settings = lib.new_settings()
        for key, value in settings.items():
            name = key.encode()
            if isinstance(value, bool | int):
                ok = lib.setint(self.settings, name, int(value))
            elif isinstance(value, float):
                ok = lib.setnum(self.settings, name, value)
            else:
                ok = lib.setstr(self.settings, name, str(value).encode())
            if ok != 0 and not key.startswith("audio."):  # a driver's settings exist only where it is built in
                raise KuatroError(f"FluidSynth setting {key}={value!r} refused")
        self.synth = lib.new_synth(self.settings)
        if not self.synth:
            lib.delete_settings(self.settings)
            raise KuatroError("FluidSynth could not create a synthesizer")
        with quiet_stderr():
            font = lib.sfload(self.synth, str(soundfont).encode(), 1)
        if font < 0:
            self._free()
            raise KuatroError(f"soundfont {str(soundfont)!r}: FluidSynth cannot load it (not a SoundFont 2 file?)")

    def _free(self) -> None:
        if self.synth:
            self.lib.delete_synth(self.synth)
            self.synth = None
        if self.settings:
            self.lib.delete_settings(self.settings)
            self.settings = None


class FluidOutput(_Synth):
    """FluidSynth on an audio driver, fed by its sample-clocked sequencer.

    :param driver: FluidSynth's ``audio.driver`` (None: its default for the platform).
    :param file: with ``driver="file"``, the WAV it writes (in real time).
    :param client_name: JACK's client name (``kuatro``: ports ``kuatro:left``/``right``).
    :param connect: JACK: join the outputs to the system's playback ports.
    :raises KuatroError: no library, an unloadable soundfont, or a driver that cannot open
        (no sound device, no server): one line saying which.
    """

    def __init__(
        self,
        soundfont: Path,
        driver: str | None = None,
        *,
        sample_rate: float = 48000.0,
        gain: float = 0.6,
        period: int = 256,
        file: str | None = None,
        client_name: str = "kuatro",
        connect: bool = False,
    ) -> None:
        settings: dict[str, Any] = {
            "synth.gain": float(gain),
            "synth.sample-rate": float(sample_rate),
            "audio.period-size": int(period),
        }
        if driver:
            settings["audio.driver"] = driver
        if driver == "jack":
            # The client's name; JACK's own rate wins over synth.sample-rate. Never start a
            # server with settings of FluidSynth's choosing (libjack reads this variable).
            os.environ.setdefault("JACK_NO_START_SERVER", "1")
            settings.update(
                {"audio.jack.id": client_name, "audio.jack.autoconnect": int(connect), "audio.jack.server": ""}
            )
        if driver == "file":
            settings.update({"audio.file.name": file or "kuatro-live.wav", "audio.file.type": "wav"})
        super().__init__(soundfont, settings)
        lib = self.lib
        self.sequencer = lib.new_sequencer2(0)  # 0: the synth's sample clock, not the system timer
        self.dest = lib.register_synth(self.sequencer, self.synth)
        self.event = lib.new_event()
        with quiet_stderr():
            self.driver = lib.new_driver(self.settings, self.synth)
        if not self.driver:
            self.close()
            raise KuatroError(
                f"FluidSynth cannot open its {driver or 'default'} audio driver here (no sound device or server)"
            )
        self.driver_name = driver or "default"
        self.late = 0  # messages that arrived after their time and sounded at once

    def now_ms(self) -> int:
        """The audio time now, in milliseconds of samples played since the driver started."""
        return int(self.lib.get_tick(self.sequencer))

    def send(self, msg: mido.Message, at_ms: int) -> None:
        """Schedule one channel message at audio time ``at_ms`` (at once when that has passed)."""
        lib, ev = self.lib, self.event
        now = self.now_ms()
        if at_ms < now:
            self.late += 1
            at_ms = now
        lib.set_source(ev, -1)
        lib.set_dest(ev, self.dest)
        kind, ch = msg.type, msg.channel
        if kind == "note_on" and msg.velocity > 0:
            lib.ev_noteon(ev, ch, msg.note, msg.velocity)
        elif kind in ("note_off", "note_on"):
            lib.ev_noteoff(ev, ch, msg.note)
        elif kind == "control_change":
            lib.ev_cc(ev, ch, msg.control, msg.value)
        elif kind == "program_change":
            lib.ev_program(ev, ch, msg.program)
        elif kind == "pitchwheel":
            lib.ev_bend(ev, ch, msg.pitch + 8192)  # FluidSynth's wheel is 0..16383, centre 8192
        elif kind == "aftertouch":
            lib.ev_pressure(ev, ch, msg.value)
        else:
            return
        lib.send_at(self.sequencer, ev, max(0, at_ms), 1)

    def silence(self) -> None:
        """All notes off on every channel, now."""
        lib, ev = self.lib, self.event
        for ch in range(16):
            lib.set_source(ev, -1)
            lib.set_dest(ev, self.dest)
            lib.ev_all_notes_off(ev, ch)
            lib.send_at(self.sequencer, ev, self.now_ms(), 1)

    def close(self) -> None:
        """Stop the driver and free everything (the driver first: it calls into the synth)."""
        lib = self.lib
        if getattr(self, "driver", None):
            lib.delete_driver(self.driver)
            self.driver = None
        if getattr(self, "sequencer", None):
            lib.delete_sequencer(self.sequencer)
            self.sequencer = None
        if getattr(self, "event", None):
            lib.delete_event(self.event)
            self.event = None
        self._free()


class VoiceRenderer(_Synth):
    """Renders single notes from silence into float buffers (mono: the mean of FluidSynth's
    left and right, as the offline render reads its WAV)."""

    CHUNK = 4096

    def __init__(self, soundfont: Path, *, sample_rate: float = 48000.0, gain: float = 0.6) -> None:
        super().__init__(soundfont, {"synth.gain": float(gain), "synth.sample-rate": float(sample_rate)})
        self.sample_rate = sample_rate
        self._left = np.zeros(self.CHUNK, dtype=np.float32)
        self._right = np.zeros(self.CHUNK, dtype=np.float32)
        ptr = ctypes.POINTER(ctypes.c_float)
        self._lp = self._left.ctypes.data_as(ptr)
        self._rp = self._right.ctypes.data_as(ptr)

    def render(
        self,
        out: np.ndarray,
        *,
        program: int,
        drum: bool,
        pitch: int,
        velocity: int,
        on_frames: int,
        progress: Any = None,
    ) -> None:
        """Render the note into ``out`` (float32, its whole cut: held ``on_frames``, then its
        release), chunk by chunk; ``progress(frames)`` after each chunk says how much is ready."""
        lib, synth = self.lib, self.synth
        lib.system_reset(synth)  # no voice, no reverb tail of the note before
        channel = DRUM_CHANNEL if drum else 0
        if not drum:
            lib.program_change(synth, 0, int(program))
        lib.noteon(synth, channel, int(pitch), int(velocity))
        done, total = 0, len(out)
        off = min(on_frames, total)
        while done < total:
            if done == off:
                lib.noteoff(synth, channel, int(pitch))
            n = min(self.CHUNK, total - done, off - done if done < off else total - done)
            lib.write_float(synth, n, self._lp, 0, 1, self._rp, 0, 1)
            np.add(self._left[:n], self._right[:n], out=out[done : done + n])
            out[done : done + n] *= 0.5
            done += n
            if progress is not None:
                progress(done)
        if off >= total:
            lib.noteoff(synth, channel, int(pitch))

    def close(self) -> None:
        self._free()
