"""The kinematic body: exact bone lengths, adult proportions, feet on the floor, smooth motion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.sim import Dancer, SimScene
from kuatro.sim.body import BONE_RATIOS, Body, bone_lengths, euler_zxy, rot_x, rot_y, rot_z
from kuatro.sim.choreography import walk_to
from sim.sim_helpers import J, solo, trajectory


def test_bone_lengths_stay_constant_while_dancing_freely():
    scene = SimScene.around(2, dancers=3, seed=11)
    _, joints = trajectory(scene, 0.0, 60.0, fps=10)
    lengths = bone_lengths(joints)  # (frames, dancers, 24)
    assert np.ptp(lengths, axis=0).max() < 1e-9
    for i, body in enumerate(scene.bodies):
        np.testing.assert_allclose(lengths[0, i], BONE_RATIOS * body.height_m, atol=1e-9)


def test_standing_adult_proportions():
    scene = SimScene.around(1, dancers=[Dancer(height_m=1.80, start=(0.0, 0.0))], seed=0)
    j = scene.truth(0.0)[0]
    assert 0.90 * 1.80 < j[J["Head"], 1] < 0.96 * 1.80  # the head joint is the head's centre
    assert 0.50 * 1.80 < j[J["SpineBase"], 1] < 0.56 * 1.80
    assert 0.3 < np.linalg.norm(j[J["ShoulderLeft"]] - j[J["ShoulderRight"]]) < 0.4
    for foot in ("FootLeft", "FootRight"):
        assert 0.0 <= j[J[foot], 1] < 0.06


def test_taller_dancers_have_longer_bones():
    assert (Body(1.9).lengths > Body(1.6).lengths).all()


def test_feet_stay_on_the_floor_when_walking():
    scene = solo([walk_to((2.0, 0.0), at=1.0, speed=1.0), walk_to((-1.0, 1.0), at=6.0, speed=0.6)])
    ts, joints = trajectory(scene, 0.0, 20.0)
    feet_y = joints[:, 0, [J["FootLeft"], J["FootRight"]], 1]
    ankles_y = joints[:, 0, [J["AnkleLeft"], J["AnkleRight"]], 1]
    assert feet_y.min() > 0.0 and ankles_y.min() > 0.05  # never through the floor
    assert feet_y.min(axis=1).max() < 0.06  # always one foot down
    # The pelvis moved 2 m and more, on foot: the feet took turns.
    walked = np.linalg.norm(np.diff(joints[:, 0, J["SpineBase"], [0, 2]], axis=0), axis=1).sum()
    assert walked > 4.0
    assert (feet_y.max(axis=0) > 0.08).all()  # both feet lifted at some point


def test_stance_foot_does_not_slide():
    scene = solo([walk_to((3.0, 0.0), at=0.5, speed=0.9)])
    ts, joints = trajectory(scene, 0.0, 8.0)
    foot = joints[:, 0, J["AnkleLeft"]]
    planted = foot[:, 1] < scene.bodies[0].ankle_height_m + 0.005
    speed = np.linalg.norm(np.diff(foot, axis=0), axis=1) * 30
    assert np.median(speed[planted[1:] & planted[:-1]]) < 0.05


def test_truth_is_a_pure_function_of_time():
    scene = SimScene.around(3, dancers=2, seed=4)
    ts = np.random.default_rng(0).uniform(-5, 300, size=50)
    forward = [scene.truth(float(t)) for t in ts]
    again = [scene.truth(float(t)) for t in ts[::-1]][::-1]
    np.testing.assert_array_equal(np.stack(forward), np.stack(again))
    rebuilt = SimScene.around(3, dancers=2, seed=4)
    np.testing.assert_array_equal(rebuilt.truth(float(ts[0])), forward[0])
    assert not np.array_equal(SimScene.around(3, dancers=2, seed=5).truth(float(ts[0])), forward[0])


def test_motion_is_smooth():
    scene = SimScene.around(3, dancers=2, seed=2)
    _, joints = trajectory(scene, 0.0, 120.0)
    speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1) * 30
    assert speed.max() < 9.0  # no jumps (a spinning hand tip is the fastest thing)
    acc = np.linalg.norm(np.diff(joints[:, :, J["SpineBase"]], 2, axis=0), axis=-1) * 900
    assert acc.max() < 25.0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_wandering_bodies_never_jump_between_frames(seed):
    # Sampled every 2 ms, far finer than any sensor: a walk's start and end, a foot's lift-off
    # and landing, a leg unlocking and a foot meeting the floor all move the joints continuously
    # and their velocities too (before: both arms 14–19 cm in one instant at the end of a walk,
    # knees 10 cm at a step; 90 m/s and 45,000 m/s² — what no estimator of a body can follow).
    scene = SimScene.around(4, 3.0, 3, seed)
    h = 0.002
    joints = scene.truth_many(np.arange(0.0, 8.0, h))  # (samples, dancers, 25, 3)
    velocity = np.diff(joints, axis=0) / h
    assert np.linalg.norm(velocity, axis=-1).max() < 7.0
    assert np.linalg.norm(np.diff(velocity, axis=0), axis=-1).max() / h < 1500.0


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-7, 7, allow_nan=False), min_size=3, max_size=3))
def test_euler_rotations_are_rotations(angles):
    a = np.array(angles)
    r = euler_zxy(a)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(r), 1.0)
    np.testing.assert_allclose(r, rot_z(a[0]) @ rot_x(a[1]) @ rot_y(a[2]), atol=1e-12)
