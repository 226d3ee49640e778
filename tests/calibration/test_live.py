"""Live re-calibration: a bumped sensor is detected and re-calibrated; a clean one never."""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Executor, Future
from pathlib import Path

import numpy as np
import pytest

from kuatro.calibration.file import CalibrationSet, SensorCalibration, load_calibration
from kuatro.calibration.live import MIRROR, DriftMonitor, InlineExecutor, frame_residuals, worker_thread
from kuatro.calibration.rigid import apply, rotation_y, to_matrix, transform_error

FPS = 30.0


def _performance(
    make_dancer: Callable[..., np.ndarray],
    seconds: float,
    *,
    bump_at: float | None = None,
    bump: np.ndarray | None = None,
    gap: tuple[float, float] | None = None,
    seed: int = 0,
):
    """Frames ``(t, sensor view, confidence, others' fused view, confidence, true pose)`` of one
    dancer seen by sensor ``k2``; at ``bump_at`` the sensor is knocked by ``bump`` (a motion in its
    own frame: it turns about itself), and the calibration is not told.
    During ``gap`` the dancer is out of ``k2``'s view."""
    rng = np.random.default_rng(seed)
    times = np.arange(0, seconds, 1 / FPS)
    world = make_dancer(np.random.default_rng(seed + 1), times, start=(0.0, 0.0), walk_m=1.2, period_s=9.0)
    pose = to_matrix(rotation_y(np.radians(120)), np.array([2.5, 0.1, 1.5]))
    for t, body in zip(times, world):
        true_pose = pose if bump_at is None or t < bump_at else pose @ bump
        if gap is not None and gap[0] <= t < gap[1]:
            continue
        seen = apply(np.linalg.inv(true_pose), body) + rng.normal(0, 0.015, body.shape)
        conf = np.where(rng.random(25) < 0.1, 0.5, 1.0)
        outliers = rng.random(25) < 0.03
        seen[outliers] += rng.normal(0, 0.3, (outliers.sum(), 3))
        others = body + rng.normal(0, 0.01, body.shape)
        yield t, seen, conf, others, np.ones(25), true_pose


def _calibration() -> CalibrationSet:
    pose = to_matrix(rotation_y(np.radians(120)), np.array([2.5, 0.1, 1.5]))
    return CalibrationSet(reference="k1", sensors={"k1": SensorCalibration(np.eye(4)), "k2": SensorCalibration(pose)})


def _run(monitor: DriftMonitor, frames) -> tuple[list, list[float], np.ndarray]:
    changes, weights, last_pose = [], [], None
    for t, seen, conf, others, oconf, true_pose in frames:
        monitor.observe(t, "k2", seen, conf, others, oconf)
        weights.append(monitor.weight("k2"))
        for change in monitor.poll(t):
            changes.append((t, change))
        last_pose = true_pose
    return changes, weights, last_pose


@pytest.mark.parametrize("bump_deg, move_m", [(7.0, 0.0), (0.0, 0.2), (5.0, 0.2)])
def test_a_bumped_sensor_is_detected_and_recalibrated(
    tmp_path: Path,
    make_dancer: Callable[..., np.ndarray],
    caplog: pytest.LogCaptureFixture,
    bump_deg: float,
    move_m: float,
) -> None:
    bump = to_matrix(rotation_y(np.radians(bump_deg)), np.array([move_m, 0.0, 0.0]))
    cal = _calibration()
    path = tmp_path / "live.yaml"
    monitor = DriftMonitor(cal, save_path=path)
    with caplog.at_level(logging.INFO, logger="kuatro.calibration"):
        changes, weights, new_pose = _run(monitor, _performance(make_dancer, 30.0, bump_at=15.0, bump=bump))
    assert len(changes) == 1
    t, change = changes[0]
    assert 15.0 < t < 15.0 + 5.0  # within a few seconds
    assert change.client_id == "k2" and change.after_rms_m < change.before_rms_m / 3
    rot, trans = transform_error(change.matrix, new_pose, at=np.array([0.0, 0.0, 3.0]))
    assert rot < 0.5 and trans < 0.02
    assert np.allclose(cal.matrix("k2"), change.matrix)
    assert np.allclose(load_calibration(path).matrix("k2"), change.matrix, atol=1e-8)
    # Weighted down while suspect, back to full weight after.
    assert min(weights) < 0.1 and weights[-1] == 1.0
    assert any("re-calibrated" in r.message and "→" in r.message for r in caplog.records)


def test_a_clean_sensor_never_fires_even_when_the_dancer_walks_out(
    tmp_path: Path, make_dancer: Callable[..., np.ndarray]
) -> None:
    cal = _calibration()
    path = tmp_path / "live.yaml"
    monitor = DriftMonitor(cal, save_path=path)
    changes, weights, _ = _run(monitor, _performance(make_dancer, 60.0, gap=(20.0, 32.0), seed=5))
    assert changes == [] and min(weights) == 1.0 and not path.exists()


