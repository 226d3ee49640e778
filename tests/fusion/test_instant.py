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
    assert np.percentile(on, 95) <= 0.002  # metres (0.42 mm, from 13.1 mm)
    assert np.percentile(off, 95) > 5 * np.percentile(on, 95)  # what the views' ages cost before
    assert abs(lag_ms(on_shift)) <= 5
    assert lag_ms(off_shift) >= 10  # fused as they are, the views lag by about half a frame


@pytest.mark.parametrize("seed", [2, 3, 4, 5, 6])
def test_other_noise_free_scenes_lose_most_of_their_error_and_all_their_lag(seed):
    """Seeds 2–6: 0.2–1.2 mm p95, from 6.9–18.6 mm."""
    scene = dancing(SensorFaults.perfect(), seed)
    cal = scene.true_calibration("sim0")
    (on, on_shift), (off, _) = errors(scene, (FusionCore(cal), FusionCore(cal, instant=None)))
    assert np.percentile(on, 95) <= 0.002 and np.percentile(off, 95) > 5 * np.percentile(on, 95)
    assert abs(lag_ms(on_shift)) <= 5


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_dancers_walking_the_area_are_fused_at_one_instant_too(seed):
    """The simulator's free dance, walking the area (8 s): 0.4–1.0 mm p95 noise-free, from
    17–26 mm (seed 3, a dancer whose hands and kicks move at 2–4 m/s, 3.8 mm, from 44 mm); with
    the usual noise the median falls by 1.5–3 mm and the lag is 2–5 ms, from 12–25 ms."""
    for faults in (SensorFaults.perfect(), SensorFaults()):
        scene = SimScene.around(4, 3.0, 3, seed, faults=faults)
        cal = scene.true_calibration("sim0")
        (on, on_shift), (off, _) = errors(scene, (FusionCore(cal), FusionCore(cal, instant=None)), 240)
        if faults.noise_m == 0:
            assert np.percentile(on, 95) <= (0.005 if seed == 3 else 0.002)
            assert np.percentile(off, 95) > 5 * np.percentile(on, 95)
        else:
            assert np.median(on) <= np.median(off)
        assert abs(lag_ms(on_shift)) <= 5


def test_with_the_usual_noise_the_fused_error_does_not_grow():
    """Each seed's median falls by 0.6–2.5 mm (of 15–18 mm); the lag, less sharp with the noise
    than without, 3–5 ms instead of 17–26 ms."""
    pooled: list[list[np.ndarray]] = [[], []]
    for seed in (1, 2, 3, 4):
        scene = dancing(SensorFaults(), seed)
        cal = scene.true_calibration("sim0")
        (on, on_shift), (off, off_shift) = errors(scene, (FusionCore(cal), FusionCore(cal, instant=None)))
        pooled[0].append(on)
        pooled[1].append(off)
        assert np.median(on) <= np.median(off)
        assert np.percentile(on, 95) < np.percentile(off, 95)
        assert abs(lag_ms(on_shift)) <= 5 and lag_ms(off_shift) >= 15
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


def feed(
    kernel,
    table: TrackTable,
    r: int,
    body: np.ndarray,
    t: float,
    step_t: float | None = None,
    numbers: tuple[float, ...] = NUMBERS,
) -> np.ndarray:
    table.positions[r], table.t[r] = body, t
    kernel.bring_forward(table, np.array([r]), t if step_t is None else step_t, numbers)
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


# ---------------------------------------------------------------------- the fusion over time


def test_the_weights_of_one_instant_weigh_the_average_only():
    """``fuse_many``'s ``joint_weight`` multiplies each kept view's weight in the average; which
    views are kept (the consensus, the outlier fade) does not depend on it."""
    from kuatro.fusion.fuse import fuse_many

    views = np.stack([STANDING, STANDING + [0.01, 0.0, 0.0], STANDING + [0.0, 0.5, 0.0]])[None]  # (1, 3, 25, 3)
    conf = np.ones((1, 3, 25))
    joint_weight = np.ones((1, 3, 25))
    joint_weight[0, 0], joint_weight[0, 1], joint_weight[0, 2] = 3.0, 1.0, 1e6  # the far view weighs most
    fused, fused_conf = fuse_many(views, conf, joint_weight=joint_weight)
    np.testing.assert_allclose(fused[0], STANDING + [0.0025, 0.0, 0.0], atol=1e-12)  # (3·0 + 1·1 cm) / 4
    np.testing.assert_array_equal(fused_conf, 1.0)
    plain, _ = fuse_many(views, conf)
    np.testing.assert_allclose(plain[0], STANDING + [0.005, 0.0, 0.0], atol=1e-12)


def two_tracks() -> tuple[TrackTable, np.ndarray]:
    table = TrackTable(4)
    rows = np.array([table.add(("a", 0), np.eye(4)), table.add(("b", 0), np.eye(4))])
    table.confidence[rows] = 1.0
    return table, rows


@pytest.mark.parametrize("kernel", kernels(), ids=lambda k: type(k).__name__)
def test_the_newest_view_and_the_settled_filter_weigh_most(kernel):
    speed = np.array([1.0, 0.0, 0.0])
    table, rows = two_tracks()
    for k in range(30):  # two sensors, frames 20 ms apart
        for r, t in zip(rows, (k / 30, k / 30 + 0.02)):
            table.positions[r], table.t[r] = STANDING + speed * t, t
        kernel.bring_forward(table, rows, k / 30 + 0.025, NUMBERS)
    older, newer = table.instant_w[rows]
    assert (newer > 3 * older).all()  # carried 5 ms against 25 ms
    table.remove(("a", 0))
    r = table.add(("c", 0), np.eye(4))
    table.confidence[r] = 1.0
    table.positions[r], table.t[r] = STANDING + speed, 1.0
    table.positions[rows[1]], table.t[rows[1]] = STANDING + speed * (1.0 + 0.02), 1.0 + 0.02
    kernel.bring_forward(table, np.array([r, rows[1]]), 1.03, NUMBERS)
    assert (table.instant_w[rows[1]] > 10 * table.instant_w[r]).all()  # a new track: not yet worth much


