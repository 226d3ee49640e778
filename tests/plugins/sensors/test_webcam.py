"""The webcam and video sensors: the 33 → 25 mapping of SPEC §10, placement in camera space
against the simulator's truth (one camera, then calibration and fusion of three), the sensor's
errors without a camera or MediaPipe, and MediaPipe itself on a real photograph."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.calibration.session import calibrate_takes
from kuatro.clock import VirtualClock
from kuatro.errors import ConfigError, SensorUnavailable
from kuatro.plugins.sensors.blazepose import LM, MAP, Intrinsics, Placement, landmarks_to_joints, place_landmarks
from kuatro.plugins.sensors.webcam import VideoSensor, WebcamSensor
from kuatro.plugins.sensors.webcam_sim import (
    calibration_error,
    camera_joint_error,
    fused_joint_error,
    run_webcams,
    write_take,
)
from kuatro.registry import load_plugins
from kuatro.sim import SimScene
from kuatro.sim.pinhole import PinholeCamera
from kuatro.skeleton import BONES, JOINT_INDEX, JOINTS

J = JOINT_INDEX
HAVE_MEDIAPIPE = importlib.util.find_spec("mediapipe") is not None and importlib.util.find_spec("cv2") is not None


def test_the_landmark_table_is_spec_10():
    pts = np.random.default_rng(0).normal(size=(33, 3))
    vis = np.linspace(0.2, 1.0, 33)
    joints, conf = landmarks_to_joints(pts, vis)
    mid = lambda a, b: (pts[LM[a]] + pts[LM[b]]) / 2  # noqa: E731
    assert np.allclose(joints[J["SpineBase"]], mid("left_hip", "right_hip"))
    assert np.allclose(joints[J["SpineShoulder"]], mid("left_shoulder", "right_shoulder"))
    assert np.allclose(joints[J["Head"]], mid("left_ear", "right_ear"))
    for side, s in (("Left", "left"), ("Right", "right")):
        hand = (pts[LM[f"{s}_wrist"]] + pts[LM[f"{s}_index"]] + pts[LM[f"{s}_pinky"]]) / 3
        assert np.allclose(joints[J["Hand" + side]], hand)
        assert np.allclose(joints[J["HandTip" + side]], pts[LM[f"{s}_index"]])
        assert np.allclose(joints[J["Thumb" + side]], pts[LM[f"{s}_thumb"]])
        assert np.allclose(joints[J["Foot" + side]], pts[LM[f"{s}_foot_index"]])
        for joint in ("Shoulder", "Elbow", "Wrist", "Hip", "Knee", "Ankle"):
            assert np.allclose(joints[J[joint + side]], pts[LM[f"{s}_{joint.lower()}"]])
            assert conf[J[joint + side]] == vis[LM[f"{s}_{joint.lower()}"]]
    # SpineMid between the hips and the shoulders, Neck between the shoulders and the head.
    for joint, lo, hi in (("SpineMid", "SpineBase", "SpineShoulder"), ("Neck", "SpineShoulder", "Head")):
        f = np.dot(joints[J[joint]] - joints[J[lo]], joints[J[hi]] - joints[J[lo]]) / np.sum(
            (joints[J[hi]] - joints[J[lo]]) ** 2
        )
        assert 0.2 < f < 0.8
    assert conf[J["HandLeft"]] == min(vis[LM["left_wrist"]], vis[LM["left_index"]], vis[LM["left_pinky"]])
    assert MAP.shape == (25, 33)


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-0.8, 0.8),
    y=st.floats(-0.4, 0.4),
    z=st.floats(1.5, 6.0),
    yaw=st.floats(-0.5, 0.5),
    hfov=st.floats(40, 90),
)
def test_placement_recovers_an_exact_projection(x, y, z, yaw, hfov):
    """Noise-free landmarks of a body at a known place come back where they were."""
    scene = SimScene.around(1, radius_m=3.0, dancers=1, seed=4)
    body = scene.truth(0.0)[0]
    from kuatro.sim.pinhole import landmarks_from_joints

    lm = landmarks_from_joints(body[None])[0] - body[J["SpineBase"]]
    c, s = np.cos(yaw), np.sin(yaw)
    cam = lm @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T + np.array([x, y, z])  # SPEC §1 axes
    k = Intrinsics.from_hfov(640, 480, hfov)
    px = np.stack([k.cx - k.fx * cam[:, 0] / cam[:, 2], k.cy - k.fy * cam[:, 1] / cam[:, 2]], -1)
    cv = cam * np.array([-1, -1, 1])
    world = cv - (cv[LM["left_hip"]] + cv[LM["right_hip"]]) / 2
    placed, scale = place_landmarks(px, world, np.ones(33), k, Placement(rotation_prior=1e-6))
    assert scale == pytest.approx(1.0)
    assert np.abs(placed - cam).max() < 2e-3


@pytest.fixture(scope="module")
def three_webcams(tmp_path_factory):
    """Three simulated webcams round one dancer, told their height and tilt (feet on the floor),
    with MediaPipe's size wrong by 8 %."""
    scene = SimScene.around(3, radius_m=3.0, dancers=1, seed=2)
    cameras = [PinholeCamera(pose, size_error=0.08) for pose in scene.poses]
    run = run_webcams(scene, cameras, 8.0, floor=True)
    take = write_take(run, tmp_path_factory.mktemp("webcams") / "walk.take.jsonl")
    return scene, run, take