# ------------------------------------------------------------------ on a simulated performance


def _sim_feed(seconds: float, bump: np.ndarray | None, bump_at: float, seed: int = 4, dancers: object = 1):
    """(t, sim1's skeleton in its own space, conf, the others' fused skeleton, conf) from the
    simulator; after ``bump_at`` sim1 has been knocked by ``bump`` (a motion in its own frame),
    which its calibration does not know."""
    from kuatro.calibration.pairing import observations_from_records
    from kuatro.sim import SimScene
    from kuatro.sim.records import scene_records

    scene = SimScene.around(3, 3.0, dancers, seed, noise_m=0.015, outlier_rate=0.03)
    truth = scene.true_calibration("sim0")
    obs = observations_from_records(scene_records(scene, seconds))
    for track in obs.tracks["sim1"]:
        others = []
        for cid in ("sim0", "sim2"):
            for other in obs.tracks[cid]:
                pos, conf = other.at(track.t, 0.1)
                others.append((apply(truth.matrix(cid), pos), conf))
        if not others:
            continue
        stack = np.stack([p for p, _ in others])
        confs = np.stack([c for _, c in others])
        w = np.where(confs > 0, confs, 0.0)
        with np.errstate(invalid="ignore"):
            fused = np.nansum(np.where(w[..., None] > 0, stack, 0.0) * w[..., None], axis=0) / w.sum(axis=0)[..., None]
        fused_conf = confs.max(axis=0)
        for k, t in enumerate(track.t):
            seen = track.positions[k]
            if bump is not None and t >= bump_at:
                seen = apply(np.linalg.inv(bump), seen)
            yield t, seen, track.confidence[k], fused[k], fused_conf[k]
    return truth


def test_a_bumped_sensor_in_a_simulated_performance(tmp_path: Path) -> None:
    from kuatro.sim import SimScene

    bump = to_matrix(rotation_y(np.radians(6.0)), np.array([0.15, 0.0, 0.1]))
    cal = SimScene.around(3, 3.0, 1, 4).true_calibration("sim0")
    original = cal.matrix("sim1").copy()
    monitor = DriftMonitor(cal, save_path=tmp_path / "cal.yaml")
    changes = []
    for t, seen, conf, fused, fconf in sorted(_sim_feed(40.0, bump, 20.0), key=lambda r: r[0]):
        monitor.observe(t, "sim1", seen, conf, fused, fconf)
        changes += [(t, c) for c in monitor.poll(t)]
    assert len(changes) == 1 and 20.0 < changes[0][0] < 25.0
    rot, trans = transform_error(changes[0][1].matrix, original @ bump, at=np.array([0.0, 0.0, 3.0]))
    assert rot < 0.5 and trans < 0.02


def test_a_clean_simulated_performance_never_fires(tmp_path: Path) -> None:
    from kuatro.sim import SimScene

    cal = SimScene.around(3, 3.0, 1, 4).true_calibration("sim0")
    monitor = DriftMonitor(cal, save_path=tmp_path / "cal.yaml")
    fired = []
    for t, seen, conf, fused, fconf in sorted(_sim_feed(40.0, None, 0.0), key=lambda r: r[0]):
        monitor.observe(t, "sim1", seen, conf, fused, fconf)
        fired += monitor.poll(t)
        assert monitor.weight("sim1") == 1.0
    assert fired == [] and not (tmp_path / "cal.yaml").exists()


def test_a_dancer_who_walks_out_of_view_and_back_is_not_drift(tmp_path: Path) -> None:
    from kuatro.sim import Choreography, SimScene
    from kuatro.sim.choreography import enter, free_dance, leave

    score = Choreography([free_dance(0.0, 12.0), leave(at=12.0), enter(at=22.0), free_dance(26.0, 14.0)], energy=1.0)
    cal = SimScene.around(3, 3.0, 1, 5).true_calibration("sim0")
    monitor = DriftMonitor(cal, save_path=tmp_path / "cal.yaml")
    times = []
    for t, seen, conf, fused, fconf in sorted(_sim_feed(40.0, None, 0.0, seed=5, dancers=[score]), key=lambda r: r[0]):
        monitor.observe(t, "sim1", seen, conf, fused, fconf)
        assert monitor.poll(t) == [] and monitor.weight("sim1") == 1.0
        times.append(t)
    assert np.diff(times).max() > 8.0  # the dancer really was out of view for a while


# ------------------------------------------------------------------ the refit off the step


