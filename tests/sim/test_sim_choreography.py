"""Choreography moves have the effect they promise, and blend in and out without jumps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kuatro.clock import VirtualClock
from kuatro.sim import Dancer, SensorFaults, SimScene, scene_sensors
from kuatro.sim.choreography import (
    Choreography,
    enter,
    face,
    free_dance,
    hand_state,
    keep_still,
    kick,
    leave,
    raise_hand,
    spin,
    squat,
    turn_head,
    walk_to,
    wander,
)
from kuatro.skeleton import HandState
from kuatro.wire.protocol import Joints, parse_client_message
from sim.sim_helpers import J, solo, trajectory


def test_raised_hand_ends_well_above_the_head():
    scene = solo([raise_hand("left", at=2.0, hold=2.0)])
    j = scene.truth(3.5)[0]
    assert j[J["HandLeft"], 1] > j[J["Head"], 1] + 0.25
    assert j[J["HandRight"], 1] < j[J["Head"], 1]
    before, after = scene.truth(1.9)[0], scene.truth(6.0)[0]
    assert before[J["HandLeft"], 1] < before[J["Head"], 1] and after[J["HandLeft"], 1] < after[J["Head"], 1]


def test_both_hands():
    j = solo([raise_hand("both", at=1.0, hold=1.0)]).truth(2.0)[0]
    assert min(j[J["HandLeft"], 1], j[J["HandRight"], 1]) > j[J["Head"], 1] + 0.25


def test_kick_is_fast_and_high():
    scene = solo([kick("right", at=3.0)])
    ts, joints = trajectory(scene, 2.5, 4.5)
    foot = joints[:, 0, J["FootRight"]]
    speed = np.linalg.norm(np.diff(foot, axis=0), axis=1) * 30
    assert speed.max() > 2.0
    assert foot[:, 1].max() > 0.5
    assert joints[:, 0, J["FootLeft"], 1].max() < 0.06  # the other foot stays down
    assert foot[-1, 1] < 0.06  # and the kicking foot comes back down


@pytest.mark.parametrize("yaw, sign", [(60, 1), (-60, -1)])
def test_head_turn_moves_the_head_point_sideways(yaw, sign):
    scene = solo([turn_head(at=2.0, yaw_deg=yaw, hold=2.0)], energy=0.0)

    def head_offset(t: float) -> float:
        j = scene.truth(t)[0]
        axis = j[J["ShoulderLeft"]] - j[J["ShoulderRight"]]
        return float((j[J["Head"]] - j[J["Neck"]]) @ axis / np.linalg.norm(axis))

    assert abs(head_offset(1.5)) < 0.01
    assert sign * head_offset(3.0) > 0.06  # + when looking to the dancer's left
    assert abs(head_offset(5.5)) < 0.01


def test_squat_lowers_the_pelvis():
    scene = solo([squat(at=1.0, depth_m=0.3, hold=1.0)], energy=0.0)
    standing, low = scene.truth(0.5)[0], scene.truth(2.2)[0]
    assert standing[J["SpineBase"], 1] - low[J["SpineBase"], 1] > 0.25
    assert low[[J["FootLeft"], J["FootRight"]], 1].max() < 0.06


def test_walk_to_arrives_and_faces():
    scene = solo([walk_to((1.0, 1.5), at=1.0, speed=0.8, face_deg=90)])
    j = scene.truth(12.0)[0]
    np.testing.assert_allclose(j[J["SpineBase"], [0, 2]], (1.0, 1.5), atol=0.1)
    assert abs(math.remainder(scene.headings(12.0)[0] - math.pi / 2, 2 * math.pi)) < 0.05
    ts, joints = trajectory(scene, 0.0, 12.0)
    speed = np.linalg.norm(np.diff(joints[:, 0, J["SpineBase"], [0, 2]], axis=0), axis=1) * 30
    assert 0.7 < speed.max() < 0.9


def test_spin_turns_all_the_way_round():
    scene = solo([spin(at=1.0, turns=1.0, duration_s=2.0)], energy=0.0)
    h0, mid, h1 = scene.headings(0.5)[0], scene.headings(2.0)[0], scene.headings(3.5)[0]
    assert math.isclose(h1 - h0, 2 * math.pi, abs_tol=1e-9)
    assert abs(math.remainder(mid - h0 - math.pi, 2 * math.pi)) < 0.2


def test_moves_queue_one_after_another():
    scene = solo([walk_to((2.0, 0.0), at=1.0), walk_to((2.0, 2.0), at=1.5), face(at=2.0, heading_deg=0)])
    j = scene.truth(20.0)[0]
    np.testing.assert_allclose(j[J["SpineBase"], [0, 2]], (2.0, 2.0), atol=0.1)
    assert abs(math.remainder(scene.headings(20.0)[0], 2 * math.pi)) < 0.05


def test_hand_states_over_time():
    scene = solo([hand_state("right", "closed", at=2.0, hold=1.0), hand_state("both", "lasso", at=5.0, hold=1.0)])
    assert scene.hand_states(1.0).tolist() == [[HandState.OPEN, HandState.OPEN]]
    assert scene.hand_states(2.5).tolist() == [[HandState.OPEN, HandState.CLOSED]]
    assert scene.hand_states(5.5).tolist() == [[HandState.LASSO, HandState.LASSO]]
    assert scene.hand_states(7.0).tolist() == [[HandState.OPEN, HandState.OPEN]]
    # A closed hand curls its fingers: the tip comes closer to the wrist.
    tip = [
        np.linalg.norm(scene.truth(t)[0, J["HandTipRight"]] - scene.truth(t)[0, J["WristRight"]]) for t in (1.0, 2.5)
    ]
    assert tip[1] < tip[0] - 0.03


def test_keep_still_stops_the_idle_dance():
    scene = solo([keep_still(at=2.0, duration=4.0), free_dance(at=8.0, duration=5.0)])
    _, still = trajectory(scene, 3.0, 5.5)
    _, dancing = trajectory(scene, 9.5, 12.0)
    still_speed = np.linalg.norm(np.diff(still, axis=0), axis=-1).max() * 30
    dancing_speed = np.linalg.norm(np.diff(dancing, axis=0), axis=-1).max() * 30
    assert still_speed < 1e-9 < 0.3 < dancing_speed


def test_moves_blend_without_jumps():
    scene = solo(
        [
            raise_hand("right", at=1.0, hold=0.5),
            kick("left", at=2.5),
            turn_head(at=3.0, yaw_deg=-70),
            squat(at=4.0),
            hand_state("left", "closed", at=4.5),
            spin(at=6.0),
            walk_to((1, 1), at=7.0),
        ]
    )
    _, joints = trajectory(scene, 0.0, 15.0)
    step = np.linalg.norm(np.diff(joints, axis=0), axis=-1)
    assert step.max() < 0.25  # < 7.5 m/s anywhere


def _tracked_by(scene: SimScene, t_end: float) -> np.ndarray:
    """For every sensor and frame up to ``t_end``: does it report the dancer? ``(sensors, frames)``"""
    rows = []
    for sensor in scene_sensors(scene, duration_s=t_end):
        seen = []
        for capture in sensor.captures(VirtualClock(0.0)):
            records = [parse_client_message(a, args) for a, args in capture.messages]
            seen.append(any(isinstance(r, Joints) for r in records))
        rows.append(seen[: int(t_end * 30) - 1])
    return np.array(rows)


def test_leave_goes_out_of_every_view_and_enter_comes_back():
    scene = solo([leave(at=2.0), enter(at=14.0)], faults=SensorFaults.perfect())
    seen = _tracked_by(scene, 26.0).any(axis=0)
    t = np.arange(seen.size) / 30
    assert seen[(t > 0.5) & (t < 2.0)].all()  # after the tracker has acquired her
    gone = seen[(t > 10.0) & (t < 14.0)]
    assert gone.size and not gone.any()
    assert seen[t > 24.0].all()
    # back where she left from
    np.testing.assert_allclose(scene.truth(25.0)[0, J["SpineBase"], [0, 2]], (0.0, 0.0), atol=0.1)


def test_a_score_that_begins_with_enter_begins_outside():
    scene = solo([enter(at=3.0, to=(0.5, 0.0))], faults=SensorFaults.perfect())
    seen = _tracked_by(scene, 15.0).any(axis=0)
    t = np.arange(seen.size) / 30
    assert not seen[t < 3.0].any()
    assert seen[t > 13.0].all()


def test_default_is_a_free_dance_that_wanders():
    scene = SimScene.around(3, dancers=1, seed=8)
    ts, joints = trajectory(scene, 0.0, 120.0, fps=5)
    pelvis = joints[:, 0, J["SpineBase"]]
    assert np.ptp(pelvis[:, 0]) > 0.8 and np.ptp(pelvis[:, 2]) > 0.8  # it goes places
    assert (np.hypot(pelvis[:, 0], pelvis[:, 2]) < 0.35 * 3.0 + 0.3).all()  # within the area
    hands_up = (joints[:, 0, [J["HandLeft"], J["HandRight"]], 1] > joints[:, 0, [J["Head"]], 1]).any()
    assert hands_up  # arm movements, some of them big


def test_wander_inside_a_score():
    scene = solo([wander(at=1.0, duration=30.0, seed=3), walk_to((0.0, 0.0), at=31.0)])
    assert np.ptp(trajectory(scene, 0.0, 30.0, fps=2)[1][:, 0, J["SpineBase"], 0]) > 0.3
    np.testing.assert_allclose(scene.truth(60.0)[0, J["SpineBase"], [0, 2]], (0, 0), atol=0.1)


def test_end_s_and_outside_start():
    score = Choreography([raise_hand("left", at=5.0, hold=2.0), kick("right", at=12.0)])
    assert score.end_s == pytest.approx(12.9)
    assert not score.starts_outside
    assert Choreography([enter(at=1.0)]).starts_outside


@pytest.mark.parametrize(
    "make",
    [
        lambda: raise_hand("middle", at=1.0),
        lambda: kick("left", at=1.0, height_m=3.0),
        lambda: turn_head(at=1.0, yaw_deg=170),
        lambda: hand_state("left", "fist", at=1.0),
        lambda: walk_to((1.0, 1.0), at=1.0, speed=9.0),
        lambda: keep_still(at=float("nan")),
        lambda: squat(at=1.0, depth_m=1.0),
    ],
)
def test_bad_moves_say_what_is_wrong(make):
    with pytest.raises(ValueError):
        make()


@pytest.mark.parametrize("layout", ["around", "corridor"])
def test_free_dancers_keep_out_of_each_others_way(layout):
    scene = getattr(SimScene, layout)(3, dancers=[Dancer(), Dancer(), Dancer()], seed=1)
    _, joints = trajectory(scene, 0.0, 300.0, fps=4)
    pelvis = joints[:, :, J["SpineBase"], :][..., [0, 2]]
    gaps = [np.linalg.norm(pelvis[:, i] - pelvis[:, k], axis=-1).min() for i, k in ((0, 1), (0, 2), (1, 2))]
    assert min(gaps) > 0.3  # torsos never pass through each other
