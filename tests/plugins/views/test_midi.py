"""The ``midi`` view: ports (through a recording port, and through JACK), files, no stuck notes."""

from __future__ import annotations

import os
import re
import sys
import time

import mido
import pytest

from kuatro.errors import ConfigError, KuatroError
from kuatro.music import MusicalClock, phrase
from kuatro.music.midifile import performance_midi
from kuatro.plugins.views import midi as midi_view
from kuatro.plugins.views.midi import MidiView, jack_running
from kuatro.registry import load_plugins
from kuatro.sound import ControlEvent, NoteEvent


class RecordingPort(mido.ports.BaseOutput):
    """An output port that keeps what it was sent."""

    def __init__(self) -> None:
        super().__init__("recorder")
        self.sent: list[mido.Message] = []

    def _send(self, msg: mido.Message) -> None:
        self.sent.append(msg)


def kinds(port: RecordingPort) -> list[tuple]:
    out = []
    for m in port.sent:
        if m.type in ("note_on", "note_off"):
            out.append((m.type, m.channel, m.note))
        elif m.type == "control_change":
            out.append(("cc", m.channel, m.control))
        else:
            out.append((m.type, m.channel, m.program))
    return out


def assert_no_stuck_notes(messages: list[mido.Message]) -> None:
    down: set[tuple[int, int]] = set()
    for m in messages:
        if m.type == "note_on" and m.velocity > 0:
            assert (m.channel, m.note) not in down, f"key {m.note} struck twice without note-off"
            down.add((m.channel, m.note))
        elif m.type in ("note_on", "note_off"):
            down.discard((m.channel, m.note))
    assert not down, f"stuck notes: {down}"


def test_registered_as_a_sound_view():
    plugins = load_plugins(entry_points=False)
    cls = plugins.view("midi")
    assert cls is MidiView and cls.accepts_sound and not cls.accepts_scene


def test_options_from_the_argument_and_errors():
    assert MidiView("take.mid").options.file == "take.mid"
    assert MidiView("Kuatro Out").options.port == "Kuatro Out"
    view = MidiView("port=A,file=b.mid,program=0,channel=3")
    assert (view.options.port, view.options.file, view.options.program, view.options.channel) == ("A", "b.mid", 0, 3)
    assert MidiView(options={"programs": {"1": 40}}).options.programs == {1: 40}
    with pytest.raises(ConfigError, match="did you mean 'channel'"):
        MidiView(options={"chanel": 1})
    with pytest.raises(ConfigError, match="program 200"):
        MidiView(options={"program": 200})
    with pytest.raises(ConfigError, match="channel 16"):
        MidiView(options={"channel": 16})


def test_note_offs_are_sent_by_advance_and_before_later_notes():
    port = RecordingPort()
    view = MidiView(output=port)
    view.open()
    assert kinds(port) == [("program_change", 0, 42)]
    view.play(NoteEvent(0.0, 60, 90, 1.0))
    view.play(NoteEvent(0.5, 64, 90, 2.0))
    assert view.sounding == 2
    view.tick(0.99)
    assert ("note_off", 0, 60) not in kinds(port)
    view.tick(1.0)
    assert kinds(port)[-1] == ("note_off", 0, 60)
    view.play(NoteEvent(3.0, 67, 90, 1.0))  # 64 ended at 2.5, before 67 starts
    assert kinds(port)[-2:] == [("note_off", 0, 64), ("note_on", 0, 67)]
    view.close()
    assert_no_stuck_notes(port.sent)


def test_close_ends_every_sounding_note_and_sends_all_notes_off():
    port = RecordingPort()
    view = MidiView(output=port)
    view.open()
    for ev in MusicalClock(60).schedule(phrase("G2+D3+B3*4"), 0.0, channel=2):
        view.play(ev)
    view.tick(1.0)
    assert view.sounding == 3
    view.close()
    tail = kinds(port)[-19:]
    assert sorted(tail[:3]) == [("note_off", 2, 43), ("note_off", 2, 50), ("note_off", 2, 59)]
    assert tail[3:] == [("cc", ch, 123) for ch in range(16)]
    assert_no_stuck_notes(port.sent)
    view.close()  # twice is fine
    with pytest.raises(KuatroError, match="after close"):
        view.play(NoteEvent(5.0, 60, 90, 1.0))


