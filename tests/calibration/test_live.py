"""Live re-calibration: a bumped sensor is detected and re-calibrated; a clean one never."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from kuatro.calibration.file import CalibrationSet, SensorCalibration, load_calibration
from kuatro.calibration.live import DriftMonitor
from kuatro.calibration.rigid import apply, rotation_y, to_matrix, transform_error

FPS = 30.0


def _performance(make_dancer: Callable[..., np.ndarray], seconds: float, *, bump_at: float | None = None,
                 bump: np.ndarray | None = None, gap: tuple[float, float] | None = None, seed: int = 0):  # fmt: skip
    """Frames ``(t, sensor view, confidence, others' fused view, confidence, true pose)`` of one
    dancer seen by sensor ``k2``; its pose is bumped at ``bump_at`` (the calibration is not told).
    During ``gap`` the dancer is out of ``k2``'s view."""
    rng = np.random.default_rng(seed)
    times = np.arange(0, seconds, 1 / FPS)
    world = make_dancer(np.random.default_rng(seed + 1), times, start=(0.0, 0.0), walk_m=1.2, period_s=9.0)
    pose = to_matrix(rotation_y(np.radians(120)), np.array([2.5, 0.1, 1.5]))
    for t, body in zip(times, world):
        true_pose = pose if bump_at is None or t < bump_at else bump @ pose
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
def test_a_bumped_sensor_is_detected_and_recalibrated(tmp_path: Path, make_dancer: Callable[..., np.ndarray],
                                                      caplog: pytest.LogCaptureFixture, bump_deg: float,
                                                      move_m: float) -> None:  # fmt: skip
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


def test_a_clean_sensor_never_fires_even_when_the_dancer_walks_out(tmp_path: Path,
                                                                   make_dancer: Callable[..., np.ndarray]) -> None:  # fmt: skip
    cal = _calibration()
    path = tmp_path / "live.yaml"
    monitor = DriftMonitor(cal, save_path=path)
    changes, weights, _ = _run(monitor, _performance(make_dancer, 60.0, gap=(20.0, 32.0), seed=5))
    assert changes == [] and min(weights) == 1.0 and not path.exists()
