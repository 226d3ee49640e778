"""One count of notes: the log, the live status, the events file and the MIDI file agree, also
when two notes on one key sound at once (a unison is one note) and when the last notes ring on
after the last frame (issue 11)."""

from __future__ import annotations

import errno
import logging
from pathlib import Path

import mido
import pytest

from kuatro.clock import VirtualClock
from kuatro.piece.api import Piece, Section, above, phrase, play, when
from kuatro.piece.events import EventWriter, read_events
from kuatro.piece.performance import Performance
from kuatro.plugins.views.midi import MidiView

from .conftest import body, frame


def test_unisons_are_counted_once_everywhere(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    hand_up = above("HandLeft", "Head", name="left-hand-rises", refractory_s=0.5)
    piece = Piece(
        title="Unisons",
        tempo=120,
        program=42,
        # G3 struck twice at once (the second longer), then a tail that sounds after the frames end
        phrases={"double": phrase("G3+G3*2 B3 D4 G4 B4 D5")},
        sections=[Section("one", when(hand_up, play("double")))],
    )
    midi_path, events_path = tmp_path / "m.mid", tmp_path / "e.jsonl"
    writer = EventWriter(events_path)
    perf = Performance(
        piece, seed=0, views=[MidiView(options={"file": str(midi_path)})], listeners=[writer], strict=True
    )

    def frames():
        for k in range(1, 121):  # four seconds: the hand rises once, the phrase (3 s) is played whole
            up = 5 <= k < 12
            yield frame(
                100 + k / 30, {0: body(**({"HandLeft": (-0.3, 1.95, 2.0)} if up else {}))}, new=(0,) if k == 1 else ()
            )

    with caplog.at_level(logging.INFO):
        perf.run(frames(), VirtualClock(100.0))
    writer.close()

    file_notes = sum(m.type == "note_on" and m.velocity > 0 for m in mido.MidiFile(midi_path))
    events = read_events(events_path)
    event_notes = sum(e["event"] == "note" for e in events)
    (end,) = [e for e in events if e["event"] == "end"]
    assert perf.notes_merged == 1
    assert perf.notes_played == file_notes == event_notes == end["notes"] == perf.status.notes > 1
    assert "struck twice at once" in caplog.text and f"{file_notes} notes (1 more merged into unisons)" in caplog.text
    # the unison is as long as the longer of the two (a half note at 120 bpm: 1 s), in the file too
    track = mido.MidiFile(midi_path).tracks[0]
    t, on = 0, {}
    lengths = []
    for msg in track:
        t += msg.time
        if msg.type == "note_on" and msg.velocity > 0:
            on[msg.note] = t
        elif msg.type in ("note_off", "note_on") and msg.note in on:
            lengths.append((msg.note, t - on.pop(msg.note)))
    g3 = [ticks for note, ticks in lengths if note == 55]
    assert len(g3) == 1 and g3[0] == max(ticks for _, ticks in lengths)


def test_an_events_file_is_replaced_only_when_complete(tmp_path: Path) -> None:
    path = tmp_path / "e.jsonl"
    path.write_text('{"t": 0, "event": "start"}\n')
    writer = EventWriter(path)
    assert writer.replaces
    writer(0.0, "section", {"section": "one"})
    assert path.read_text() == '{"t": 0, "event": "start"}\n'  # the old file is whole meanwhile
    kept = writer.abort()  # a show that failed
    assert path.read_text() == '{"t": 0, "event": "start"}\n'
    assert kept is not None and read_events(kept) == [{"t": 0.0, "event": "section", "section": "one"}]
    writer = EventWriter(path)
    writer(0.0, "section", {"section": "two"})
    writer.close()
    assert read_events(path) == [{"t": 0.0, "event": "section", "section": "two"}]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["e.jsonl", kept.name])


class _FillsUp:
    """A file on a disk that fills up after ``room`` bytes (the stand-in for a full disk)."""

    def __init__(self, file, room: int) -> None:
        self._file, self._room = file, room

    def write(self, data: bytes) -> int:
        if len(data) > self._room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self._room -= len(data)
        return self._file.write(data)

    def __getattr__(self, name):
        return getattr(self._file, name)


def test_a_full_disk_under_events_logs_once_and_the_show_goes_on(tmp_path, monkeypatch, caplog):
    """Issue 18: ``--events`` on a disk that fills at about 12 s ended the performance with a
    traceback (exit 1). Now the performance plays to its end, one line says what happened, and
    the events written until then are kept."""
    from kuatro.cli import main
    from kuatro.piece import events as events_module

    class FullDisk(events_module.AtomicFile):
        def __init__(self, path) -> None:
            super().__init__(path)
            self.file = _FillsUp(self.file, room=300)

    monkeypatch.setattr(events_module, "AtomicFile", FullDisk)
    ev, mid = tmp_path / "ev.jsonl", tmp_path / "out.mid"
    piece = Path(__file__).resolve().parents[2] / "examples" / "minimal_piece.py"
    argv = ["--no-entry-points", "perform", str(piece), "--fast", "--seed", "2", "--duration", "8"]
    argv += ["--events", str(ev), "--midi-file", str(mid)]
    with caplog.at_level(logging.ERROR, logger="kuatro.piece.events"):
        assert main(argv) == 0
    failures = [r for r in caplog.records if "cannot write" in r.getMessage()]
    assert len(failures) == 1 and "the show goes on" in failures[0].getMessage()
    assert not ev.exists()  # never renamed over: the partial file holds what was written
    (kept,) = tmp_path.glob("ev.jsonl.*.partial")
    lines = read_events(kept)
    assert lines[0]["event"] == "start" and 0 < len(lines) < 8
    assert mid.exists() and mid.stat().st_size > 0  # the performance itself went on to its end