@pytest.mark.parametrize("kernel", kernels(), ids=lambda k: type(k).__name__)
def test_a_clean_joint_is_carried_by_its_acceleration_and_a_noisy_one_is_not(kernel):
    accel = np.array([0.0, 4.0, 0.0])  # m/s², a hand pulled up
    ahead = 0.025

    def carried(settings: InstantSettings, noise: float) -> float:
        table, r = one_track()
        rng = np.random.default_rng(3)
        for k in range(40):
            t = k / 30
            body = STANDING + 0.5 * accel * t * t + noise * rng.standard_normal(STANDING.shape)
            view = feed(kernel, table, r, body, t, t + ahead, settings.numbers())
        t += ahead
        return float(np.abs(view - (STANDING + 0.5 * accel * t * t)).max())

    with_acc, without = carried(InstantSettings(), 0.0), carried(InstantSettings(accel_noise_m=0.0), 0.0)
    # ½ · 4 · 0.025² = 1.25 mm less (3.1 → 2.0 mm: the velocity's own lag behind a steady pull stays)
    assert without - with_acc > 0.8e-3
    # with 1 cm of noise the acceleration hardly counts: within 1 mm of the view without it (the
    # worst joint 4 cm off either way)
    noisy = carried(InstantSettings(), 0.01)
    assert noisy == pytest.approx(carried(InstantSettings(accel_noise_m=0.0), 0.01), abs=1e-3)


def test_the_process_noise_is_chosen_per_joint_group():
    from kuatro.fusion.instant import JOINT_GROUP
    from kuatro.skeleton import JOINT_INDEX

    groups = {
        name: int(JOINT_GROUP[JOINT_INDEX[name]]) for name in ("SpineMid", "KneeLeft", "WristRight", "HandTipLeft")
    }
    assert groups == {"SpineMid": 0, "KneeLeft": 1, "WristRight": 2, "HandTipLeft": 3}
    with pytest.raises(ValueError, match="q_scale"):
        InstantSettings(q_scale=(1.0, 1.0))
    with pytest.raises(ValueError, match="accel_noise_m"):
        InstantSettings(accel_noise_m=-0.001)


@pytest.mark.parametrize("n_views", [2, 3, 5])
@pytest.mark.parametrize("seed", range(4))
def test_a_mirrored_view_brings_its_weights_confidences_and_hands_back_with_its_joints(n_views, seed):
    """A sensor that sees a back reports the body mirrored, each joint's confidence with its
    position (as the simulator's sensors do), and the filter of each of its slots followed the
    joint reported there; its hands' states come swapped too. Put back, each joint keeps what the
    view said of it: the fusion of the mirrored view, hands voted, is the fusion of the view as it
    should have been (both kernels)."""
    from kuatro.fusion.fuse import LEFT, RIGHT, fuse_many, unswap_many, vote_hands_many
    from kuatro.fusion.kernel import People
    from kuatro.skeleton import HandState

    rng = np.random.default_rng(seed)
    mirror = np.arange(25)
    mirror[LEFT], mirror[RIGHT] = RIGHT, LEFT
    pos = STANDING + rng.normal(0, 0.005, (n_views, 25, 3))  # within the outlier margin: every view kept
    conf = rng.choice([1.0, 0.5], (n_views, 25))
    jw = rng.uniform(0.2, 5.0, (n_views, 25))  # unequal left and right
    previous = STANDING[None].copy()  # two views that mirror each other are judged against the past
    seen_pos, seen_conf, seen_jw = pos.copy(), conf.copy(), jw.copy()
    m = n_views - 1  # the last view is seen mirrored
    seen_pos[m], seen_conf[m], seen_jw[m] = pos[m, mirror], conf[m, mirror], jw[m, mirror]
    hands = rng.choice([HandState.OPEN, HandState.CLOSED, HandState.LASSO], (n_views, 2)).astype(np.int8)
    seen_hands = hands.copy()
    seen_hands[m] = hands[m, ::-1]  # its left hand's state reported as the right's
    np.testing.assert_array_equal(unswap_many(seen_pos[None], np.array([n_views]), previous)[0], pos)  # put back
    expected = fuse_many(pos[None], conf[None], previous=previous, joint_weight=jw[None])
    expected_hands = vote_hands_many(hands[None])
    table = TrackTable(n_views)
    rows = np.array([table.add(("k", v), np.eye(4)) for v in range(n_views)], dtype=np.intp)
    table.positions[rows], table.confidence[rows], table.instant_w[rows] = seen_pos, seen_conf, seen_jw
    table.hands[rows] = seen_hands
    people = People(np.ones(n_views + 1), rows[None].copy(), np.array([n_views], dtype=np.intp), previous)
    results = [kernel.fuse(table, rows, people, None) for kernel in kernels()]
    for fused in results:
        np.testing.assert_allclose(fused.positions, expected[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(fused.confidence, expected[1])
        np.testing.assert_array_equal(fused.hands, expected_hands)
    for fused in results[1:]:  # the compiled kernel: the numpy one's numbers
        np.testing.assert_allclose(fused.positions, results[0].positions, rtol=1e-12, atol=1e-12)
