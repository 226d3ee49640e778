"""The live spatial mixer's arithmetic, against a direct computation (no JACK needed)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.audio.mixer import DONE, FADE_FRAMES, Cut, SpatialMixer, Voice


def _cut(rng: np.random.Generator, frames: int, ready: int | None = None) -> Cut:
    cut = Cut(Voice(0, False, 60, 100, frames // 2, frames))
    cut.data[:] = rng.standard_normal(frames).astype(np.float32)
    cut.ready = frames if ready is None else ready
    return cut


def _run(mixer: SpatialMixer, blocks: list[int]) -> np.ndarray:
    return np.concatenate([mixer.process(n).copy() for n in blocks], axis=1)


@settings(max_examples=40, deadline=None)
@given(
    starts=st.lists(st.integers(0, 900), min_size=1, max_size=6),
    lengths=st.lists(st.integers(1, 700), min_size=6, max_size=6),
    block=st.sampled_from([16, 64, 256, 300]),
)
def test_every_cut_sounds_at_its_frame_through_its_gains(starts, lengths, block):
    rng = np.random.default_rng(1)
    n_speakers, total = 4, 2000
    mixer = SpatialMixer(n_speakers, voices=8)
    expected = np.zeros((n_speakers, total + block), dtype=np.float64)
    for start, length in zip(starts, lengths):
        cut = _cut(rng, length)
        gains = rng.uniform(0, 1, n_speakers).astype(np.float32)
        assert mixer.add(cut, start, gains) >= 0
        expected[:, start : start + length] += gains[:, None].astype(np.float64) * cut.data[None, :]
    out = _run(mixer, [block] * (total // block + 1))
    np.testing.assert_allclose(out, expected[:, : out.shape[1]], atol=1e-5)
    assert all(s != 1 for s in mixer.state)  # every cut played out and gave its slot back


def test_a_note_that_arrives_late_starts_at_once_from_its_beginning():
    rng = np.random.default_rng(2)
    mixer = SpatialMixer(2, voices=4)
    mixer.process(256)
    cut = _cut(rng, 100)
    mixer.add(cut, 10, np.array([1.0, 0.5], dtype=np.float32))  # frame 10 has passed
    out = mixer.process(256)
    np.testing.assert_allclose(out[0, :100], cut.data)
    np.testing.assert_allclose(out[1, :100], 0.5 * cut.data)


def test_a_cut_not_yet_rendered_plays_what_there_is_and_is_counted():
    rng = np.random.default_rng(3)
    mixer = SpatialMixer(1, voices=2)
    cut = _cut(rng, 1000, ready=100)
    mixer.add(cut, 0, np.ones(1, dtype=np.float32))
    first = mixer.process(256).copy()
    assert mixer.starved == 1
    np.testing.assert_allclose(first[0, :100], cut.data[:100])
    assert not first[0, 100:].any()
    cut.ready = 1000  # the render caught up: the cut goes on from where it stopped
    second = mixer.process(256).copy()
    np.testing.assert_allclose(second[0], cut.data[100:356])


def test_channel_gains_change_at_their_frame():
    rng = np.random.default_rng(4)
    mixer = SpatialMixer(1, voices=2)
    cut = _cut(rng, 1024)
    mixer.add(cut, 0, np.ones(1, dtype=np.float32), channel=3)
    mixer.set_channel_gain(3, 0.25, at_frame=300)  # applied from the first period reaching it
    out = _run(mixer, [256] * 4)
    np.testing.assert_allclose(out[0, :256], cut.data[:256])
    np.testing.assert_allclose(out[0, 256:], 0.25 * cut.data[256:], rtol=1e-6)


def test_with_every_slot_sounding_a_new_note_is_dropped_and_counted():
    rng = np.random.default_rng(5)
    mixer = SpatialMixer(2, voices=2)
    assert mixer.add(_cut(rng, 500), 0, np.ones(2, dtype=np.float32)) == 0
    assert mixer.add(_cut(rng, 500), 0, np.ones(2, dtype=np.float32)) == 1
    assert mixer.add(_cut(rng, 500), 0, np.ones(2, dtype=np.float32)) == -1
    assert mixer.dropped == 1


def test_fade_out_ends_in_silence_and_frees_the_slots():
    rng = np.random.default_rng(6)
    mixer = SpatialMixer(2, voices=2)
    cut = _cut(rng, 5000)
    mixer.add(cut, 0, np.ones(2, dtype=np.float32))
    mixer.process(256)
    mixer.fade_out()
    out = mixer.process(512)
    ramp = np.linspace(1.0, 0.0, FADE_FRAMES, dtype=np.float32)
    np.testing.assert_allclose(out[0, :FADE_FRAMES], ramp * cut.data[256 : 256 + FADE_FRAMES], atol=1e-6)
    assert not out[:, FADE_FRAMES:].any()
    assert mixer.state[0] == DONE and not mixer.process(256).any()