def test_each_webcam_places_the_dancer_in_its_camera_space(three_webcams):
    scene, run, _ = three_webcams
    for cid in run.frames:
        err = camera_joint_error(run, cid)
        assert np.isfinite(err).all(axis=1).mean() > 0.95, cid  # the dancer is found in every frame
        assert np.nanmedian(err) < 0.06, (cid, np.nanmedian(err))


def test_without_the_floor_a_wrong_size_is_a_wrong_depth():
    """The floor is what corrects MediaPipe's size: without it an 8 % size error stays."""
    scene = SimScene.around(1, radius_m=3.0, dancers=1, seed=2)
    cam = [PinholeCamera(scene.poses[0], size_error=0.08)]
    told = np.nanmedian(camera_joint_error(run_webcams(scene, cam, 2.0, floor=True), "sim0"))
    untold = np.nanmedian(camera_joint_error(run_webcams(scene, cam, 2.0), "sim0"))
    height = np.nanmedian(
        camera_joint_error(run_webcams(scene, cam, 2.0, person_height_m=scene.bodies[0].height_m), "sim0")
    )
    assert told < 0.06 and height < 0.06 and untold > 0.12, (told, height, untold)


def test_calibrate_then_fuse_three_webcams(three_webcams):
    scene, run, take = three_webcams
    cal, _ = calibrate_takes([take], load_plugins().calibration("kabsch"), reference="sim0")
    truth = scene.true_calibration("sim0")
    for cid in ("sim1", "sim2"):
        angle, offset = calibration_error(cal, truth, cid)
        assert angle < 1.0 and offset < 0.05, (cid, angle, offset)
    one = np.nanmean(fused_joint_error(run, cal, "sim0", ["sim0"]))
    three = np.nanmean(fused_joint_error(run, cal, "sim0", ["sim0", "sim1", "sim2"]))
    assert three < one and three < 0.04, (one, three)


def test_video_needs_an_existing_file_and_parses_its_options(tmp_path):
    with pytest.raises(ConfigError, match="needs a file"):
        VideoSensor(None)
    with pytest.raises(ConfigError, match="no such file"):
        VideoSensor(str(tmp_path / "none.mp4"))
    clip = tmp_path / "a,b.jpg"
    clip.write_bytes(b"x")
    s = VideoSensor(f"{clip},fps=10,loop=1,hfov_deg=70")
    assert s.path == clip and s.options.fps == 10 and s.options.loop and s.options.hfov_deg == 70


def test_webcam_without_a_camera_says_so_in_one_line():
    if not HAVE_MEDIAPIPE:
        with pytest.raises(SensorUnavailable, match=r"pip install 'kuatro\[webcam\]'"):
            next(WebcamSensor("device=7").frames(VirtualClock(0.0)))
        return
    if any(Path("/dev").glob("video*")):
        pytest.skip("this machine has a camera device")
    sensor = WebcamSensor("device=7")
    assert sensor.client_id == "webcam7"
    with pytest.raises(SensorUnavailable, match="^webcam: no camera at device 7$"):
        next(sensor.frames(VirtualClock(0.0)))
    sensor.close()


