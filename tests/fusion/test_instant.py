"""One instant (issue 19): every view brought to the step's time before it is fused
(``kuatro.fusion.instant``), checked against the simulator's truth, and the filter's rules on
hand-made frames: outliers, jumps, new tracks, the clamp, joints not reported."""

from __future__ import annotations

import numpy as np
import pytest

from bodies import STANDING  # noqa: E402
from conftest import step_side_by_side  # noqa: E402
from kuatro.fusion import compiled as fusion_kernel
from kuatro.fusion.core import FusionCore
from kuatro.fusion.instant import InstantSettings
from kuatro.fusion.kernel import NumpyKernel
from kuatro.fusion.tracks import TrackTable
from kuatro.sim import Choreography, SensorFaults, SimScene
from kuatro.sim.choreography import free_dance

SHIFTS_MS = np.arange(-10, 31)
NUMBERS = InstantSettings().numbers()


def dancing(faults: SensorFaults, seed: int = 1) -> SimScene:
    """Four sensors round three dancers dancing in place (arms, turns, weight shifts)."""
    return SimScene.around(4, 3.0, [Choreography([free_dance(0.0, 60.0)]) for _ in range(3)], seed, faults=faults)


def errors(scene: SimScene, cores: tuple[FusionCore, ...], steps: int = 150) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each core: the tracked fused joints' distances to the nearest dancer's true ones at
    each step's time, and their mean squared distance to the truth shifted by each of ``SHIFTS_MS``."""
    out: list[tuple[list, list]] = [([], []) for _ in cores]
    for k, frames in enumerate(step_side_by_side(scene, cores, steps), start=1):
        t = k / 30
        if t <= 1.0:  # once every dancer is in
            continue
        truth = scene.truth_many(t - SHIFTS_MS * 1e-3)  # (shifts, dancers, 25, 3)
        zero = int(np.flatnonzero(SHIFTS_MS == 0)[0])
        for (near, shifted), frame in zip(out, frames):
            for pos, conf in zip(frame.positions, frame.confidence):
                ok = conf == 1.0
                d = np.linalg.norm(pos[None, None, ok] - truth[:, :, ok], axis=3)
                who = int(np.argmin(d[zero].mean(axis=1)))
                near.append(d[zero, who])
                shifted.append((d[:, who] ** 2).mean(axis=1))
    return [(np.concatenate(near), np.mean(shifted, axis=0)) for near, shifted in out]


def lag_ms(shifted: np.ndarray) -> float:
    """The time shift that best aligns the output with the truth."""
    return float(SHIFTS_MS[np.argmin(shifted)])


def test_a_noise_free_scene_is_fused_at_one_instant():
    scene = dancing(SensorFaults.perfect())
    cal = scene.true_calibration("sim0")
    (on, on_shift), (off, off_shift) = errors(scene, (FusionCore(cal), FusionCore(cal, instant=None)))
    assert np.percentile(on, 95) <= 0.002  # metres (seeds 2–4: 2.2–2.9 mm, from 15–19 mm)
    assert np.percentile(off, 95) > 5 * np.percentile(on, 95)  # what the views' ages cost before
    assert abs(lag_ms(on_shift)) <= 5
    assert lag_ms(off_shift) >= 10  # fused as they are, the views lag by about half a frame


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_other_noise_free_scenes_lose_most_of_their_error_and_all_their_lag(seed):
    scene = dancing(SensorFaults.perfect(), seed)
    cal = scene.true_calibration("sim0")
    (on, on_shift), (off, _) = errors(scene, (FusionCore(cal), FusionCore(cal, instant=None)))
    assert np.percentile(on, 95) <= 0.003 and np.percentile(off, 95) > 5 * np.percentile(on, 95)
    assert abs(lag_ms(on_shift)) <= 5


def test_with_the_usual_noise_the_fused_error_does_not_grow():
    """Four seeds pooled (each alone: −1.0 to +0.5 mm on a median of 15–18 mm); the lag, less
    sharp with the noise than without, 6–8 ms instead of 17–26 ms."""
    pooled: list[list[np.ndarray]] = [[], []]
    for seed in (1, 2, 3, 4):
        scene = dancing(SensorFaults(), seed)
        cal = scene.true_calibration("sim0")
        (on, on_shift), (off, off_shift) = errors(scene, (FusionCore(cal), FusionCore(cal, instant=None)))
        pooled[0].append(on)
        pooled[1].append(off)
        assert np.median(on) <= 1.05 * np.median(off)
        assert np.percentile(on, 95) < np.percentile(off, 95)
        assert abs(lag_ms(on_shift)) <= 10 and lag_ms(off_shift) >= 15
    assert np.median(np.concatenate(pooled[0])) <= np.median(np.concatenate(pooled[1]))


