"""*Liminal Space* performed by the simulated dancer, as the issue asks:
``kuatro perform liminal --fast --seed 1 --midi-file out.mid --events ev.jsonl``."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import mido
import pytest

from kuatro.cli import main
from kuatro.music import phrase
from kuatro.piece.loader import load_piece
from kuatro.pieces._sarabande import BARS, PHRASES

SECTIONS = ["I. Threshold", "II. Memory", "III. Mirror", "IV. Chance", "V. Return"]
MOVERS = {"left-hand-rises", "head-turns", "right-foot-kicks"}


def run(tmp: Path, seed: int, *extra: str) -> tuple[list[dict], bytes]:
    ev, mid = tmp / f"ev{seed}.jsonl", tmp / f"out{seed}.mid"
    assert (
        main(
            [
                "--no-entry-points",
                "perform",
                "liminal",
                "--fast",
                "--seed",
                str(seed),
                "--midi-file",
                str(mid),
                "--events",
                str(ev),
                *extra,
            ]
        )
        == 0
    )
    return [json.loads(line) for line in ev.read_text().splitlines()], mid.read_bytes()


pytestmark = pytest.mark.slow  # one whole performance of the piece (a few seconds under --fast)


@pytest.fixture(scope="module")
def performance(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict], Path]:
    tmp = tmp_path_factory.mktemp("liminal")
    events, _ = run(tmp, 1)
    return events, tmp / "out1.mid"


def sarabande_pitches() -> set[int]:
    """Every pitch of the Sarabande, from the transcription (which tests/music/test_sarabande.py
    checks note for note against the reference MIDI file, where ../shared has it)."""
    return {n.pitch for text in BARS.values() for n in phrase(text).notes}


def test_all_five_sections_in_order_driven_by_the_dancer(performance):
    events, _ = performance
    assert [e["section"] for e in events if e["event"] == "section"] == SECTIONS
    transitions = [e["gesture"] for e in events if e["event"] == "transition"]
    assert transitions == [
        "both-arms-raised",
        "walks-to-the-threshold",
        "sinks-low",
        "returns-to-the-centre",
        "stillness",
    ]
    assert events[-1]["event"] == "end" and events[-1]["reason"] == "piece"
    # "passes through all five sections in a few minutes"
    assert events[-1]["t"] < 240


def test_the_events_are_in_time_order(performance):
    events, _ = performance
    times = [e["t"] for e in events]
    assert times == sorted(times)
    # "control": the mappings' changes (issue 22: the events file carries them too)
    # (and the people: issue 19, each dancer's "enter")
    people = {"enter", "leave", "return"}
    assert {e["event"] for e in events} - people == {
        "start",
        "section",
        "trigger",
        "transition",
        "note",
        "control",
        "end",
    }
    assert "enter" in {e["event"] for e in events}


def test_triggers_from_the_left_hand_the_head_and_the_right_foot_in_every_section(performance):
    events, _ = performance
    by_section = Counter((e["section"], e["gesture"]) for e in events if e["event"] == "trigger")
    for section in SECTIONS:
        assert {g for (s, g) in by_section if s == section} >= MOVERS, section
    # A different set of phrases in each section.
    phrases = {
        s: {e["phrase"] for e in events if e["event"] == "trigger" and e["section"] == s and e["gesture"] in MOVERS}
        for s in SECTIONS
    }
    for a in SECTIONS:
        for b in SECTIONS:
            if a < b:
                assert phrases[a] != phrases[b]


def test_the_midi_file_holds_the_notes_with_pitches_from_the_sarabande(performance):
    events, mid = performance
    notes = [m for m in mido.MidiFile(mid) if m.type == "note_on" and m.velocity > 0]
    # Every note of the events is in the file (a unison on one key and start is one note).
    keys = {(e["t"], e["channel"], e["pitch"]) for e in events if e["event"] == "note"}
    assert len(notes) == len(keys) > 100
    # The first section plays the Sarabande as written: its opening chord G2 D3 B3 first.
    first = [e for e in events if e["event"] == "note"][:3]
    assert sorted(e["pitch"] for e in first) == sorted(PHRASES["opening-chord"].pitches)
    written = [e["pitch"] for e in events if e["event"] == "note" and e["source"].startswith(("I.", "II."))]
    assert set(written) <= sarabande_pitches()
    # The arc: the Sarabande's own pitches dominate the whole performance.
    every = [m.note for m in notes]
    assert sum(p in sarabande_pitches() for p in every) / len(every) > 0.7
    assert 36 <= min(every) and max(every) <= 81  # a cello's range, C2 to A5
    programs = [m for m in mido.MidiFile(mid) if m.type == "program_change"]
    assert programs and all(p.program == 42 for p in programs)  # cello


def test_notes_carry_the_place_and_the_dynamics_of_the_gesture(performance):
    events, _ = performance
    triggers = [e for e in events if e["event"] == "trigger" and e["gesture"] in MOVERS]
    heights = {g: [e["position"][1] for e in triggers if e["gesture"] == g] for g in MOVERS}
    assert min(heights["left-hand-rises"]) > 1.6  # above the head, in stage coordinates
    assert 1.3 < min(heights["head-turns"]) and max(heights["head-turns"]) < 2.0
    assert max(heights["right-foot-kicks"]) > 0.3
    assert len({round(e["dynamics"], 2) for e in triggers}) > 3


@pytest.mark.slow
def test_the_same_seed_gives_the_same_bytes_and_another_seed_another_performance(tmp_path):
    runs = {}
    for label, seed in (("a", 5), ("b", 5), ("c", 6)):
        (tmp_path / label).mkdir()
        runs[label] = run(tmp_path / label, seed, "--duration", "25")  # section I: chords, an answer, a kick
    assert runs["a"] == runs["b"]  # the same events and byte-identical MIDI
    assert runs["a"][0] != runs["c"][0] and runs["a"][1] != runs["c"][1]


def test_the_score_reads_as_documented():
    piece = load_piece(str(Path(__file__).resolve().parents[2] / "pieces" / "liminal.py"))
    assert piece.title == "Liminal Space" and [s.name for s in piece.sections] == SECTIONS
    assert piece.beats_per_bar == 3 and piece.program == 42
    for s in piece.sections:
        assert {c.gesture.name for c in s.cues} == MOVERS
        assert s.until is not None and s.until.gesture is not None and s.until.timeout_s is not None
