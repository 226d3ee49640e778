"""Live re-calibration inside the fusion core: a bumped sensor in a simulated performance is
noticed, weighted down and re-calibrated; a clean performance never is."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

from bodies import yaw_matrix
from kuatro.bodyframe import BodyFrame
from kuatro.calibration.file import load_calibration
from kuatro.calibration.live import DriftMonitor
from kuatro.clock import Clock, VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.sensor import Sensor
from kuatro.server.pipeline import Pipeline
from kuatro.sim.scene import SimScene
from kuatro.sim.sensor import SimulatedSensor

BUMP_AT = 12.0


class Bumped(Sensor):
    """A simulated sensor that is knocked at ``at``: from then on it sees the room from a pose
    rotated and shifted by ``bump`` (in its own camera space)."""

    name = "bumped"

    def __init__(self, inner: Sensor, bump: np.ndarray, at: float) -> None:
        super().__init__(client_id=inner.client_id)
        self.inner, self.bump_inv, self.at = inner, np.linalg.inv(bump), at

    def device_type(self, client_id: str) -> str:
        return self.inner.device_type(client_id)

    def _frames(self, clock: Clock) -> Iterator[BodyFrame]:
        start = clock.now()
        for frame in self.inner.frames(clock):
            if frame.t - start < self.at:
                yield frame
                continue
            moved = frame.positions @ self.bump_inv[:3, :3].T + self.bump_inv[:3, 3]
            yield dataclasses.replace(frame, positions=moved)


def monitored(tmp_path, sensors: int, bump: np.ndarray | None, at: float):
    """A simulated performance of one dancer seen by ``sensors`` sensors, the last one bumped
    by ``bump`` at ``at`` (none: never), through a core with live re-calibration saving to
    ``tmp_path / "room.yaml"``: the scene, its calibration, that path, the list the
    re-calibrations go to, the monitor and the pipeline to run."""
    scene = SimScene.around(sensors, radius_m=3.0, dancers=1, seed=4)
    calibration = scene.true_calibration("sim0")
    path = tmp_path / "room.yaml"
    calibration.save(path)
    changes: list = []
    monitor = DriftMonitor(calibration, save_path=path)
    core = FusionCore(calibration, monitor=monitor, on_recalibration=changes.append)
    seen: list[Sensor] = [SimulatedSensor.from_scene(scene, p.client_id) for p in scene.poses]
    if bump is not None:
        seen[-1] = Bumped(seen[-1], bump, at)
    return scene, calibration, path, changes, monitor, Pipeline(core, seen, VirtualClock(0.0))


def perform(tmp_path, bump: np.ndarray | None, seconds: float = 26.0):
    scene, calibration, path, changes, monitor, pipeline = monitored(tmp_path, 3, bump, BUMP_AT)
    weights = []
    for frame in pipeline.frames(seconds):
        weights.append((frame.t, monitor.weight("sim2")))
    return scene, calibration, path, changes, weights


@pytest.mark.slow
def test_a_bumped_sensor_is_recalibrated_and_saved(tmp_path):
    bump = yaw_matrix(7.0, (0.15, 0.0, 0.1))
    scene, calibration, path, changes, weights = perform(tmp_path, bump)
    assert [c.client_id for c in changes] == ["sim2"]
    change = changes[0]
    assert change.after_rms_m < change.before_rms_m / 2
    # the new matrix is the true one of the moved sensor
    truth = scene.true_calibration("sim0").matrix("sim2") @ bump
    saved = load_calibration(path).matrix("sim2")
    angle = np.degrees(np.arccos(np.clip((np.trace(saved[:3, :3].T @ truth[:3, :3]) - 1) / 2, -1, 1)))
    assert angle < 1.0 and np.linalg.norm(saved[:3, 3] - truth[:3, 3]) < 0.03
    # weighted down while suspect, within a few seconds of the bump
    suspect = [t for t, w in weights if w < 1.0]
    assert suspect and BUMP_AT < suspect[0] < BUMP_AT + 5.0


@pytest.mark.slow
def test_a_clean_performance_never_recalibrates(tmp_path):
    _, _, path, changes, weights = perform(tmp_path, None)
    assert changes == []
    assert all(w == 1.0 for _, w in weights)