@pytest.mark.skipif(not fusion_kernel.AVAILABLE, reason="Numba is not installed (pip install kuatro[fast])")
def test_both_kernels_bring_the_views_to_the_same_instant():
    scene = SimScene.around(4, 3.0, 3, seed=5)  # noise, outliers, swaps, dancers walking
    cal = scene.true_calibration("sim0")
    compiled, plain = FusionCore(cal), FusionCore(cal, compiled=False)
    assert compiled.compiled and not plain.compiled
    for a, b in step_side_by_side(scene, (compiled, plain), 120):
        np.testing.assert_array_equal(a.user_ids, b.user_ids)
        np.testing.assert_allclose(a.positions, b.positions, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(a.confidence, b.confidence)
    ta, tb = compiled._table, plain._table
    rows = np.array(list(ta.row.values()))
    for name in ("estimate", "est_row", "instant"):
        np.testing.assert_allclose(getattr(ta, name)[rows], getattr(tb, name)[rows], rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------- the filter's rules


def kernels() -> list:
    out: list = [NumpyKernel()]
    if fusion_kernel.AVAILABLE:
        out.append(fusion_kernel.CompiledKernel())
    return out


def one_track() -> tuple[TrackTable, int]:
    """A track table with one track, every joint reported."""
    table = TrackTable(2)
    r = table.add(("k", 0), np.eye(4))
    table.confidence[r] = 1.0
    return table, r


def feed(kernel, table: TrackTable, r: int, body: np.ndarray, t: float, step_t: float | None = None) -> np.ndarray:
    table.positions[r], table.t[r] = body, t
    kernel.bring_forward(table, np.array([r]), t if step_t is None else step_t, NUMBERS)
    return table.instant[r].copy()


@pytest.mark.parametrize("kernel", kernels(), ids=lambda k: type(k).__name__)
def test_a_steady_walk_is_carried_to_the_step_and_no_further_than_the_clamp(kernel):
    speed = np.array([1.2, 0.0, -0.5])
    table, r = one_track()
    for k in range(30):
        feed(kernel, table, r, STANDING + speed * k / 30, k / 30)
    t = 29 / 30
    ahead = feed(kernel, table, r, STANDING + speed * t, t, t + 0.02)
    np.testing.assert_allclose(ahead, STANDING + speed * (t + 0.02), atol=2e-4)
    # a step long after the frame: carried 1.5 frame intervals, no more
    late = feed(kernel, table, r, STANDING + speed * t, t, t + 0.5)
    np.testing.assert_allclose(late, STANDING + speed * (t + 1.5 / 30), atol=2e-4)


@pytest.mark.parametrize("kernel", kernels(), ids=lambda k: type(k).__name__)
def test_an_outlier_is_passed_over_once_and_a_jump_taken_the_second_time(kernel):
    speed = np.array([1.0, 0.0, 0.0])
    table, r = one_track()
    for k in range(30):
        feed(kernel, table, r, STANDING + speed * k / 30, k / 30)
    v = table.est_v[r].copy()
    wrist = 7
    body = STANDING + speed * 30 / 30
    body[wrist] += [0.0, 0.4, 0.0]  # one joint 40 cm off, once
    feed(kernel, table, r, body, 30 / 30)
    np.testing.assert_allclose(table.est_v[r], v, atol=1e-4)  # its velocity is not thrown off
    np.testing.assert_allclose(table.est_x[r, wrist], STANDING[wrist] + speed, atol=1e-3)
    feed(kernel, table, r, STANDING + speed * 31 / 30, 31 / 30)
    assert table.est_miss[r].max() == 0 and np.abs(table.est_v[r, wrist] - speed).max() < 0.05
    # the whole body 50 cm away in two frames running: a jump, taken from the frame at rest
    moved = STANDING + speed * 32 / 30 + [0.5, 0.0, 0.0]
    feed(kernel, table, r, moved, 32 / 30)
    view = feed(kernel, table, r, moved + speed / 30, 33 / 30, 33 / 30 + 0.02)
    np.testing.assert_array_equal(table.est_v[r], 0.0)
    np.testing.assert_allclose(view, moved + speed / 30, atol=1e-6)


@pytest.mark.parametrize("kernel", kernels(), ids=lambda k: type(k).__name__)
def test_a_new_track_a_gap_and_a_joint_not_reported_start_over(kernel):
    speed = np.array([0.8, 0.0, 0.0])
    table, r = one_track()
    first = feed(kernel, table, r, STANDING, 0.0, 0.03)
    np.testing.assert_allclose(first, STANDING, atol=1e-6)  # one frame says nothing of its speed
    for k in range(1, 20):
        feed(kernel, table, r, STANDING + speed * k / 30, k / 30)
    assert np.abs(table.est_v[r] - speed).max() < 0.05
    hidden = STANDING + speed * 20 / 30
    hidden[3] = np.nan
    table.confidence[r, 3] = 0.0
    view = feed(kernel, table, r, hidden, 20 / 30, 20 / 30 + 0.02)
    assert np.isnan(view[3]).all() and np.isfinite(np.delete(view, 3, axis=0)).all()
    table.confidence[r, 3] = 1.0
    feed(kernel, table, r, STANDING + speed * 21 / 30, 21 / 30)
    assert (table.est_v[r, 3] == 0).all() and np.abs(table.est_v[r, 4] - speed).max() < 0.05
    # half a second without frames: the track starts over
    view = feed(kernel, table, r, STANDING + speed * 1.2, 1.2, 1.22)
    np.testing.assert_allclose(view, STANDING + speed * 1.2, atol=1e-6)
    # a row given to a new track forgets the old one's filter
    table.remove(("k", 0))
    r2 = table.add(("k", 1), np.eye(4))
    table.confidence[r2] = 1.0
    np.testing.assert_allclose(feed(kernel, table, r2, STANDING, 1.3, 1.32), STANDING, atol=1e-6)


def test_the_installation_file_turns_it_off(tmp_path):
    from kuatro.errors import ConfigError
    from kuatro.server.installation import load_installation

    path = tmp_path / "room.yaml"
    path.write_text("one_instant: false\n")
    assert load_installation(path).one_instant is False
    path.write_text("grace_s: 1.0\n")
    assert load_installation(path).one_instant is True
    path.write_text("one_instant: sometimes\n")
    with pytest.raises(ConfigError, match="one_instant: expected true or false"):
        load_installation(path)


def test_settings_are_checked():
    with pytest.raises(ValueError, match="gate_m"):
        InstantSettings(gate_m=-1.0)
