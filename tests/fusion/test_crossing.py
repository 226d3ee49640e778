"""Six dancers whose paths cross, four sensors, outliers on (``kuatro.sim.identity_trials``):
no identity switch and no duplicate person, with re-entry on as the commands have it."""

from __future__ import annotations

import numpy as np
import pytest

from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.fusion.identity import REENTER_S
from kuatro.server.pipeline import Pipeline
from kuatro.sim.identity_trials import CROSSING_S, Switches, crossing, ids_of_dancers
from kuatro.sim.sensor import scene_sensors


@pytest.mark.parametrize("seed", [0, 1])
def test_six_dancers_crossing_keep_their_ids(seed: int) -> None:
    scene = crossing(seed)
    assert scene.faults.outlier_rate > 0 and len(scene.poses) == 4
    core = FusionCore(scene.true_calibration(), reenter_s=REENTER_S)
    frames = list(Pipeline(core, scene_sensors(scene), VirtualClock(0.0), frame_hz=30.0).frames(CROSSING_S))
    # The paths do cross: every dancer is on the far side of the centre at some point.
    truth = scene.truth_many(np.arange(0.0, CROSSING_S, 0.25))[:, :, 0, :]  # (times, dancers, 3) SpineBase
    start = truth[0]
    far = np.einsum("tdk,dk->td", truth[..., [0, 2]], start[:, [0, 2]]) < -1.0
    assert far.any(axis=0).all()
    assert len(ids_of_dancers(scene, frames[-1])[0]) == 6
    counted = Switches().count(scene, frames)
    assert counted.frames > 300
    assert (counted.switches, counted.duplicates) == (0, 0)
    assert sorted(u for f in frames for u in f.new_users) == list(range(6))