class HeldExecutor(Executor):
    """Keeps every job until ``run_all``: whatever the step does, it cannot be the fit."""

    def __init__(self) -> None:
        self.jobs: list[tuple[Future, Callable[..., object], tuple]] = []

    def submit(self, fn, /, *args, **kwargs):  # type: ignore[override]
        future: Future = Future()
        self.jobs.append((future, fn, args))
        return future

    def run_all(self) -> int:
        done = 0
        for future, fn, args in self.jobs:
            if not future.done():
                future.set_result(fn(*args))
                done += 1
        return done


def test_frame_residuals_is_the_median_of_each_frame_as_reported_or_mirrored() -> None:
    rng = np.random.default_rng(7)
    frames = 200
    src = rng.normal(0, 0.4, (frames, 25, 3))
    dst = src + rng.normal(0, 0.03, src.shape)
    dst[:50] = dst[:50, MIRROR]  # some frames seen mirrored
    w = np.where(rng.random((frames, 25)) < rng.random((frames, 1)), 0.0, 1.0)
    w[:, :7] = 1.0  # every frame pairs at least 7 joints
    matrix = to_matrix(rotation_y(0.1), np.array([0.1, 0.0, -0.2]))
    got = frame_residuals(matrix, apply(np.linalg.inv(matrix), src), dst, w)
    for k in range(frames):
        ok = w[k] > 0
        plain = np.median(np.linalg.norm(src[k] - dst[k], axis=1)[ok])
        both = ok & ok[MIRROR]
        expect = (
            plain if both.sum() < 6 else min(plain, np.median(np.linalg.norm(src[k, MIRROR] - dst[k], axis=1)[both]))
        )
        assert got[k] == pytest.approx(expect, abs=1e-12)


def test_the_refit_runs_on_the_executor_and_is_taken_up_later(make_dancer: Callable[..., np.ndarray]) -> None:
    held = HeldExecutor()
    monitor = DriftMonitor(_calibration(), executor=held, publish_after_s=0.5)
    bump = to_matrix(rotation_y(np.radians(7.0)), np.zeros(3))
    submitted_at = None
    changes = []
    for t, seen, conf, others, oconf, _ in _performance(make_dancer, 30.0, bump_at=15.0, bump=bump):
        monitor.observe(t, "k2", seen, conf, others, oconf)
        changes += [(t, c) for c in monitor.poll(t)]
        if held.jobs and submitted_at is None:
            submitted_at = t
            assert not held.jobs[0][0].done()  # the step went on without the fit
        if submitted_at is not None and t < submitted_at + 0.5:
            assert changes == [] and monitor.weight("k2") < 1.0  # still weighted down meanwhile
        held.run_all()  # the "worker" finishes between steps
    assert submitted_at is not None and 15.0 < submitted_at < 20.0
    assert changes and changes[0][0] >= submitted_at + 0.5  # taken up at the first poll after its time


def test_the_same_refits_with_a_worker_thread_as_inline(tmp_path: Path, make_dancer: Callable[..., np.ndarray]) -> None:
    """The instant a result is taken up depends on the data only (a late worker is waited
    for), so a thread changes nothing but where the fit runs."""
    bump = to_matrix(rotation_y(np.radians(5.0)), np.array([0.2, 0.0, 0.0]))
    results = []
    for executor in (InlineExecutor(), worker_thread()):
        path = tmp_path / f"{type(executor).__name__}.yaml"
        monitor = DriftMonitor(_calibration(), save_path=path, executor=executor)
        changes, weights, _ = _run(monitor, _performance(make_dancer, 30.0, bump_at=15.0, bump=bump))
        monitor.wait()
        results.append((changes, weights, load_calibration(path).matrix("k2")))
        executor.shutdown()
    (inline, w_inline, saved_inline), (thread, w_thread, saved_thread) = results
    assert len(inline) >= 1 and [t for t, _ in inline] == [t for t, _ in thread] and w_inline == w_thread
    for (_, a), (_, b) in zip(inline, thread):
        assert np.array_equal(a.matrix, b.matrix) and a.after_rms_m == b.after_rms_m
    assert np.array_equal(saved_inline, saved_thread)


def test_a_fit_running_when_a_new_calibration_is_accepted_is_dropped(make_dancer: Callable[..., np.ndarray]) -> None:
    held = HeldExecutor()
    cal = _calibration()
    monitor = DriftMonitor(cal, executor=held)
    bump = to_matrix(rotation_y(np.radians(7.0)), np.zeros(3))
    changes = []
    for t, seen, conf, others, oconf, _ in _performance(make_dancer, 22.0, bump_at=15.0, bump=bump):
        monitor.observe(t, "k2", seen, conf, others, oconf)
        changes += monitor.poll(t)
        if held.jobs:
            break
    assert held.jobs and changes == []
    monitor.use(cal)  # e.g. the operator accepted a new calibration meanwhile
    held.run_all()
    assert monitor.poll(t + 5.0) == []
