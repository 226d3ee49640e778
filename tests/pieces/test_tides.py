"""examples/tides_piece.py, the composer's language of issue 22 in one piece: a drone held as long as
the arms stay up, a Euclidean ostinato in D dorian through a section (faded out by a gesture),
and a cadence on every third kick."""

from __future__ import annotations

from pathlib import Path

import mido
import pytest

from kuatro.cli import main
from kuatro.music.scales import scale
from kuatro.piece.events import read_events

TIDES = Path(__file__).resolve().parents[2] / "examples" / "tides_piece.py"


@pytest.fixture(scope="module")
def performance(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict], Path]:
    out = tmp_path_factory.mktemp("tides")
    events, mid = out / "tides.jsonl", out / "tides.mid"
    assert (
        main(["--no-entry-points", "perform", str(TIDES), "--fast", "--events", str(events), "--midi-file", str(mid)])
        == 0
    )
    return read_events(events), mid


def test_it_is_under_a_hundred_lines() -> None:
    assert len(TIDES.read_text().splitlines()) < 100


def test_the_drone_lasts_as_long_as_the_arms_are_up(performance) -> None:
    events, mid = performance
    held = [e for e in events if e["event"] == "note" and e.get("held")]
    # The drone's releases (the ostinato faded out in II may end a note of its own with one).
    releases = [e for e in events if e["event"] == "release" and e["source"].endswith("/drone")]
    assert len(held) == len(releases) == 4  # two notes, held twice
    lengths = sorted(r["t"] - n["t"] for n, r in zip(held, releases))
    # raise_hand("both", hold=3.0) and (hold=4.0): the hands are above the head a little less
    assert 2.0 < lengths[0] < 3.5 and 3.0 < lengths[-1] < 4.5
    tempo = next(m.tempo for m in mido.MidiFile(mid) if m.type == "set_tempo")
    on: dict[int, float] = {}
    file_lengths = []
    t = 0.0
    for msg in mido.merge_tracks(mido.MidiFile(mid).tracks):
        t += mido.tick2second(msg.time, mido.MidiFile(mid).ticks_per_beat, tempo)
        if msg.type == "note_on" and msg.velocity > 0 and msg.channel == 1:
            on[msg.note] = t
        elif msg.type in ("note_on", "note_off") and msg.channel == 1 and msg.note in on:
            file_lengths.append(t - on.pop(msg.note))
    assert sorted(round(x, 2) for x in file_lengths) == sorted(
        round(x, 2) for x in [lengths[0]] * 2 + [lengths[-1]] * 2
    )


def test_the_ostinato_stays_in_d_dorian_and_fades(performance) -> None:
    events, _ = performance
    ostinato = [e for e in events if e["event"] == "note" and e["source"].endswith("/ostinato")]
    d_dorian = scale("D", "dorian")
    assert len(ostinato) > 10 and all(e["pitch"] % 12 in d_dorian.pitch_classes for e in ostinato)
    (fade,) = [e for e in events if e["event"] == "action"]
    assert fade["action"] == "fade ostinato 4 s"
    after = [e["velocity"] for e in ostinato if e["t"] > fade["t"]]
    assert after and after == sorted(after, reverse=True) and all(e["t"] < fade["t"] + 4 for e in ostinato)


def test_every_third_kick_plays_the_cadence(performance) -> None:
    events, _ = performance
    kicks = [e for e in events if e["event"] == "trigger" and e["gesture"] == "kick"]
    assert [e["phrase"] for e in kicks] == ["swell", "cadence", "cadence"]  # kick 1 (nth), 3 and 6 (every 3)