def test_the_cli_fails_cleanly_without_a_camera():
    if any(Path("/dev").glob("video*")):
        pytest.skip("this machine has a camera device")
    p = subprocess.run(
        [sys.executable, "-m", "kuatro", "client", "--sensor", "webcam", "--server", "127.0.0.1:9"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2
    lines = [line for line in p.stderr.splitlines() if "error" in line]
    assert len(lines) == 1 and ("no camera at device 0" in lines[0] or "kuatro[webcam]" in lines[0]), p.stderr


# ------------------------------------------------------------------ MediaPipe on a real photo

CACHE = Path(os.environ.get("KUATRO_TEST_CACHE", Path.home() / ".cache" / "kuatro-tests"))
MESSI = CACHE / "messi5.jpg"


def fetch_messi() -> Path | None:
    """messi5.jpg from Debian's opencv-doc, fetched into a cache outside the repository (its
    licence does not allow committing it). None when it cannot be had."""
    if MESSI.is_file():
        return MESSI
    if shutil.which("apt-get") is None or shutil.which("dpkg-deb") is None:
        return None
    CACHE.mkdir(parents=True, exist_ok=True)
    try:
        subprocess.run(["apt-get", "download", "opencv-doc"], cwd=CACHE, check=True, capture_output=True, timeout=300)
        deb = sorted(CACHE.glob("opencv-doc_*.deb"))[-1]
        member = "./usr/share/doc/opencv-doc/examples/data/messi5.jpg"
        tar = subprocess.run(
            ["dpkg-deb", "--fsys-tarfile", str(deb)], check=True, capture_output=True, timeout=300
        ).stdout
        MESSI.write_bytes(
            subprocess.run(["tar", "-x", "-O", member], input=tar, check=True, capture_output=True, timeout=60).stdout
        )
        deb.unlink()
    except (subprocess.SubprocessError, OSError, IndexError):
        return None
    return MESSI if MESSI.is_file() else None


@pytest.mark.skipif(not HAVE_MEDIAPIPE, reason="MediaPipe/OpenCV not installed: pip install 'kuatro[webcam]'")
def test_mediapipe_finds_a_standing_person_in_a_real_photo():
    photo = fetch_messi()
    if photo is None:
        pytest.skip(
            "messi5.jpg (Debian opencv-doc) could not be fetched; .ci/run fetches it into ~/.cache/kuatro-tests"
        )
    import cv2

    from kuatro.plugins.sensors.webcam import MediaPipePose

    sensor = VideoSensor(str(photo), {"fps": 10})
    try:
        frames = [f for _, f in zip(range(6), sensor.frames(VirtualClock(0.0)))]
    finally:
        sensor.close()
    body = next(f for f in frames if len(f))
    pos, conf = body.positions[0], body.confidence[0]
    assert np.isfinite(pos).all() and (conf > 0.3).mean() > 0.8
    # Standing: head over the hips over the ankles (SPEC §1: +y up).
    assert pos[J["Head"], 1] > pos[J["SpineBase"], 1] + 0.3 > pos[J["AnkleLeft"], 1] + 0.3
    # Plausible bones for an adult (metres).
    for a, b, lo, hi in (
        ("ShoulderLeft", "ElbowLeft", 0.15, 0.45),
        ("HipLeft", "KneeLeft", 0.25, 0.6),
        ("KneeRight", "AnkleRight", 0.25, 0.6),
        ("ShoulderLeft", "ShoulderRight", 0.2, 0.55),
    ):
        length = np.linalg.norm(pos[J[a]] - pos[J[b]])
        assert lo < length < hi, (a, b, length)
    assert all(np.linalg.norm(pos[i] - pos[j]) < 0.8 for i, j in BONES), "a bone longer than 0.8 m"
    # The depth fits the image: the skeleton projects back onto MediaPipe's own landmarks, on
    # the same side of the image (SPEC §1: +x is the camera's left, the image's left).
    rgb = cv2.cvtColor(cv2.imread(str(photo)), cv2.COLOR_BGR2RGB)
    found = MediaPipePose("test", video=False)(rgb)
    assert found is not None
    h, w = rgb.shape[:2]
    k = Intrinsics.from_hfov(w, h, 60.0)
    u = k.cx - k.fx * pos[:, 0] / pos[:, 2]
    hips_u = (found.image[LM["left_hip"], 0] + found.image[LM["right_hip"], 0]) / 2 * w
    assert abs(u[J["SpineBase"]] - hips_u) < 0.05 * w
    assert (pos[J["SpineBase"], 0] > 0) == (hips_u < w / 2)
    assert 1.0 < pos[J["SpineBase"], 2] < 8.0
    assert JOINTS[int(np.argmax(pos[:, 1]))] in (
        "Head",
        "HandTipRight",
        "HandTipLeft",
        "HandRight",
        "HandLeft",
        "WristRight",
        "WristLeft",
        "Neck",
    )


@pytest.mark.skipif(not HAVE_MEDIAPIPE, reason="MediaPipe/OpenCV not installed: pip install 'kuatro[webcam]'")
def test_video_keeps_the_sensor_contract(tmp_path):
    import cv2

    from kuatro.testing import check_sensor

    still = tmp_path / "empty-room.png"
    cv2.imwrite(str(still), np.full((120, 160, 3), 90, dtype=np.uint8))
    check_sensor(VideoSensor, str(still), {"fps": 5})