def test_ctrl_c_leaves_no_stuck_notes():
    port = RecordingPort()
    view = MidiView(output=port)
    view.open()
    events = MusicalClock(120).schedule(phrase("C4*8+E4*8 G4/4 A4 B4 C5"), 0.0)
    with pytest.raises(KeyboardInterrupt):
        try:
            for k, ev in enumerate(events):
                view.play(ev)
                view.tick(ev.t)
                if k == 3:
                    raise KeyboardInterrupt
        finally:
            view.close()  # what the performance does in its finally
    assert_no_stuck_notes(port.sent)
    assert ("cc", 0, 123) in kinds(port)


def test_a_restruck_key_is_ended_first_and_unisons_sound_once():
    port = RecordingPort()
    view = MidiView(output=port)
    view.open()
    view.play(NoteEvent(0.0, 60, 90, 2.0))
    view.play(NoteEvent(0.0, 60, 90, 3.0))  # unison: one note, the longer
    view.play(NoteEvent(1.0, 60, 90, 0.5))  # restrike
    view.tick(1.5)
    view.tick(10.0)
    notes = [k for k in kinds(port) if k[0].startswith("note")]
    assert notes == [("note_on", 0, 60), ("note_off", 0, 60), ("note_on", 0, 60), ("note_off", 0, 60)]
    view.close()
    assert_no_stuck_notes(port.sent)


def test_programs_per_channel_and_a_forced_channel():
    port = RecordingPort()
    view = MidiView(options={"programs": {1: 40}}, output=port)
    view.open()
    view.play(NoteEvent(0.0, 60, 90, 1.0, channel=1))
    view.play(NoteEvent(0.0, 36, 90, 1.0, channel=9))
    view.play(ControlEvent(0.5, 20, control=None, channel=3))
    view.play(NoteEvent(1.0, 62, 90, 1.0, channel=3))
    programs = [k for k in kinds(port) if k[0] == "program_change"]
    assert programs == [("program_change", 0, 42), ("program_change", 1, 40), ("program_change", 3, 20)]
    view.close()
    forced = RecordingPort()
    view = MidiView(options={"channel": 5}, output=forced)
    view.open()
    view.play(NoteEvent(0.0, 60, 90, 1.0, channel=1))
    view.close()
    assert {m.channel for m in forced.sent if m.type.startswith("note")} == {5}


def test_the_file_is_exact_and_byte_identical(tmp_path):
    events = MusicalClock(60, beats_per_bar=3).schedule(phrase("G2+D3+B3 C4*3/2+G2*2+E3*2 B3/2"), 0.123, source="x")
    events.append(ControlEvent(0.5, 100, control=7))
    paths = []
    for k in range(2):
        view = MidiView(options={"file": str(tmp_path / f"{k}.mid")})
        view.open()
        assert view.port is None  # a file only
        for ev in sorted(events, key=lambda e: e.t):
            view.play(ev)
            view.tick(ev.t)
        view.close()
        paths.append(tmp_path / f"{k}.mid")
    assert paths[0].read_bytes() == paths[1].read_bytes() == performance_midi(events)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["0.mid", "1.mid"]  # no temporary files
    mid = mido.MidiFile(paths[0])
    ons = [m for m in mido.merge_tracks(mid.tracks) if m.type == "note_on" and m.velocity > 0]
    assert len(ons) == 7


