"""*Duet*, for two dancers, performed by the simulated dancers as the issue asks:
``kuatro perform duet --fast --seed 1``. The MIDI file's CC 74 follows the distance between
the dancers, its pitch bend the second dancer's right hand, against the simulator's ground
truth; a DAW finds the piece's tempi, metre and section markers in it."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import mido
import numpy as np
import pytest

from kuatro.cli import main
from kuatro.commands.perform import begun_sections, simulated_scene
from kuatro.piece.loader import load_piece
from kuatro.skeleton import JOINT_INDEX, TRUNK

SECTIONS = ["I. Meeting", "II. Apart", "III. Reach", "IV. Close"]
pytestmark = pytest.mark.slow  # one whole performance (a few seconds under --fast)


@pytest.fixture(scope="module")
def duet(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict], mido.MidiFile]:
    tmp = tmp_path_factory.mktemp("duet")
    ev, mid = tmp / "ev.jsonl", tmp / "duet.mid"
    assert (
        main(
            [
                "--no-entry-points",
                "perform",
                "duet",
                "--fast",
                "--seed",
                "1",
                "--midi-file",
                str(mid),
                "--events",
                str(ev),
            ]
        )
        == 0
    )
    return [json.loads(line) for line in ev.read_text().splitlines()], mido.MidiFile(mid)


def timed(mid: mido.MidiFile) -> list[tuple[float, mido.Message]]:
    """Every message with its time in seconds, through the file's own tempo map (as a DAW)."""
    t, out = 0.0, []
    for msg in mid:
        t += msg.time
        out.append((t, msg))
    return out


def performed_scene(piece, seed: int, events: list[dict]):
    """The simulated scene as the performance ``events`` drove it: each section's moves from
    when it really began (under ``--fast`` scene time is performance time)."""
    scene = simulated_scene(piece, seed, begun=begun_sections(piece, None))
    for e in events:
        if e["event"] == "section":
            scene.begin_section(e["section"], e["t"])
    return scene


def truth_at(times: np.ndarray, events: list[dict]) -> np.ndarray:
    """The simulated dancers' joints ``(len(times), 2, 25, 3)`` in the world (stage) frame."""
    piece = load_piece(Path(__file__).resolve().parents[2] / "pieces" / "duet.py")
    return performed_scene(piece, 1, events).truth_many(times)


def test_every_section_plays_driven_by_the_two_dancers(duet):
    events, _ = duet
    assert [e["section"] for e in events if e["event"] == "section"] == SECTIONS
    assert [e["gesture"] for e in events if e["event"] == "transition"] == [
        "dancers-apart",
        "reaches-up",
        "dancers-together",
        "body-still",
    ]
    assert events[-1]["reason"] == "piece"
    # Each dancer is the person her part says: dancer 0 travels and raises her left hand,
    # dancer 1 (person 1) reaches up to end section II.
    persons = {e["gesture"]: e["person"] for e in events if e["event"] == "trigger"}
    assert persons["hand-rises"] == 0 and persons["kicks"] == 0


def test_the_cc_follows_the_distance_between_the_dancers(duet):
    events, mid = duet
    cc = [(t, m.value) for t, m in timed(mid) if m.type == "control_change" and m.control == 74]
    assert len(cc) > 50
    t = np.array([c[0] for c in cc])
    value = np.array([c[1] for c in cc], dtype=float)
    joints = truth_at(t, events)
    centres = joints[:, :, TRUNK].mean(axis=2)
    d = np.hypot(centres[:, 0, 0] - centres[:, 1, 0], centres[:, 0, 2] - centres[:, 1, 2])
    expected = np.clip((d - 0.5) / 2.5, 0, 1) * 127
    r = np.corrcoef(value, expected)[0, 1]
    print(f"CC 74 vs true distance: r = {r:.4f} over {len(cc)} changes")
    assert r > 0.95
    assert np.median(np.abs(value - expected)) < 6  # within a few steps of 127
    # Bounded rate: never two changes within 1/30 s.
    assert np.diff(t).min() >= 1 / 30 - 1e-3


