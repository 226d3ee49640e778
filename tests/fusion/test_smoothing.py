"""The One Euro filter on the fused output: less jitter when still, little lag when moving,
people and joints that come and go, and its settings from the installation file."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bodies import STANDING, joints
from kuatro.errors import ConfigError
from kuatro.fusion.core import FusionCore
from kuatro.fusion.smoothing import OneEuro, SmoothingSettings
from kuatro.server.installation import load_installation

DT = 1 / 30


def test_a_still_joint_loses_most_of_its_jitter():
    rng = np.random.default_rng(0)
    smoother = OneEuro()
    raw = STANDING[None] + rng.normal(0, 0.01, (300, 1, 25, 3))
    out = np.stack([smoother(k * DT, np.array([7]), raw[k]) for k in range(300)])
    jitter = lambda x: np.sqrt(np.mean(np.diff(x[30:], axis=0) ** 2))  # noqa: E731
    assert jitter(out) < 0.35 * jitter(raw)


def test_a_fast_joint_follows_with_little_lag():
    smoother = OneEuro()
    speed = 2.0  # m/s, a quick arm
    out = []
    for k in range(60):
        body = STANDING.copy()
        body[:, 0] += speed * k * DT
        out.append(smoother(k * DT, np.array([0]), body[None])[0])
    behind = STANDING[:, 0] + speed * 59 * DT - out[-1][:, 0]
    assert np.all(behind >= 0) and np.all(behind / speed < 0.02)  # under 20 ms behind


def test_people_and_joints_come_and_go():
    smoother = OneEuro()
    a, b = STANDING, STANDING + [1.0, 0, 0]
    out = smoother(0.0, np.array([1, 2]), np.stack([a, b]))
    np.testing.assert_array_equal(out, np.stack([a, b]))  # a first frame is taken as it is
    out = smoother(DT, np.array([2]), (b + 0.05)[None])  # 1 left; 2 is filtered, rows follow ids
    assert np.all(out[0][:, 0] > b[:, 0]) and np.all(out[0][:, 0] < b[:, 0] + 0.05)
    gone = (b + 0.05).copy()
    gone[3] = np.nan
    out = smoother(2 * DT, np.array([2, 1]), np.stack([gone, a + 0.5]))
    assert np.isnan(out[0][3]).all() and np.isfinite(np.delete(out[0], 3, axis=0)).all()
    np.testing.assert_array_equal(out[1], a + 0.5)  # 1 came back: a new start, not filtered
    out = smoother(3 * DT, np.array([2]), (b + 0.3)[None])
    np.testing.assert_array_equal(out[0][3], (b + 0.3)[3])  # the joint restarts where it is


@given(st.lists(st.floats(-2, 2), min_size=2, max_size=30), st.floats(0.1, 5), st.floats(0, 50))
def test_the_output_stays_within_the_range_of_the_input(xs, min_cutoff, beta):
    smoother = OneEuro(SmoothingSettings(min_cutoff=min_cutoff, beta=beta))
    for k, x in enumerate(xs):
        out = smoother(k * DT, np.array([0]), np.full((1, 25, 3), x))
        assert min(xs[: k + 1]) - 1e-9 <= out.min() and out.max() <= max(xs[: k + 1]) + 1e-9


def test_the_core_smooths_its_output_not_its_fusion():
    rng = np.random.default_rng(1)
    plain, smoothed = FusionCore(), FusionCore(smoothing=SmoothingSettings())
    for core in (plain, smoothed):
        core.receive("/registerDevice", ("k1", "test"), timetag=None, arrival_t=0.0)
    frames = {"plain": [], "smoothed": []}
    for k in range(90):
        body = STANDING + rng.normal(0, 0.01, STANDING.shape)
        for name, core in (("plain", plain), ("smoothed", smoothed)):
            core.receive(*joints("k1", 0, body), timetag=None, arrival_t=k * DT)
            frames[name].append(core.step(k * DT).positions[0])
    jitter = {name: np.sqrt(np.mean(np.diff(np.stack(f)[30:], axis=0) ** 2)) for name, f in frames.items()}
    assert jitter["smoothed"] < 0.5 * jitter["plain"]
    # identity and fusion carry on from the fused skeleton, not the smoothed one
    np.testing.assert_array_equal(smoothed._previous[0], plain._previous[0])


def test_settings_from_the_installation_file(tmp_path: Path):
    path = tmp_path / "room.yaml"
    path.write_text("grace_s: 1.0\nsmoothing: {min_cutoff: 0.8, beta: 4}\n")
    assert load_installation(path).smoothing == SmoothingSettings(min_cutoff=0.8, beta=4.0, d_cutoff=1.0)
    path.write_text("grace_s: 1.0\n")
    assert load_installation(path).smoothing is None
    for text, message in [
        ("smoothing: {min_cutoff: 0}\n", r"room.yaml:1: smoothing: min_cutoff: expected a positive number"),
        ("\nsmoothing: {beta: fast}\n", r"room.yaml:2: smoothing: beta: expected a number ≥ 0, got 'fast'"),
        ("smoothing: {mincutoff: 1}\n", r"room.yaml:1: smoothing: unknown setting 'mincutoff'"),
        ("smoothing: 3\n", r"room.yaml:1: smoothing: expected a mapping"),
    ]:
        path.write_text(text)
        with pytest.raises(ConfigError, match=message):
            load_installation(path)


def test_kuatro_server_builds_its_core_with_the_file_s_smoothing(tmp_path: Path):
    from kuatro.commands.server import build_server
    from kuatro.registry import load_plugins

    path = tmp_path / "room.yaml"
    path.write_text("listen: 127.0.0.1:0\nsmoothing: {beta: 3}\n")
    args = argparse.Namespace(
        config=str(path),
        listen=None,
        calibration=None,
        grace=None,
        recalibrate=None,
        view=[],
        debug=True,
        duration=None,
    )
    server, _ = build_server(args, load_plugins(entry_points=False))
    try:
        assert server.core.smoother is not None and server.core.smoother.settings.beta == 3.0
    finally:
        server.close()