def test_port_and_file_at_once(tmp_path):
    port = RecordingPort()
    view = MidiView(options={"file": str(tmp_path / "both.mid")}, output=port)
    view.open()
    for ev in MusicalClock(90).schedule(phrase("C4 D4 E4"), 0.0):
        view.play(ev)
    view.close()
    assert sum(m.type == "note_on" for m in port.sent) == 3
    assert (tmp_path / "both.mid").stat().st_size > 0


def test_without_port_or_file_and_no_midi_system_a_file_is_written(tmp_path, monkeypatch, caplog):
    def no_backend(name=None):
        raise KuatroError("no MIDI system works here")

    monkeypatch.setattr(midi_view, "midi_backend", no_backend)
    monkeypatch.chdir(tmp_path)
    view = MidiView()
    with caplog.at_level("WARNING"):
        view.open()
    assert f"writing the performance to {view.file}" in caplog.text
    # A new name per run (SPEC §11): kuatro-performance-YYYYmmdd-HHMMSS.mid, never an older one's.
    assert view.file is not None and re.fullmatch(r"kuatro-performance-\d{8}-\d{6}(-\d+)?\.mid", view.file.name)
    view.play(NoteEvent(0.0, 60, 90, 1.0))
    view.close()
    assert view.file.parent == tmp_path and view.file.exists()


class FakeBackend:
    """A mido backend whose system cannot create virtual ports (as Windows MM)."""

    name = "fake"
    api = "WINDOWS_MM"

    def get_output_names(self) -> list[str]:
        return ["Synth A", "Synth B"]

    def open_output(self, name: str, **kwargs: object) -> RecordingPort:
        return RecordingPort()


def test_a_named_port_that_cannot_be_opened_or_created(monkeypatch):
    monkeypatch.setattr(midi_view, "midi_backend", lambda name=None: FakeBackend())
    view = MidiView(options={"port": "Missing"})
    with pytest.raises(KuatroError, match="cannot open or create MIDI port 'Missing'.*'Synth A', 'Synth B'"):
        view.open()
    found = MidiView(options={"port": "Synth B"})
    found.open()
    assert "Synth B" in found.port_description
    found.close()


def test_without_python_rtmidi_the_error_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "rtmidi", None)  # import rtmidi raises ImportError
    monkeypatch.delenv("MIDO_BACKEND", raising=False)
    with pytest.raises(KuatroError, match="install python-rtmidi"):
        MidiView(options={"port": "X"}).open()
    assert "install python-rtmidi" in midi_view.describe_midi()


def test_an_unknown_backend_is_a_clear_error():
    with pytest.raises(KuatroError, match="nonexistent"):
        midi_view.midi_backend("mido.backends.nonexistent")


def test_describe_midi_lists_the_apis():
    text = midi_view.describe_midi()
    assert "UNIX_JACK" in text or "LINUX_ALSA" in text or "MACOSX_CORE" in text or "WINDOWS_MM" in text


# -- through a real JACK server (jackd -d dummy, started by .ci/services.sh) ---------------------

needs_jack = pytest.mark.skipif(
    not jack_running(), reason="no JACK server is running (start one: jackd --no-realtime -d dummy)"
)


def receive(midi_in, count: int, timeout_s: float = 5.0) -> list[list[int]]:
    """Poll a rtmidi input until ``count`` messages came or the time is up (sleeping: a busy
    loop would starve jackd on a small machine)."""
    got: list[list[int]] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < count and time.monotonic() < deadline:
        msg = midi_in.get_message()
        if msg is None:
            time.sleep(0.02)
            continue
        got.append(msg[0])
    return got


def play_three_notes(view: MidiView) -> None:
    for ev in MusicalClock(240).schedule(phrase("C4 E4 G4"), 0.0):
        view.play(ev)
        view.tick(ev.t)
    view.tick(10.0)


