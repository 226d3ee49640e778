"""Live re-calibration inside the fusion core: a bumped sensor in a simulated performance is
noticed, weighted down and re-calibrated; a clean performance never is."""

from __future__ import annotations

import dataclasses
import datetime
import logging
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


def monitored(tmp_path, sensors: int, bump: np.ndarray | None, at: float, **monitor_options):
    """A simulated performance of one dancer seen by ``sensors`` sensors, the last one bumped
    by ``bump`` at ``at`` (none: never), through a core with live re-calibration saving to
    ``tmp_path / "room.yaml"``: the scene, its calibration, that path, the list the
    re-calibrations go to, the monitor and the pipeline to run."""
    scene = SimScene.around(sensors, radius_m=3.0, dancers=1, seed=4)
    calibration = scene.true_calibration("sim0")
    path = tmp_path / "room.yaml"
    calibration.save(path)
    changes: list = []
    monitor = DriftMonitor(calibration, save_path=path, **monitor_options)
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


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1))))


NOON = datetime.datetime(2026, 12, 24, 12, 0, 0)


@pytest.mark.slow
def test_a_refit_that_is_applied_keeps_the_previous_file_beside_it(tmp_path):
    bump = yaw_matrix(7.0, (0.15, 0.0, 0.1))
    scene, calibration, path, changes, monitor, pipeline = monitored(tmp_path, 3, bump, BUMP_AT, now=lambda: NOON)
    original = path.read_bytes()
    for _ in pipeline.frames(26.0):
        pass
    assert [c.client_id for c in changes] == ["sim2"]
    kept = sorted(p.name for p in tmp_path.glob("room.*.yaml"))
    assert kept[0] == "room.2026-12-24T12-00-00.yaml"  # later refinements add -1, -2, …
    assert (tmp_path / kept[0]).read_bytes() == original
    assert all(name.startswith("room.2026-12-24T12-00-00") for name in kept)


@pytest.mark.slow
def test_in_propose_mode_a_refit_changes_nothing_until_it_is_accepted(tmp_path, caplog):
    """Issue 18's default for installations: the bumped sensor is weighted down and a refit is
    proposed (logged once, listed in ``proposals``); the file and the matrices stay as the
    builder left them until ``accept``."""
    bump = yaw_matrix(7.0, (0.15, 0.0, 0.1))
    scene, calibration, path, changes, monitor, pipeline = monitored(
        tmp_path, 3, bump, BUMP_AT, mode="propose", now=lambda: NOON
    )
    original, before = path.read_bytes(), calibration.matrix("sim2").copy()
    with caplog.at_level(logging.INFO, logger="kuatro.calibration"):
        weights = [(frame.t, monitor.weight("sim2")) for frame in pipeline.frames(26.0)]
    assert changes == [] and path.read_bytes() == original
    np.testing.assert_array_equal(calibration.matrix("sim2"), before)
    assert list(monitor.proposals) == ["sim2"] and weights[-1][1] < 1.0
    proposed = [r.getMessage() for r in caplog.records if "is proposed" in r.getMessage()]
    assert len(proposed) == 1 and proposed[0].startswith("sensor sim2 moved: a re-calibration from")
    truth = scene.true_calibration("sim0").matrix("sim2") @ bump
    assert _angle_deg(monitor.proposals["sim2"].matrix, truth) < 1.0

    change = monitor.accept("sim2")
    assert change.client_id == "sim2" and monitor.proposals == {} and monitor.weight("sim2") == 1.0
    np.testing.assert_allclose(load_calibration(path).matrix("sim2"), change.matrix, atol=1e-8)
    assert (tmp_path / "room.2026-12-24T12-00-00.yaml").read_bytes() == original
    with pytest.raises(KeyError):
        monitor.accept("sim2")


@pytest.mark.slow
def test_a_refit_from_far_fewer_pairs_than_the_calibration_is_refused(tmp_path, caplog):
    """A calibration fitted on many pairs is not replaced by a refit from a few seconds of
    data (issue 18: 495 pairs replaced 16 596 and came out 28° off)."""
    bump = yaw_matrix(7.0, (0.15, 0.0, 0.1))
    scene, calibration, path, changes, monitor, pipeline = monitored(tmp_path, 3, bump, BUMP_AT)
    calibration.sensors["sim2"].pairs = 200_000  # a long calibration take: 10 s of data is far from 10 % of it
    with caplog.at_level(logging.INFO, logger="kuatro.calibration"):
        for _ in pipeline.frames(26.0):
            pass
    assert changes == [] and monitor.pairs_needed("sim2") == 20_000
    refused = [r.getMessage() for r in caplog.records if "at least 20000 needed" in r.getMessage()]
    assert refused and refused[0].startswith("sensor sim2: refit rejected:")


@pytest.mark.slow
def test_the_monitor_lists_a_proposal_and_its_accept_applies_it(tmp_path):
    """The monitor page's side of ``recalibrate: propose``: the proposal is in the page's state,
    and ``POST /api/recalibration/accept`` (the loop's request) applies and saves it."""
    from concurrent.futures import Future

    from kuatro.plugins.views.monitor import MonitorView
    from kuatro.plugins.views.monitor.http import Request
    from kuatro.view import Show

    bump = yaw_matrix(7.0, (0.15, 0.0, 0.1))
    scene, calibration, path, changes, monitor, pipeline = monitored(
        tmp_path, 3, bump, BUMP_AT, mode="propose", now=lambda: NOON
    )
    for _ in pipeline.frames(26.0):
        pass
    core = pipeline.core
    view = MonitorView()
    view.show = Show(core=core, calibration_path=str(path))
    state = view._calibration_state()["recalibrations"]
    assert list(state) == ["sim2"] and state["sim2"]["after_rms_m"] < state["sim2"]["before_rms_m"] / 2
    status, answer = view._handle(Request("accept-recalibration", {"sensor": "sim2"}, Future()))
    assert status == 200 and answer["accepted"] == "sim2" and answer["calibration"]["recalibrations"] == {}
    assert (tmp_path / "room.2026-12-24T12-00-00.yaml").exists()
    status, answer = view._handle(Request("accept-recalibration", {"sensor": "sim2"}, Future()))
    assert status == 409 and "no re-calibration is proposed for 'sim2'" in answer["error"]
    pipeline.core.step(26.1)  # the core hears of it at its next step, as of any re-calibration
    assert [c.client_id for c in changes] == ["sim2"]
