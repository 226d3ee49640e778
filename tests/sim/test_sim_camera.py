"""Virtual sensors: camera transforms, the view, occlusion and the seeded faults."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.sim import Dancer, SensorFaults, SensorPose, SimScene
from kuatro.sim.camera import MIRROR, VirtualSensor, in_view
from kuatro.sim.choreography import Choreography, face, keep_still, walk_to
from kuatro.skeleton import JOINTS, TRACKED
from sim.sim_helpers import J, solo


def _run(scene: SimScene, client_id: str, t0: float, t1: float):
    """Observations of one sensor at 30 fps from t0 to t1 (a fresh tracker)."""
    index = scene.index(client_id)
    view = VirtualSensor(
        scene.pose(client_id), scene.faults, np.random.default_rng([scene.seed, index]), scene.n_dancers
    )
    out = []
    for t in np.arange(t0, t1, 1 / 30):
        out.append((view.observe(float(t), scene.truth(float(t)), scene.hand_states(float(t))), scene.truth(float(t))))
    return out


def _to_world(scene: SimScene, client_id: str, points: np.ndarray, reference: str) -> np.ndarray:
    m = scene.true_calibration(reference).output_matrix(client_id)
    return points @ m[:3, :3].T + m[:3, 3]


def test_kinect_axes():
    pose = SensorPose("k", position=(0.0, -3.0), height_m=1.0)  # looks along world +z
    cam = pose.to_camera(np.array([[0.0, 1.0, 0.0], [1.0, 1.0, -1.0], [0.0, 2.0, -3.0]]))
    np.testing.assert_allclose(cam[0], [0, 0, 3], atol=1e-12)  # +z out of the lens
    np.testing.assert_allclose(cam[1], [1, 0, 2], atol=1e-12)  # +x to the sensor's left
    np.testing.assert_allclose(cam[2], [0, 1, 0], atol=1e-12)  # +y up
    r = pose.rotation
    assert np.isclose(np.linalg.det(r), 1.0)  # right-handed: camera → world is rigid


def test_looking_at_aims_the_lens():
    pose = SensorPose.looking_at("k", (2.0, 2.0), (0.0, 0.0), height_m=1.4, target_height_m=0.9)
    cam = pose.to_camera(np.array([0.0, 0.9, 0.0]))
    np.testing.assert_allclose(cam[:2], 0.0, atol=1e-12)
    assert pose.pitch_deg < 0


@settings(max_examples=25, deadline=None)
@given(
    x=st.floats(-4, 4),
    z=st.floats(-4, 4),
    height=st.floats(0.6, 2.2),
    yaw_jitter=st.floats(-15, 15),
    pitch=st.floats(-20, 10),
    ref_yaw=st.floats(-180, 180),
)
def test_reported_joints_map_through_the_true_calibration_onto_the_truth(x, z, height, yaw_jitter, pitch, ref_yaw):
    if math.hypot(x, z) < 2.0:
        x, z = x + 2.5, z + 2.5
    aim = SensorPose.looking_at("k", (x, z), (0.0, 0.0), height_m=height)
    pose = SensorPose("k", (x, z), height, aim.yaw_deg + yaw_jitter, pitch)
    reference = SensorPose("ref", (0.0, -3.0), 1.2, ref_yaw, -5.0)
    dancer = Dancer(Choreography([keep_still(at=0.0, duration=10.0)], energy=0.0), 1.75, (0.0, 0.0))
    scene = SimScene([reference, pose], [dancer], seed=1, faults=SensorFaults.perfect(acquire_s=0.0))
    obs, truth = _run(scene, "k", 0.0, 0.1)[-1]
    reported = obs.confidence[0] > 0
    if obs.user_id[0] < 0:  # out of this sensor's view: nothing reported at all
        assert not reported.any()
        return
    world = _to_world(scene, "k", obs.positions[0][reported], "ref")
    np.testing.assert_allclose(world, truth[0][reported], atol=1e-9)


def test_noise_has_the_configured_size():
    scene = solo(
        [keep_still(at=0.0, duration=60.0)],
        energy=0.0,
        faults=SensorFaults(noise_m=0.015, outlier_rate=0.0, swap_rate_hz=0.0),
    )
    errors = []
    trunk = [J[n] for n in ("SpineBase", "SpineMid", "SpineShoulder", "Neck")]
    for obs, truth in _run(scene, "sim0", 0.0, 5.0):
        if obs.user_id[0] >= 0:
            ok = obs.confidence[0, trunk] == TRACKED
            world = _to_world(scene, "sim0", obs.positions[0, trunk][ok], "sim0")
            errors.append(world - truth[0, trunk][ok])
    err = np.concatenate(errors)
    assert 0.012 < err.std() < 0.018  # per axis


def test_outliers_are_rare_and_gross():
    scene = solo(
        [keep_still(at=0.0, duration=60.0)],
        energy=0.0,
        faults=SensorFaults(noise_m=0.005, outlier_rate=0.05, swap_rate_hz=0.0),
    )
    big = total = 0
    for obs, truth in _run(scene, "sim0", 0.0, 5.0):
        if obs.user_id[0] >= 0:
            ok = obs.confidence[0] == TRACKED
            err = np.linalg.norm(_to_world(scene, "sim0", obs.positions[0][ok], "sim0") - truth[0][ok], axis=1)
            big += int((err > 0.15).sum())
            total += int(ok.sum())
            assert err.max() < 0.6
    assert 0.03 < big / total < 0.07


def test_field_of_view_and_depth_range():
    pose = SensorPose("k", (0.0, 0.0), 1.0)
    f = SensorFaults()
    points = np.array(
        [
            [0.0, 1.0, 0.4],
            [0.0, 1.0, 0.6],
            [0.0, 1.0, 4.4],
            [0.0, 1.0, 4.6],  # depth 0.5–4.5 m
            [2.0 * math.tan(math.radians(34)), 1.0, 2.0],
            [2.0 * math.tan(math.radians(36)), 1.0, 2.0],  # ±35.3°
            [0.0, 1.0 + 2.0 * math.tan(math.radians(29)), 2.0],
            [0.0, 1.0 - 2.0 * math.tan(math.radians(31)), 2.0],
            [0.0, 1.0, -2.0],  # behind
        ]
    )
    assert in_view(pose, f, points).tolist() == [False, True, True, False, True, False, True, False, False]


def test_a_dancer_out_of_range_is_not_tracked_and_one_walking_in_is():
    dancer = Dancer(Choreography([walk_to((0.0, 2.5), at=1.0, speed=1.0)]), 1.75, (0.0, 6.0), 180.0)
    scene = SimScene([SensorPose("k", (0.0, 0.0), 1.2)], [dancer], faults=SensorFaults.perfect())
    frames = _run(scene, "k", 0.0, 6.0)
    ids = np.array([obs.user_id[0] for obs, _ in frames])
    assert (ids[:30] == -1).all() and ids[-1] >= 0
    first = int(np.argmax(ids >= 0))
    assert frames[first][0].new == [0]


def test_facing_away_hides_limbs_and_swaps_sides():
    faults = SensorFaults(swap_rate_hz=2.0, outlier_rate=0.0, lost_limb_rate=0.5)
    towards = solo([keep_still(at=0.0, duration=99.0)], faults=faults, n_sensors=1)
    away = SimScene.around(
        1,
        dancers=[Dancer(Choreography([keep_still(at=0.0, duration=99.0)]), 1.75, (0.0, 0.0), 0.0)],
        seed=5,
        faults=faults,
    )
    front = _run(towards, "sim0", 0.0, 10.0)[15:]
    back = _run(away, "sim0", 0.0, 10.0)[15:]
    assert all(obs.facing[0] > 0.8 for obs, _ in front) and all(obs.facing[0] < -0.8 for obs, _ in back)
    assert not any(obs.swapped[0] for obs, _ in front)
    assert 0.1 < np.mean([obs.swapped[0] for obs, _ in back]) < 0.9
    hidden_front = np.mean([(obs.confidence[0] < 1).mean() for obs, _ in front])
    hidden_back = np.mean([(obs.confidence[0] < 1).mean() for obs, _ in back])
    assert hidden_back > hidden_front + 0.05
    # While swapped, the left elbow is reported where the right one is.
    obs, truth = next((o, t) for o, t in back if o.swapped[0] and o.confidence[0, J["ElbowLeft"]] == 1)
    world = _to_world(away, "sim0", obs.positions[0], "sim0")
    assert np.linalg.norm(world[J["ElbowLeft"]] - truth[0, J["ElbowRight"]]) < 0.1
    assert JOINTS[MIRROR[J["ElbowLeft"]]] == "ElbowRight" and JOINTS[MIRROR[J["Head"]]] == "Head"


def test_another_body_in_front_hides_joints():
    still = Choreography([keep_still(at=0.0, duration=99.0)])
    dancers = [Dancer(still, 1.8, (0.0, 1.0), 180.0), Dancer(still, 1.7, (0.0, 2.2), 180.0)]
    scene = SimScene([SensorPose("k", (0.0, -1.0), 1.2)], dancers, faults=SensorFaults.perfect())
    obs, _ = _run(scene, "k", 0.0, 1.0)[-1]
    assert obs.user_id[0] >= 0 and obs.user_id[1] < 0  # the one behind is hidden behind the first
    assert (obs.confidence[0] == 1).mean() > 0.8


def test_user_ids_rotate_and_a_returning_body_gets_another():
    dancer = Dancer(
        Choreography(
            [
                face(at=1.0, heading_deg=0.0),
                walk_to((0.0, 8.0), at=1.0, speed=1.5),
                walk_to((0.0, 2.0), at=8.0, speed=1.5),
            ]
        ),
        1.75,
        (0.0, 2.0),
        180.0,
    )
    scene = SimScene([SensorPose("k", (0.0, 0.0), 1.2)], [dancer], faults=SensorFaults.perfect())
    frames = _run(scene, "k", 0.0, 16.0)
    new = [obs.user_id[0] for obs, _ in frames if obs.new]
    lost = [uid for obs, _ in frames for uid in obs.lost]
    assert new == [0, 1] and lost == [0]
    assert all(0 <= uid <= 5 for uid in new)