@pytest.mark.jack
@needs_jack
def test_a_virtual_jack_port_is_heard_by_a_jack_midi_input():
    import rtmidi

    name = f"kuatro-test-{os.getpid()}"
    view = MidiView(options={"port": name, "backend": "mido.backends.rtmidi/UNIX_JACK"})
    view.open()
    midi_in = rtmidi.MidiIn(rtmidi.API_UNIX_JACK, name=f"{name}-listener")
    try:
        assert "virtual" in view.port_description
        ports = [p for p in midi_in.get_ports() if name in p and "listener" not in p]
        assert ports, f"the virtual port is not visible in JACK: {midi_in.get_ports()}"
        midi_in.open_port(midi_in.get_ports().index(ports[0]))
        time.sleep(0.3)  # a few JACK periods for the connection to take
        play_three_notes(view)
        view.close()
        got = receive(midi_in, 6 + 16)
    finally:
        view.close()
        midi_in.close_port()
        midi_in.delete()
    note_ons = [m[1] for m in got if m[0] & 0xF0 == 0x90 and m[2] > 0]
    note_offs = [m[1] for m in got if m[0] & 0xF0 == 0x80 or (m[0] & 0xF0 == 0x90 and m[2] == 0)]
    assert note_ons == [60, 64, 67]
    assert sorted(note_offs) == [60, 64, 67]
    assert [m[1] for m in got if m[0] & 0xF0 == 0xB0] == [123] * 16


@pytest.mark.jack
@needs_jack
def test_an_existing_jack_port_is_opened_by_name():
    import rtmidi

    name = f"kuatro-sink-{os.getpid()}"
    sink = rtmidi.MidiIn(rtmidi.API_UNIX_JACK, name=name)
    sink.open_virtual_port("in")
    try:
        time.sleep(0.2)
        view = MidiView(options={"port": name, "backend": "mido.backends.rtmidi/UNIX_JACK"})
        view.open()
        assert "virtual" not in view.port_description and name in view.port_description
        time.sleep(0.3)
        play_three_notes(view)
        view.close()
        got = receive(sink, 6)
    finally:
        sink.close_port()
        sink.delete()
    assert [m[1] for m in got if m[0] & 0xF0 == 0x90 and m[2] > 0] == [60, 64, 67]


@pytest.mark.jack
@needs_jack
def test_by_default_the_view_makes_a_virtual_port_named_kuatro(monkeypatch):
    monkeypatch.delenv("MIDO_BACKEND", raising=False)
    view = MidiView()
    view.open()
    try:
        assert view.file is None
        assert "'Kuatro'" in view.port_description and "virtual" in view.port_description
    finally:
        view.close()


def test_a_release_sends_the_note_off_then_and_the_file_holds_the_note_as_it_sounded(tmp_path):
    from kuatro.sound import release_of

    port = RecordingPort()
    path = tmp_path / "held.mid"
    view = MidiView(options={"file": str(path)}, output=port)
    view.open()
    held = NoteEvent(1.0, 50, 90, 600.0, channel=1)  # a held note: its duration is only its bound
    view.play(held)
    view.tick(2.0)
    assert [k for k in kinds(port) if k[0].startswith("note")] == [("note_on", 1, 50)]
    view.play(release_of(held, 3.5))  # let go
    assert [k for k in kinds(port) if k[0].startswith("note")] == [("note_on", 1, 50), ("note_off", 1, 50)]
    view.play(release_of(held, 4.0))  # a second release of a key no longer sounding changes nothing
    view.tick(700.0)
    view.close()
    assert_no_stuck_notes(port.sent)
    mid = mido.MidiFile(path)
    t, on, lengths = 0.0, {}, []
    for msg in mido.merge_tracks(mid.tracks):
        t += mido.tick2second(msg.time, mid.ticks_per_beat, 500_000)  # 120 bpm, the file's default
        if msg.type == "note_on" and msg.velocity > 0:
            on[msg.note] = t
        elif msg.type in ("note_on", "note_off") and msg.note in on:
            lengths.append(t - on.pop(msg.note))
    assert lengths == [pytest.approx(2.5, abs=1e-3)]