def test_the_pitch_bend_follows_the_second_dancers_hand(duet):
    events, mid = duet
    bends = [(t, m.pitch) for t, m in timed(mid) if m.type == "pitchwheel"]
    assert len(bends) > 50 and {m.channel for _, m in timed(mid) if m.type == "pitchwheel"} == {1}
    t = np.array([b[0] for b in bends])
    value = np.array([b[1] for b in bends], dtype=float)
    hand = truth_at(t, events)[:, 1, JOINT_INDEX["HandRight"], 1]
    expected = -8192 + np.clip((hand - 0.9) / 1.2, 0, 1) * 16383
    r = np.corrcoef(value, expected)[0, 1]
    print(f"pitch bend vs dancer 1's true right-hand height: r = {r:.4f} over {len(bends)} changes")
    assert r > 0.95
    # Active only in the sections that map it (II and III).
    markers = {m.text: t for t, m in timed(mid) if m.type == "marker"}
    assert markers["II. Apart"] - 0.05 <= t.min() and t.max() <= markers["IV. Close"] + 0.05


def test_a_daw_reads_the_tempi_metre_markers_and_programs(duet):
    _, mid = duet
    msgs = timed(mid)
    assert [m.text for _, m in msgs if m.type == "marker"] == SECTIONS
    tempi = [round(mido.tempo2bpm(m.tempo)) for _, m in msgs if m.type == "set_tempo"]
    assert tempi == [72, 60, 72]  # the piece's 72, section III's 60, and back
    sig = [(m.numerator, m.denominator) for _, m in msgs if m.type == "time_signature"]
    assert sig == [(3, 4)]
    programs = [(m.channel, m.program) for _, m in msgs if m.type == "program_change"]
    assert programs == [(0, 48), (1, 73)]  # the piece's own, and never a default before them
    # Section III's tempo starts where its marker is.
    t3 = next(t for t, m in msgs if m.type == "marker" and m.text == "III. Reach")
    assert any(abs(t - t3) < 1e-6 for t, m in msgs if m.type == "set_tempo" and round(mido.tempo2bpm(m.tempo)) == 60)


@pytest.mark.skipif(shutil.which("midicsv") is None, reason="midicsv (Debian package midicsv) is not installed")
def test_a_second_reader_midicsv_reads_the_same_file(duet, tmp_path):
    """John Walker's midicsv, an independent SMF parser, finds the tempo map, the metre, the
    markers, the programs before any note, and every CC and pitch-bend change."""
    _, mid = duet
    path = tmp_path / "duet.mid"
    mid.save(path)
    rows = [
        [c.strip().strip('"') for c in line.split(",")]
        for line in subprocess.run(
            ["midicsv", str(path)], check=True, capture_output=True, text=True
        ).stdout.splitlines()
    ]
    kind = [r[2] for r in rows]
    assert [r[3] for r in rows if r[2] == "Marker_t"] == SECTIONS
    assert [round(60_000_000 / int(r[3])) for r in rows if r[2] == "Tempo"] == [72, 60, 72]
    assert [(r[3], r[4]) for r in rows if r[2] == "Time_signature"] == [("3", "2")]  # 3 / 2**2
    assert kind.index("Program_c") < kind.index("Note_on_c")
    assert [(r[3], r[4]) for r in rows if r[2] == "Program_c"] == [("0", "48"), ("1", "73")]
    assert kind.count("Control_c") == sum(m.type == "control_change" for m in mid.tracks[0])
    assert kind.count("Pitch_bend_c") == sum(m.type == "pitchwheel" for m in mid.tracks[0]) > 50


@pytest.mark.parametrize("seed", range(20))
def test_each_part_is_her_person_with_the_seeds_that_swapped_them(tmp_path, seed):
    # Issue 19: with seeds 2 and 3 part 1 became person(0) and the last section never came;
    # every seed from 0 to 19 casts both parts and plays every section.
    ev = tmp_path / "ev.jsonl"
    args = ["--no-entry-points", "perform", "duet", "--fast", "--seed", str(seed), "--events", str(ev)]
    assert main([*args, "--midi-file", str(tmp_path / "duet.mid")]) == 0
    events = [json.loads(line) for line in ev.read_text().splitlines()]
    assert [e["section"] for e in events if e["event"] == "section"] == SECTIONS
    entered = [e for e in events if e["event"] == "enter"]
    assert sorted(e["person"] for e in entered) == [0, 1]
    piece = load_piece(Path(__file__).resolve().parents[2] / "pieces" / "duet.py")
    scene = performed_scene(piece, seed, events)
    for e in entered:  # where each person entered is where her part's dancer was
        truth = scene.truth(e["t"])[:, JOINT_INDEX["SpineBase"], :]
        nearest = int(np.argmin(np.hypot(truth[:, 0] - e["x"], truth[:, 2] - e["z"])))
        assert nearest == e["person"]
