"""The identity assignment skipped while it is stable (issue 10) changes nothing: a busy
simulated scene gives the same ids, people and skeletons as assigning every step."""

from __future__ import annotations

import numpy as np

from conftest import step_side_by_side
from kuatro.fusion.core import FusionCore
from kuatro.sim import SimScene


def test_skipping_the_stable_assignment_changes_nothing():
    scene = SimScene.around(6, 3.0, 5, seed=7)
    shortcut, full = FusionCore(scene.true_calibration("sim0")), FusionCore(scene.true_calibration("sim0"))
    full.identity._unchanged = lambda *args: False  # always assign
    taken = 0
    original = shortcut.identity._unchanged

    def counted(*args):
        nonlocal taken
        result = original(*args)
        taken += result
        return result

    shortcut.identity._unchanged = counted
    for a, b in step_side_by_side(scene, (shortcut, full), 150):
        np.testing.assert_array_equal(a.user_ids, b.user_ids)
        assert a.new_users == b.new_users and a.lost_users == b.lost_users
        np.testing.assert_allclose(a.positions, b.positions, rtol=1e-12, atol=1e-12)
        assert shortcut.identity.assignment == full.identity.assignment
    assert len(a) == 5
    assert taken > 75  # the shortcut was taken most of the time


def test_assigning_only_the_sensors_that_changed_changes_nothing():
    """When a track appears, only its sensor goes through the assignment; the others keep theirs
    when it would come out as it is (issue 10): the same ids, people and skeletons as assigning
    every sensor of every step, with the compiled test and with numpy."""
    scene = SimScene.around(8, 3.0, 6, seed=1)
    for compiled in (True, False):
        partial = FusionCore(scene.true_calibration("sim0"), compiled=compiled)
        full = FusionCore(scene.true_calibration("sim0"), compiled=compiled)
        full.identity._unchanged = lambda *args: False
        full.identity._sensors_steady = lambda centres, order, starts, s, *args: s  # none holds
        calls = {partial: 0, full: 0}
        for core in calls:

            def counted(cost, core=core, assign=core.identity._assign, calls=calls):
                calls[core] += 1
                return assign(cost)

            core.identity._assign = counted
        for a, b in step_side_by_side(scene, (partial, full), 180):
            np.testing.assert_array_equal(a.user_ids, b.user_ids)
            assert a.new_users == b.new_users and a.lost_users == b.lost_users
            np.testing.assert_allclose(a.positions, b.positions, rtol=1e-12, atol=1e-12)
            assert partial.identity.assignment == full.identity.assignment
        assert len(a) == 6
        assert 0 < calls[partial] < calls[full] / 4  # some sensors were assigned, most kept theirs
