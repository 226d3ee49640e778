"""Live re-calibration comes back as good as the first calibration (issue 10): two sensors, one
bumped by 15° and 36 cm; 8 s later the fused error is within 1.5× of what it was before."""

from __future__ import annotations

import numpy as np
import pytest

from bodies import yaw_matrix
from calibration.test_live_recalibration import monitored
from kuatro.calibration.file import load_calibration

BUMP_AT = 10.0


def fused_error(frame, truth: np.ndarray) -> float:
    """Median distance (m) of the tracked fused joints to the nearest dancer's."""
    errors = []
    for pos, conf in zip(frame.positions, frame.confidence):
        ok = conf == 1.0
        if ok.any():
            d = np.linalg.norm(pos[None, ok] - truth[:, ok], axis=2)
            errors.append(d[np.argmin(d.mean(axis=1))])
    return float(np.median(np.concatenate(errors))) if errors else np.nan


@pytest.mark.slow
def test_after_a_bump_the_fused_error_comes_back_within_half_again(tmp_path):
    bump = yaw_matrix(15.0, (-0.36, 0.0, 0.0))
    scene, _, path, changes, _, pipeline = monitored(tmp_path, 2, bump, BUMP_AT)
    errors = []
    for frame in pipeline.frames(BUMP_AT + 9.0):
        errors.append((frame.t, fused_error(frame, scene.truth(frame.t))))
    t, e = np.array(errors).T
    before = np.nanmedian(e[(t > BUMP_AT - 6) & (t < BUMP_AT)])
    after = np.nanmedian(e[(t > BUMP_AT + 7.5) & (t < BUMP_AT + 8.5)])
    assert changes and all(c.client_id == "sim1" for c in changes)
    assert after / before <= 1.5, (before, after)
    # the saved matrix is the moved sensor's new pose
    truth = scene.true_calibration("sim0").matrix("sim1") @ bump
    saved = load_calibration(path).matrix("sim1")
    angle = np.degrees(np.arccos(np.clip((np.trace(saved[:3, :3].T @ truth[:3, :3]) - 1) / 2, -1, 1)))
    assert angle < 0.5 and np.linalg.norm(saved[:3, 3] - truth[:3, 3]) < 0.02, (angle, saved[:3, 3] - truth[:3, 3])
