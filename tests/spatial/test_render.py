"""The N-channel render: FluidSynth's notes spread over the speakers by their gains. The file
is read back with scipy (an independent WAV reader) and measured with numpy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import wavfile

from conftest import needs_fluidsynth
from kuatro.errors import KuatroError
from kuatro.music import render as render_module
from kuatro.sound import ControlEvent, NoteEvent
from kuatro.spatial import load_layout
from kuatro.spatial.render import SoundRecorder, render_speakers

QUAD = load_layout("quad")


def energies(path) -> np.ndarray:
    rate, data = wavfile.read(path)
    assert rate == 44100 and data.dtype == np.int16
    return (data.astype(np.float64) ** 2).sum(axis=0)


def test_a_note_at_a_place_sounds_by_the_dbap_gains_there(tmp_path):
    needs_fluidsynth()
    # One cello note at (−3, 1.5, 0), on the left wall: d = 3 m to FL and RL, √45 to FR and RR;
    # by hand, g = 0.645200 near and 0.289338 far (R = 6 dB), so the energy ratio is g² ratio.
    events = [
        ControlEvent(t=0.0, value=42),
        NoteEvent(t=0.2, pitch=50, velocity=100, duration_s=1.0, position=(-3.0, 1.5, 0.0)),
    ]
    result = render_speakers(events, QUAD, tmp_path / "one.wav")
    e = energies(tmp_path / "one.wav")
    assert e.shape == (4,) and e.min() > 0
    assert e[0] / e[1] == pytest.approx((0.645200 / 0.289338) ** 2, rel=1e-3)
    assert e[0] == pytest.approx(e[2], rel=1e-3) and e[1] == pytest.approx(e[3], rel=1e-3)
    assert result.energy / result.energy.sum() == pytest.approx(e / e.sum(), rel=1e-3)
    assert result.notes == 1 and result.distinct_notes == 1


def test_the_energy_follows_where_the_notes_were(tmp_path):
    needs_fluidsynth()
    left, right = (-2.5, 1.2, -0.5), (2.5, 1.2, 2.5)
    events = [ControlEvent(t=0.0, value=42)]
    for i in range(6):  # the same three notes on the left, then at the back right
        events.append(NoteEvent(t=0.5 * i, pitch=55 + i, velocity=90, duration_s=0.4, position=left))
    for i in range(3):
        events.append(NoteEvent(t=4.0 + 0.5 * i, pitch=55 + i, velocity=90, duration_s=0.4, position=right))
    events.append(NoteEvent(t=10.0, pitch=43, velocity=80, duration_s=0.5))  # no place: every speaker alike
    result = render_speakers(events, QUAD, tmp_path / "moves.wav")
    assert result.distinct_notes == 7 and result.notes == 10
    rate, data = wavfile.read(tmp_path / "moves.wav")
    assert data.shape[1] == 4
    first = (data[: int(3.5 * rate)].astype(np.float64) ** 2).sum(axis=0)  # FL FR RL RR
    later = (data[int(4.0 * rate) : int(5.8 * rate)].astype(np.float64) ** 2).sum(axis=0)
    last = (data[int(10.0 * rate) :].astype(np.float64) ** 2).sum(axis=0)
    assert first[0] + first[2] > 4 * (first[1] + first[3])  # the left pair
    assert later[3] == later.max() and later[3] > 4 * later[0]  # back right
    assert last.max() / last.min() == pytest.approx(1.0, abs=1e-3)  # the placeless note spreads evenly


def test_a_recorder_keeps_what_it_is_played():
    recorder = SoundRecorder()
    note = NoteEvent(t=1.0, pitch=60, velocity=90, duration_s=0.5)
    recorder.play(note)
    assert recorder.events == [note] and recorder.accepts_sound and not recorder.accepts_scene


def test_no_fluidsynth_is_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(render_module.shutil, "which", lambda name: None)
    with pytest.raises(KuatroError, match="fluidsynth"):
        render_speakers([NoteEvent(t=0.0, pitch=60, velocity=90, duration_s=0.5)], QUAD, tmp_path / "x.wav")
    assert not (tmp_path / "x.wav").exists()
