"""Accuracy on simulated scenes with known ground truth (kuatro.sim)."""

from __future__ import annotations

import numpy as np
import pytest

from kuatro.calibration.rigid import transform_error
from kuatro.calibration.session import calibrate_observations
from kuatro.plugins.calibrations.kabsch import Kabsch
from kuatro.sim import Choreography, SimScene
from kuatro.sim.choreography import walk_to
from kuatro.sim.records import scene_observations
from kuatro.sim.scene import Dancer


@pytest.mark.parametrize("n_sensors, seed", [(3, 0), (4, 1)])
def test_kabsch_around_two_dancers_is_within_half_a_degree_and_a_centimetre(n_sensors: int, seed: int) -> None:
    scene = SimScene.around(n_sensors, 3.0, 2, seed, noise_m=0.015, outlier_rate=0.03)
    obs = scene_observations(scene, 14.0)
    cal, report = calibrate_observations(obs, Kabsch(seed=seed), reference="sim0")
    truth = scene.true_calibration("sim0")
    assert set(cal.sensors) == {f"sim{k}" for k in range(n_sensors)}
    for cid in cal.sensors:
        rot, trans = transform_error(cal.matrix(cid), truth.matrix(cid))  # at the sensor itself
        assert rot < 0.5 and trans < 0.01, (cid, rot, trans)
    # The stage: floor-aligned like the truth's (y up, feet near 0).
    assert cal.stage is not None
    up_error = np.degrees(np.arccos(np.clip(cal.stage[1, :3] @ truth.stage[1, :3], -1, 1)))
    assert up_error < 2.0


def _zone_walk(x: float, z: tuple[float, float], at: float) -> list:
    """Walk a small loop in the overlap of two neighbouring corridor sensors."""
    return [
        walk_to((x - 0.35, z[0]), at=at),
        walk_to((x + 0.35, z[1]), at=at + 0.1),
        walk_to((x - 0.35, z[1]), at=at + 0.2),
        walk_to((x + 0.35, z[0]), at=at + 0.3),
    ]


def test_a_corridor_of_four_is_calibrated_through_chains() -> None:
    moves = _zone_walk(1.6, (2.6, 3.8), 0.0) + _zone_walk(4.8, (2.6, 3.8), 12.0) + _zone_walk(8.0, (2.6, 3.8), 24.0)
    dancer = Dancer(Choreography(moves, energy=1.0), start=(1.6, 3.2))
    scene = SimScene.corridor(4, 3.2, [dancer], seed=2, noise_m=0.015, outlier_rate=0.03)
    obs = scene_observations(scene, 36.0)
    cal, report = calibrate_observations(obs, Kabsch(), reference="sim0", stage=False)
    truth = scene.true_calibration("sim0")
    direct = {frozenset((e.source, e.target)) for e in report.edges}
    assert frozenset(("sim0", "sim3")) not in direct and frozenset(("sim0", "sim2")) not in direct
    assert cal.sensors["sim3"].via == ["sim1", "sim2"]
    assert cal.sensors["sim2"].via == ["sim1"]
    for cid in ("sim1", "sim2", "sim3"):
        rot, trans = transform_error(cal.matrix(cid), truth.matrix(cid), at=np.array([0.0, 0.0, 3.0]))
        assert rot < 0.5 and trans < 0.03, (cid, rot, trans)
