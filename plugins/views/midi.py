"""View ``midi``: plays a piece's notes on a MIDI port and/or writes them to a MIDI file.

Options (installation file ``views: {midi: {...}}``, or ``midi:port=NAME,file=PATH``; a bare
argument is a file when it ends in ``.mid``/``.midi``, else a port name)::

    port: Kuatro            # open this output port, or create a virtual one of that name
    file: performance.mid   # a Standard MIDI File of the performance, written at close
    program: 42             # GM program (0-based; 42 = cello) for every channel that plays
    programs: {1: 40}       # per-channel programs
    channel: null           # force every note onto one channel
    backend: null           # a mido backend, e.g. mido.backends.rtmidi/UNIX_JACK

With neither ``port`` nor ``file``: a virtual port ``Kuatro`` where the system allows it,
otherwise a file named after the piece and the moment the run began, in the user's data
directory (``$XDG_DATA_HOME/kuatro/performances/<piece>-YYYYmmdd-HHMMSS.mid``, ``~/.local/share``
by default; outside a performance ``kuatro-performance-YYYYmmdd-HHMMSS.mid`` in the working
directory): a new name per run, so nothing overwrites an earlier one (SPEC §11). It is logged
as a warning and in ``file`` for the command to print.

In a performance the piece's ``program``/``programs`` are the defaults of ``program``/
``programs`` (so no other instrument sounds before the piece's own), and the file carries the
piece's title, tempo map, time signature and section markers. Continuous mappings arrive as
ControlEvents of kind ``midi`` (CC), ``bend`` (pitch wheel) and ``aftertouch``; ``osc``,
``tempo``, ``marker`` and ``metre`` events are for the file (or other views) only.

The backend is ``backend``, else ``$MIDO_BACKEND``, else JACK when a JACK server is running,
else the system's own (ALSA, CoreMIDI, Windows MM). ``python -m kuatro.plugins.views.midi``
lists what is available.

Timing contract: ``play(event)`` is called at (or, under a virtual clock, just before) the
note's time ``event.t`` and sends the note-on at once; the note-off is due at ``t +
duration_s`` and is sent by ``tick(now)``, which the view host calls every frame, and in
any case by ``close()``, which also ends every sounding note and sends All Notes Off (CC 123)
on every channel, so a crash or Ctrl-C leaves nothing stuck (the performance closes its views
in a ``finally``). The file's timing comes from ``event.t`` alone (``kuatro.music.midifile``:
480 ticks per quarter through the tempo events), so it is exact and byte-identical for the
same events.
"""

from __future__ import annotations

import dataclasses
import heapq
import logging
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mido

from kuatro import hookimpl
from kuatro.errors import KuatroError
from kuatro.music.midifile import MIDI_KINDS, control_message, note_schedule, performance_midi, seconds_to_tick
from kuatro.sound import RELEASE, ControlEvent, NoteEvent, SoundEvent, released
from kuatro.support.logs import quiet_stderr
from kuatro.view import View

CLOSE_DRAIN_S = 0.1  # time for the MIDI system to take the last messages before the port closes
log = logging.getLogger(__name__)

RTMIDI = "mido.backends.rtmidi"
DEFAULT_PORT = "Kuatro"
DEFAULT_FILE = "kuatro-performance.mid"  # the stem outside a performance (stamped per run)


