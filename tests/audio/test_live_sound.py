"""Live sound end to end: stereo through FluidSynth's file driver (no JACK needed), one JACK port
per speaker under a running JACK server (marker ``jack``: .ci/services.sh starts ``jackd
--no-realtime -d dummy -r 48000 -p 256``), and the one line when there is nothing to play with."""

from __future__ import annotations

import json
import subprocess
import sys
import wave
from pathlib import Path

import numpy as np
import pytest

from kuatro.cli import main
from kuatro.plugins.views.midi import jack_running, stamped
from kuatro.spatial import dbap_gains, load_layout

HERE = Path(__file__).parent
ROOT = HERE.parents[1]
ONSET_PIECE = HERE / "onset_piece.py"
MINIMAL = ROOT / "examples" / "minimal_piece.py"


def _fluidsynth() -> str | None:
    """Why live sound cannot be tested here, or None."""
    from kuatro.errors import KuatroError
    from kuatro.music.render import find_soundfont

    try:
        from kuatro.audio.fluid import library

        library()
        find_soundfont()
    except KuatroError as e:
        return str(e)
    return None


def _jack_client() -> str | None:
    try:
        import jack  # noqa: F401
    except (ImportError, OSError) as e:
        return f"no JACK-Client ({e}): pip install '.[sound]'"
    return None


NO_SOUND = _fluidsynth()
needs_sound = pytest.mark.skipif(NO_SOUND is not None, reason=f"no live sound here: {NO_SOUND}")
needs_jack = pytest.mark.skipif(
    not jack_running() or _jack_client() is not None,
    reason=_jack_client() or "no JACK server is running (start one: jackd --no-realtime -d dummy -r 48000 -p 256)",
)


def _read_wav(path: Path) -> tuple[np.ndarray, int]:
    with wave.open(str(path), "rb") as w:
        data = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.float32) / 32768.0
        return data.reshape(-1, w.getnchannels()).T, w.getframerate()


