"""``kuatro perform`` for rehearsal (issue 12): a sensor without a calibration is refused
unless it carries its own or ``--calibration none`` says camera space is meant;
``--from-section``; the end in words and where the MIDI file went."""

from __future__ import annotations

import io
import re
from pathlib import Path

from bodies import small_take
from kuatro.cli import main

ROOT = Path(__file__).resolve().parents[2]
MINIMAL = ROOT / "examples" / "minimal_piece.py"


def test_a_sensor_without_calibration_is_an_error_unless_camera_space_is_meant(tmp_path, capsys):
    take = small_take(tmp_path / "t.take.jsonl")
    args = [
        "--no-entry-points",
        "perform",
        str(MINIMAL),
        "--fast",
        "--sensor",
        f"replay:{take}",
        "--midi-file",
        str(tmp_path / "a.mid"),
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "no calibration" in err and "--calibration none" in err and len(err.strip().splitlines()) == 1
    assert main([*args, "--calibration", "none"]) == 0


def test_the_simulated_sensor_carries_its_own_calibration(tmp_path):
    assert (
        main(
            [
                "--no-entry-points",
                "perform",
                str(MINIMAL),
                "--fast",
                "--sensor",
                "simulated:sensors=2,index=0",
                "--sensor",
                "simulated:sensors=2,index=1",
                "--duration",
                "2",
                "--midi-file",
                str(tmp_path / "a.mid"),
            ]
        )
        == 0
    )


def test_the_end_is_said_in_words_and_the_midi_file_named(tmp_path, capsys):
    mid = tmp_path / "d.mid"
    assert (
        main(
            [
                "--no-entry-points",
                "perform",
                "duet",
                "--fast",
                "--seed",
                "1",
                "--from-section",
                "IV. Close",
                "--midi-file",
                str(mid),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "played 'IV. Close' from 0.0 s (planned 0.0 s), ended on 'body-still'" in out
    assert "never played: 'I. Meeting', 'II. Apart', 'III. Reach'" in out
    assert f"MIDI file: {mid}" in out


def test_without_a_port_or_file_the_midi_goes_to_the_data_directory_named_after_the_piece(
    tmp_path, monkeypatch, capsys
):
    import kuatro.plugins.views.midi as midi_view
    from kuatro.errors import KuatroError

    def no_backend(name=None):
        raise KuatroError("no MIDI system works here")

    monkeypatch.setattr(midi_view, "midi_backend", no_backend)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    monkeypatch.chdir(tmp_path)
    assert main(["--no-entry-points", "perform", str(MINIMAL), "--fast", "--duration", "3"]) == 0
    # A new name per run (SPEC §11): minimal-YYYYmmdd-HHMMSS.mid; the last line says where it went.
    (expected,) = (tmp_path / "data" / "kuatro" / "performances").glob("minimal-*.mid")
    assert re.fullmatch(r"minimal-\d{8}-\d{6}(-\d+)?\.mid", expected.name)
    assert expected.is_file() and capsys.readouterr().out.strip().splitlines()[-1] == f"MIDI file: {expected}"
    assert main(["--no-entry-points", "perform", str(MINIMAL), "--fast", "--duration", "3"]) == 0
    assert len(list(expected.parent.glob("minimal-*.mid"))) == 2  # the second run wrote beside the first
    assert not list(tmp_path.glob("*.mid"))  # never silently into the working directory


def test_from_section_with_an_unknown_name_is_one_line(capsys):
    # "IV" now names "IV. Close" (issue 22): a section the duet does not have is refused
    assert main(["--no-entry-points", "perform", "duet", "--fast", "--from-section", "VI"]) == 2
    assert "--from-section 'VI': no such section" in capsys.readouterr().err


def test_from_section_takes_the_numeral_or_the_number():
    from kuatro.piece.loader import load_piece
    from kuatro.registry import load_plugins

    piece = load_piece("duet", load_plugins(entry_points=False))
    assert (
        piece.find_section("IV").name
        == piece.find_section("4").name
        == piece.find_section("IV. Close").name
        == "IV. Close"
    )
    assert piece.find_section("ii").name == "II. Apart"


def test_from_section_of_a_piece_timed_from_its_start_finds_where_the_dancers_are(tmp_path, capsys):
    """Liminal's choreography is timed from the piece's start, so its plan cannot say when V
    begins (its timeouts put it at 240 s of a 160 s dance, and V used to play nothing): a muted
    rehearsal from the start finds it, and V plays as it does in the whole piece."""
    argv = ["--no-entry-points", "perform", "liminal", "--fast", "--sound", "off", "--from-section", "V"]
    assert main([*argv, "--midi-file", str(tmp_path / "v.mid")]) == 0
    out = capsys.readouterr().out
    assert "because the last section ended" in out
    assert re.search(r"played 'V\. Return' from 0\.0 s, ended on 'stillness' after 3\d\.\d s", out), out


def test_the_rehearsal_for_a_section_fuses_with_the_shows_settings(tmp_path, monkeypatch):
    """The muted rehearsal that finds where section V begins builds its core with the
    installation file's settings, as the show's: a dancer back within ``reenter_s`` is herself
    in both, or the rehearsal's gestures could miss a section the show's would reach."""
    from kuatro.fusion import core as fusion_core

    built: list[dict] = []
    init = fusion_core.FusionCore.__init__

    def noted(self, *args, **kwargs):  # the real constructor, its settings noted
        built.append(kwargs)
        init(self, *args, **kwargs)

    monkeypatch.setattr(fusion_core.FusionCore, "__init__", noted)
    config = tmp_path / "room.yaml"
    config.write_text("reenter_s: 3\none_instant: false\n")
    argv = ["--no-entry-points", "perform", "liminal", "--fast", "--sound", "off", "--from-section", "V"]
    assert main([*argv, "--config", str(config), "--duration", "1", "--midi-file", str(tmp_path / "v.mid")]) == 0
    assert len(built) == 2  # the rehearsal's core, then the show's
    for kwargs in built:
        assert kwargs["reenter_s"] == 3.0 and kwargs["instant"] is None


def test_the_live_display_shows_the_stage_near_misses_and_keys(tmp_path):
    from rich.console import Console

    from kuatro.clock import VirtualClock
    from kuatro.piece.display import LiveDisplay
    from kuatro.piece.keys import ScriptedKeys
    from kuatro.piece.loader import load_piece
    from kuatro.piece.performance import Performance

    from ..piece.conftest import body, frame

    perf = Performance(load_piece(str(MINIMAL)), keys=ScriptedKeys({}))
    frames = [frame(k / 30, {3: body(HandLeft=(-0.3, 1.6, 2.0))}) for k in range(1, 20)]
    perf.run(frames, VirtualClock(0.0))
    out = io.StringIO()
    Console(file=out, width=100).print(LiveDisplay(perf, debug=True))
    text = out.getvalue()
    assert "from above" in text and "from the front" in text
    assert "how close each gesture is" in text and "left-hand-rises" in text and "%" in text
    assert "1–9 fire that cue by hand" in text