def data_dir() -> Path:
    """Where Kuatro keeps what it writes for the user: ``$XDG_DATA_HOME/kuatro``."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "kuatro"


def stamped(folder: Path, stem: str, now: float | None = None) -> Path:
    """``folder/stem-YYYYmmdd-HHMMSS.mid`` at local time ``now`` (default: now), with ``-2``,
    ``-3``… when that name is taken (two runs in one second): never an existing file."""
    base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S', time.localtime(now))}"
    path, k = folder / f"{base}.mid", 1
    while path.exists():
        k += 1
        path = folder / f"{base}-{k}.mid"
    return path


def slug(title: str) -> str:
    """A file name made of a title: ``"Liminal Space"`` → ``liminal-space``."""
    out = "".join(ch.lower() if ch.isalnum() else "-" for ch in title)
    return "-".join(part for part in out.split("-") if part) or "performance"


DRUM_CHANNEL = 9
ALL_NOTES_OFF = 123
# APIs that can create virtual ports (Windows MM cannot).
VIRTUAL_APIS = ("LINUX_ALSA", "UNIX_JACK", "MACOSX_CORE")
INSTALL_HINT = (
    "no MIDI backend: install python-rtmidi (pip install '.[midi]' in Kuatro's checkout, or pip install python-rtmidi)"
)
#: Windows cannot make virtual ports: a loopback driver makes one that Kuatro opens by name.
LOOPMIDI = "install a loopback MIDI driver such as loopMIDI, add a port and name it with --midi-port NAME"


@dataclass(frozen=True)
class MidiOptions:
    port: str | None = None
    file: str | None = None
    program: int = 42
    programs: dict[int, int] = field(default_factory=dict)
    channel: int | None = None
    backend: str | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.program <= 127:
            raise ValueError(f"program {self.program} is outside 0..127")
        programs: dict[int, int] = {}
        for key, value in self.programs.items():
            try:
                channel, program = int(key), int(value)
            except (TypeError, ValueError):
                raise ValueError(f"programs: expected channel: program numbers, got {key!r}: {value!r}") from None
            if not (0 <= channel <= 15 and 0 <= program <= 127):
                raise ValueError(f"programs: channel {channel} must be 0..15 and program {program} 0..127")
            programs[channel] = program
        object.__setattr__(self, "programs", programs)
        if self.channel is not None and not 0 <= self.channel <= 15:
            raise ValueError(f"channel {self.channel} is outside 0..15")
        if self.port is not None and not self.port.strip():
            raise ValueError("port: the name is empty")
        if self.file is not None and not self.file.strip():
            raise ValueError("file: the path is empty")


# -- backends and ports -----------------------------------------------------------------------


def _rtmidi_apis() -> list[str]:
    """The rtmidi APIs compiled in (mido's names: LINUX_ALSA, UNIX_JACK, ...)."""
    try:
        import rtmidi
    except ImportError as e:
        raise KuatroError(INSTALL_HINT) from e
    names = {getattr(rtmidi, n): n.removeprefix("API_") for n in dir(rtmidi) if n.startswith("API_")}
    return [names[a] for a in rtmidi.get_compiled_api() if names.get(a) not in (None, "RTMIDI_DUMMY", "UNSPECIFIED")]


def api_usable(api: str) -> bool:
    """Whether rtmidi's ``api`` works here (ALSA: the sequencer exists; JACK: a server runs).
    Never starts a JACK server."""
    import rtmidi

    rtapi = getattr(rtmidi, f"API_{api}", None)
    if rtapi is None:
        return False
    with quiet_stderr():
        try:
            probe = rtmidi.MidiOut(rtapi=rtapi, name="kuatro-probe")
        except Exception:  # rtmidi raises SystemError/RuntimeError subclasses per API
            return False
        probe.delete()
    return True


def jack_running() -> bool:
    """Whether a JACK server answers (through rtmidi's JACK API)."""
    try:
        return "UNIX_JACK" in _rtmidi_apis() and api_usable("UNIX_JACK")
    except KuatroError:
        return False


def midi_backend(name: str | None = None) -> mido.Backend:
    """The mido backend to use: ``name``, else ``$MIDO_BACKEND``, else rtmidi on JACK when a
    JACK server runs, else rtmidi on the first system API that works.

    :raises KuatroError: python-rtmidi missing, the named backend unusable, or no API works.
    """
    chosen = name or os.environ.get("MIDO_BACKEND") or None
    if chosen:
        try:
            backend = mido.Backend(chosen, load=True)
        except ImportError as e:
            hint = INSTALL_HINT if "rtmidi" in chosen else f"cannot load MIDI backend {chosen!r}"
            raise KuatroError(f"{hint}: {e}") from e
        except (ValueError, AttributeError) as e:
            raise KuatroError(f"MIDI backend {chosen!r}: {e}") from e
        return backend
    apis = _rtmidi_apis()
    order = (["UNIX_JACK"] if "UNIX_JACK" in apis else []) + [a for a in apis if a != "UNIX_JACK"]
    for api in order:
        if api_usable(api):
            return mido.Backend(f"{RTMIDI}/{api}", load=True)
    raise KuatroError(
        f"no MIDI system works here: rtmidi has {', '.join(apis) or 'no API'}; ALSA needs /dev/snd/seq, JACK a "
        f"running server, e.g. jackd -d dummy; on Windows, {LOOPMIDI}. Or write a MIDI file: --midi-file PATH, or "
        "file: in the midi view's options"
    )


def _backend_api(backend: mido.Backend) -> str | None:
    return backend.api or None


def output_names(backend: mido.Backend) -> list[str]:
    """The output ports the backend sees (empty when it cannot list them)."""
    with quiet_stderr():
        try:
            return list(backend.get_output_names())
        except Exception as e:
            log.debug("cannot list MIDI outputs of %s: %s", backend, e)
            return []


def describe_midi() -> str:
    """What MIDI output is available here, one line per rtmidi API, for error messages and
    ``python -m kuatro.plugins.views.midi``."""
    try:
        apis = _rtmidi_apis()
    except KuatroError as e:
        return str(e)
    lines = []
    for api in apis:
        if not api_usable(api):
            why = "no server running" if api == "UNIX_JACK" else "not available on this system"
            lines.append(f"{api}: {why}")
            continue
        names = output_names(mido.Backend(f"{RTMIDI}/{api}", load=True))
        virtual = "can create virtual ports" if api in VIRTUAL_APIS else "no virtual ports"
        lines.append(f"{api}: {virtual}; outputs: {', '.join(map(repr, names)) or 'none'}")
    env = os.environ.get("MIDO_BACKEND")
    if env:
        lines.append(f"MIDO_BACKEND={env}")
    return "\n".join(lines) or "rtmidi has no MIDI API compiled in"


def _match_port(name: str, names: list[str]) -> str | None:
    """``name`` among the backend's outputs: exactly, or as the client part of a JACK/ALSA
    name (``Foo`` matches ``Foo:Foo 128:0`` and ``Foo:out``) when that is unambiguous."""
    if name in names:
        return name
    close = [n for n in names if n.split(":")[0] == name or n.startswith(name + " ")]
    return close[0] if len(close) == 1 else None


def open_output(name: str, backend: mido.Backend, *, where: str = "views.midi") -> tuple[mido.ports.BaseOutput, str]:
    """Open the output port ``name``, or create a virtual port of that name where the backend
    can. Returns the port and a description for the log.

    :raises KuatroError: neither is possible; the message lists the available outputs.
    """
    names = output_names(backend)
    match = _match_port(name, names)
    try:
        with quiet_stderr():
            if match is not None:
                return backend.open_output(match), f"MIDI port {match!r} ({backend.name})"
            api = _backend_api(backend)
            if api is not None and api not in VIRTUAL_APIS:
                hint = f"; {LOOPMIDI}" if api == "WINDOWS_MM" else ""
                raise OSError(f"{api} cannot create virtual ports{hint}")
            # client_name: the port shows up under its own name (JACK "Name:Name").
            return backend.open_output(
                name, virtual=True, client_name=name
            ), f"virtual MIDI port {name!r} ({backend.name})"
    except (OSError, SystemError, RuntimeError, ValueError) as e:
        available = ", ".join(map(repr, names)) or "none"
        raise KuatroError(f"{where}: cannot open or create MIDI port {name!r}: {e} (outputs: {available})") from e


# -- the view ---------------------------------------------------------------------------------


class MidiView(View):
    """Notes on a MIDI port and/or in a MIDI file; see the module docstring.

    :param output: an already open mido output port to use instead of ``port`` (tests, or a
        host application that owns its ports).
    """

    name = "midi"
    description = "plays the piece's notes on a MIDI port (virtual where possible) and/or writes a MIDI file"
    Options = MidiOptions
    accepts_sound = True
    accepts_scene = False

    def __init__(
        self,
        argument: str | None = None,
        options: Mapping[str, Any] | None = None,
        *,
        output: mido.ports.BaseOutput | None = None,
        temporary: bool = False,
    ) -> None:
        """:param temporary: the file is the caller's, deleted after use (``--audio``'s MIDI):
        its writing is not announced."""
        super().__init__(argument, options)
        self.temporary = temporary
        # The options the user wrote: those win over the piece's program.
        self._given = set(options or {}) | set(self._parse_argument(argument))
        self._given_output = output
        self.port: mido.ports.BaseOutput | None = None
        self.port_description = ""
        self.file: Path | None = Path(self.options.file).expanduser() if self.options.file else None
        self.events: list[SoundEvent] = []  # what the file will hold (kept only for a file)
        self._pending: list[tuple[float, int, int, int]] = []  # (off time, seq, channel, pitch)
        # (channel, pitch) -> (seq, on time, off time) of the note sounding on that key
        self._sounding: dict[tuple[int, int], tuple[int, float, float]] = {}
        self._programmed: set[int] = set()
        # (channel, pitch) -> (MIDI tick, note) of the last strike of that key, for ``merge_unison``
        self._struck: dict[tuple[int, int], tuple[int, NoteEvent]] = {}
        self._seq = 0
        self._open = False
        self._closed = False
        self.notes_on = 0
        self.notes_off = 0

    def _parse_argument(self, argument: str | None) -> dict[str, Any]:
        if argument and "=" not in argument:
            if argument.lower().endswith((".mid", ".midi")):
                return {"file": argument}
            return {"port": argument}
        return super()._parse_argument(argument)

    def open(self) -> None:
        """Open or create the port (``KuatroError`` when impossible); choose the fallback file
        when neither a port nor a file was asked for and no virtual port can be made."""
        if self._open:
            return
        o = self.options
        if self._given_output is not None:
            self.port, self.port_description = self._given_output, f"MIDI port {self._given_output.name!r}"
        elif o.port is not None:
            self.port, self.port_description = open_output(o.port, midi_backend(o.backend))
        elif self.file is None:
            try:
                self.port, self.port_description = open_output(DEFAULT_PORT, midi_backend(o.backend))
            except KuatroError as e:
                self.file = self._default_file()
                log.warning("views.midi: no MIDI port, so writing the performance to %s. %s", self.file, e)
        if self.port is not None:
            log.info("views.midi: playing on %s", self.port_description)
            self._program(o.channel if o.channel is not None else 0)
        if self.file is not None and not self.temporary:
            log.info("views.midi: the performance will be written to %s", self.file)
        self._open = True

    def _piece(self) -> Any:
        performance = getattr(getattr(self, "show", None), "performance", None)
        return getattr(performance, "piece", None)

    def _default_file(self) -> Path:
        piece = self._piece()
        if piece is None:
            return stamped(Path.cwd(), Path(DEFAULT_FILE).stem)
        return stamped(data_dir() / "performances", slug(piece.title))

    def _default_program(self, channel: int) -> int:
        """The program of ``channel``: the view's own option when given, else the piece's."""
        if channel in self.options.programs:
            return self.options.programs[channel]
        piece = self._piece()
        if piece is not None and "program" not in self._given:
            if channel in piece.programs:
                return int(piece.programs[channel])
            if piece.program is not None:
                return int(piece.program)
        return self.options.program

    def merge_unison(self, event: NoteEvent) -> tuple[bool, NoteEvent | None]:
        """Whether ``event`` strikes a key that a note struck at the same MIDI tick holds
        (``kuatro.piece.schedule.MergesUnisons``): MIDI cannot sound one key twice, so the two
        are one note, as long as the longer (as in the MIDI file, ``note_schedule``). Returns
        ``(False, None)`` for a note of its own; ``(True, note)`` for a unison, where ``note``
        is the longer one moved to the first one's time (so that a live port merges it too), or
        None when the first is the longer. The performance then counts and writes no new note
        (one count of notes everywhere, issue 11); the log says so."""
        key = (min(15, max(0, event.channel)), min(127, max(0, event.pitch)))
        tick = seconds_to_tick(event.t)
        struck = self._struck.get(key)
        if struck is None or struck[0] != tick:
            self._struck[key] = (tick, event)
            return False, None
        first = struck[1]
        log.info(
            "t=%.3f s: pitch %d on channel %d struck twice at once (%s and %s): one note, %.3f s long",
            event.t,
            event.pitch,
            event.channel,
            first.source or "?",
            event.source or "?",
            max(first.duration_s, event.duration_s),
        )
        if event.duration_s > first.duration_s:
            return True, dataclasses.replace(event, t=first.t)
        return True, None

    # -- sending --------------------------------------------------------------------------

    def _send(self, msg: mido.Message) -> None:
        if self.port is not None:
            self.port.send(msg)

    def _program(self, channel: int) -> None:
        if channel in self._programmed or channel == DRUM_CHANNEL:
            return
        self._programmed.add(channel)
        program = self._default_program(channel)
        self._send(mido.Message("program_change", channel=channel, program=program))

    def _note_off(self, channel: int, pitch: int) -> None:
        self._send(mido.Message("note_off", channel=channel, note=pitch, velocity=0))
        self.notes_off += 1

    def _play(self, event: SoundEvent) -> None:
        if self._closed:
            raise KuatroError("views.midi: play() after close()")
        if not self._open:
            self.open()
        forced = self.options.channel
        if forced is not None and event.channel != forced:
            event = dataclasses.replace(event, channel=forced)
        if self.file is not None:
            self.events.append(event)
        self._tick(event.t)  # earlier notes end before this one starts
        if isinstance(event, ControlEvent):
            if event.kind == RELEASE:  # a held note let go, a loop stopped: its note-off now
                key = (min(15, max(0, event.channel)), min(127, max(0, event.value)))
                if key in self._sounding and self._sounding[key][1] <= event.t:
                    del self._sounding[key]
                    self._note_off(*key)
                return
            if event.kind in MIDI_KINDS:
                if event.is_program:
                    self._programmed.add(event.channel)
                self._send(control_message(event))
            return
        assert isinstance(event, NoteEvent)
        channel = min(15, max(0, event.channel))
        pitch = min(127, max(0, event.pitch))
        self._program(channel)
        key = (channel, pitch)
        off = event.t + max(0.0, event.duration_s)
        self._seq += 1
        if key in self._sounding:
            _, started, until = self._sounding[key]
            if started == event.t:  # a unison: one note, as long as the longer (as in the file)
                off = max(off, until)
                self._sounding[key] = (self._seq, started, off)
                heapq.heappush(self._pending, (off, self._seq, channel, pitch))
                return
            self._note_off(channel, pitch)  # the same key again: end the sounding note first
        self._sounding[key] = (self._seq, event.t, off)
        self._send(mido.Message("note_on", channel=channel, note=pitch, velocity=min(127, max(1, event.velocity))))
        self.notes_on += 1
        heapq.heappush(self._pending, (off, self._seq, channel, pitch))

    def _tick(self, t: float) -> None:
        """Send the note-offs due by performance time ``t``. The host ticks every frame (and
        ``play`` does it itself before each note)."""
        while self._pending and self._pending[0][0] <= t:
            _, seq, channel, pitch = heapq.heappop(self._pending)
            if self._sounding.get((channel, pitch), (None,))[0] == seq:  # not re-struck since
                del self._sounding[(channel, pitch)]
                self._note_off(channel, pitch)

    @property
    def sounding(self) -> int:
        """How many notes are on now."""
        return len(self._sounding)

    def close(self) -> None:
        """End every sounding note, All Notes Off on all channels, release the port, then write
        the file (atomically). Safe to call twice; port errors are logged, not raised, so that
        the file is still written on the way out of a crash."""
        if self._closed:
            return
        self._closed = True
        port, self.port = self.port, None
        if port is not None:
            try:
                for channel, pitch in sorted(self._sounding):
                    port.send(mido.Message("note_off", channel=channel, note=pitch, velocity=0))
                    self.notes_off += 1
                for channel in range(16):
                    port.send(mido.Message("control_change", channel=channel, control=ALL_NOTES_OFF, value=0))
            except Exception:
                log.exception("views.midi: could not send the final note-offs to %s", self.port_description)
            finally:
                self._sounding.clear()
                self._pending.clear()
                if port is not self._given_output:
                    try:
                        # rtmidi hands messages to the MIDI system asynchronously (JACK's
                        # process callback drains a ring buffer): closing at once can lose the
                        # final note-offs, and with JACK races the callback and crashes.
                        time.sleep(CLOSE_DRAIN_S)
                        port.close()
                    except Exception:
                        log.exception("views.midi: could not close %s", self.port_description)
        if self.file is not None:
            from kuatro.support.atomic import write_atomic

            piece = self._piece()
            programs = {ch: self._default_program(ch) for ch in range(16)}
            title = piece.title if piece is not None else "Kuatro performance"
            # Held notes end where their release came (a note of the file has one length).
            self.events = released(self.events)
            data = performance_midi(self.events, program=self._default_program(0), programs=programs, title=title)
            try:
                self.file.parent.mkdir(parents=True, exist_ok=True)
                write_atomic(self.file, data)
            except OSError as e:
                raise KuatroError(f"views.midi: cannot write the MIDI file {self.file}: {e}") from e
            # The file's note-ons: unisons are one note there, as in the performance's count.
            notes = sum(
                m.type == "note_on" for _, m in note_schedule(e for e in self.events if isinstance(e, NoteEvent))
            )
            (log.debug if self.temporary else log.info)("views.midi: wrote %s (%d notes)", self.file, notes)


@hookimpl
def register_views(register: Any) -> None:
    register(MidiView)


if __name__ == "__main__":  # python -m kuatro.plugins.views.midi: what MIDI output is here
    print(describe_midi())