def _events(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


# -- stereo, FluidSynth's file driver ---------------------------------------------------------


@needs_sound
def test_stereo_sound_plays_the_notes_of_the_events_file_at_their_times(tmp_path):
    from kuatro.audio.record import onsets

    wav, events = tmp_path / "live.wav", tmp_path / "events.jsonl"
    argv = [
        "--no-entry-points",
        "perform",
        str(ONSET_PIECE),
        "--duration",
        "7.5",
        "--events",
        str(events),
        "--midi-file",
        str(tmp_path / "live.mid"),
        "--view",
        f"sound:driver=file,file={wav}",
    ]
    assert main(argv) == 0
    notes = np.array([e["t"] for e in _events(events) if e["event"] == "note"])
    assert len(notes) == 14  # the line, twice
    audio, rate = _read_wav(wav)
    heard = onsets(audio.mean(axis=0), rate)
    assert len(heard) == len(notes), (heard, notes)
    # The file starts when the driver does (the view opens as the performance begins): one
    # constant offset between the file's time and performance time, then every note at its time.
    offset = np.median(heard - notes)
    print(f"\nonsets − note times − {offset:.4f} s (ms):", np.round((heard - notes - offset) * 1000, 1))
    np.testing.assert_allclose(heard - offset, notes, atol=0.030)


def test_without_the_fluidsynth_library_one_line_says_what_to_install_and_the_midi_goes_on(
    tmp_path, monkeypatch, caplog
):
    import kuatro.audio.fluid as fluid

    monkeypatch.setitem(sys.modules, "fluidsynth", None)  # `import fluidsynth` fails, as without the extra
    monkeypatch.setattr(fluid, "_LIB", None)
    mid = tmp_path / "perf.mid"
    with caplog.at_level("WARNING"):
        assert main(["--no-entry-points", "perform", str(MINIMAL), "--duration", "2.5", "--midi-file", str(mid)]) == 0
    lines = [r.getMessage() for r in caplog.records if "no live sound" in r.getMessage()]
    assert len(lines) == 1 and "\n" not in lines[0]
    assert "pip install '.[sound]'" in lines[0] and "libfluidsynth3" in lines[0] and "--fast --audio" in lines[0]
    assert mid.is_file() and mid.stat().st_size > 0


@needs_sound
def test_a_missing_soundfont_is_one_line_and_the_midi_goes_on(tmp_path, caplog):
    mid = tmp_path / "perf.mid"
    with caplog.at_level("WARNING"):
        argv = [
            "--no-entry-points",
            "perform",
            str(MINIMAL),
            "--duration",
            "2.5",
            "--midi-file",
            str(mid),
            "--soundfont",
            str(tmp_path / "nope.sf2"),
        ]
        assert main(argv) == 0
    lines = [r.getMessage() for r in caplog.records if "no live sound" in r.getMessage()]
    assert len(lines) == 1 and "nope.sf2" in lines[0] and "no such soundfont file" in lines[0]
    assert mid.is_file()


def test_sound_named_under_fast_is_one_line_and_exit_2(capsys):
    assert main(["--no-entry-points", "perform", str(MINIMAL), "--fast", "--sound", "jack"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--sound jack plays in real time" in err[0] and "--fast --audio" in err[0]


def test_speakers_of_pulseaudio_is_one_line_and_exit_2(capsys):
    assert main(["--no-entry-points", "perform", str(MINIMAL), "--sound", "pulseaudio", "--speakers", "quad"]) == 2
    assert "needs --sound jack" in capsys.readouterr().err


def test_every_run_gets_a_new_file_name(tmp_path):
    first = stamped(tmp_path, "liminal-space", now=1_800_000_000.0)
    first.write_bytes(b"MThd")
    second = stamped(tmp_path, "liminal-space", now=1_800_000_000.0)  # the same second
    assert first.name.startswith("liminal-space-") and first.suffix == ".mid"
    assert second != first and second.name == first.stem + "-2.mid"


# -- speakers, JACK ---------------------------------------------------------------------------


@pytest.mark.jack
@pytest.mark.slow
@needs_jack
@needs_sound
def test_live_speakers_follow_the_gestures_and_agree_with_the_offline_render(tmp_path, record_property):
    from kuatro.audio.record import JackRecorder, energy_shares

    layout = load_layout("ring8")
    events, seconds = tmp_path / "events.jsonl", 20
    ports = [f"kuatro:out_{i + 1}" for i in range(len(layout))]
    with JackRecorder(ports, seconds=seconds + 30) as rec:
        cmd = [
            sys.executable,
            "-m",
            "kuatro",
            "--no-entry-points",
            "perform",
            "liminal",
            "--sound",
            "jack",
            "--speakers",
            "ring8",
            "--duration",
            str(seconds),
            "--seed",
            "0",
            "--events",
            str(events),
            "--midi-file",
            str(tmp_path / "live.mid"),
        ]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert rec.wait_joined(60), "kuatro:out_1..8 never appeared"
            out, err = proc.communicate(timeout=seconds + 60)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0, err
        live = rec.audio.copy()
    sound_line = next(line for line in out.splitlines() if line.startswith("Sound:"))
    xruns = int(sound_line.split(" xruns")[0].rsplit(" ", 1)[1])
    record_property("xruns", xruns)
    print(f"\n{sound_line}\nrecorder xruns: {rec.xruns}")
    assert np.abs(live).max() > 0.01, "no sound at the ports"
    live_shares = energy_shares(live)

    # Where the gestures happened: each trigger's notes through the gains of its place.
    triggers = [e for e in _events(events) if e["event"] == "trigger" and e.get("position")]
    assert triggers
    places = np.array([e["position"] for e in triggers], dtype=np.float64)
    weights = np.array([e.get("notes", 1) for e in triggers], dtype=np.float64)
    predicted = (weights[:, None] * dbap_gains(places, layout.positions) ** 2).sum(axis=0)
    predicted /= predicted.sum()
    assert np.corrcoef(predicted, live_shares)[0, 1] > 0.8, (predicted.round(3), live_shares.round(3))

    # The offline render of the same seed: the same share of energy per speaker, within 5 points.
    offline_wav = tmp_path / "offline.wav"
    argv = [
        "--no-entry-points",
        "perform",
        "liminal",
        "--fast",
        "--duration",
        str(seconds),
        "--seed",
        "0",
        "--audio",
        str(offline_wav),
        "--speakers",
        "ring8",
    ]
    assert main(argv) == 0
    offline, _ = _read_wav(offline_wav)
    offline_shares = energy_shares(offline)
    print("live    ", " ".join(f"{s:5.1%}" for s in live_shares))
    print("offline ", " ".join(f"{s:5.1%}" for s in offline_shares))
    record_property("live_shares", live_shares.round(4).tolist())
    record_property("offline_shares", offline_shares.round(4).tolist())
    assert np.abs(live_shares - offline_shares).max() <= 0.05
