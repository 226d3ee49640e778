"""Several sensors: pairs, the graph of chains to the reference, joint refinement, the stage."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from kuatro.calibration.graph import Edge, compose, shortest_paths
from kuatro.calibration.pairing import observations_from_records
from kuatro.calibration.rigid import apply, rotation_y, to_matrix, transform_error
from kuatro.calibration.session import calibrate_observations
from kuatro.calibration.stage import estimate_stage
from kuatro.plugins.calibrations.kabsch import Kabsch
from kuatro.wire.protocol import client_joint_message


def _scene(world: np.ndarray, times: np.ndarray, poses: dict[str, np.ndarray], reach_m: float, seed: int = 0) -> list:
    """Records of sensors that see a body within ``reach_m`` of their position (1.5 cm noise)."""
    rng = np.random.default_rng(seed)
    records = []
    for cid, pose in poses.items():
        inv = np.linalg.inv(pose)
        local = apply(inv, world) + rng.normal(0, 0.015, world.shape)
        seen = np.linalg.norm(world[:, 0, [0, 2]] - pose[[0, 2], 3], axis=1) < reach_m
        for t, pos in zip(times[seen], local[seen]):
            records.append((float(t), *client_joint_message(cid, 0, pos, np.ones(25))))
    records.sort(key=lambda r: r[0])
    return records


def _corridor(make_dancer: Callable[..., np.ndarray]) -> tuple[list, dict[str, np.ndarray], np.ndarray]:
    times = np.arange(0, 40, 1 / 30)
    walk = make_dancer(np.random.default_rng(3), times, start=(0.0, 0.0), walk_m=0.4, period_s=6.0)
    walk[..., 0] += 12.0 * (0.5 - 0.5 * np.cos(2 * np.pi * times / 40))[:, None]  # along x and back
    poses = {
        f"k{i + 1}": to_matrix(rotation_y(np.radians(180 + 10 * i)), np.array([4.0 * i, 0.2 * i, 3.0]))
        for i in range(4)
    }
    return _scene(walk, times, poses, reach_m=4.6), poses, walk


def test_a_corridor_is_calibrated_through_chains(make_dancer: Callable[..., np.ndarray]) -> None:
    records, poses, _ = _corridor(make_dancer)
    obs = observations_from_records(records)
    cal, report = calibrate_observations(obs, Kabsch({"model": "rigid"}), reference="k1", stage=False)
    assert {(e.source, e.target) for e in report.edges} == {("k1", "k2"), ("k2", "k3"), ("k3", "k4")}
    assert cal.sensors["k4"].via == ["k2", "k3"]
    assert cal.sensors["k2"].via == []
    for cid, pose in poses.items():
        truth = np.linalg.inv(poses["k1"]) @ pose
        rot, trans = transform_error(cal.matrix(cid), truth, at=np.array([0.0, 0.0, 3.0]))
        assert rot < 0.5 and trans < 0.01, cid


def test_around_an_area_every_sensor_pairs_directly_and_refinement_keeps_it_tight(
    make_dancer: Callable[..., np.ndarray],
) -> None:
    times = np.arange(0, 20, 1 / 30)
    world = make_dancer(np.random.default_rng(1), times, start=(0.0, 0.0), walk_m=1.0, period_s=10.0)
    poses = {
        f"k{i + 1}": to_matrix(
            rotation_y(np.radians(180 + 120 * i)), rotation_y(np.radians(120 * i)) @ np.array([0.0, 0.8, 3.2])
        )
        for i in range(3)
    }
    obs = observations_from_records(_scene(world, times, poses, reach_m=10.0))
    cal, report = calibrate_observations(obs, Kabsch({"model": "rigid"}), reference="k1", refine=True)
    assert len(report.edges) == 3
    for cid, pose in poses.items():
        truth = np.linalg.inv(poses["k1"]) @ pose
        rot, trans = transform_error(cal.matrix(cid), truth, at=np.zeros(3))
        assert rot < 0.5 and trans < 0.01, cid
        assert cal.sensors[cid].via == []
    # The stage: y is height above the floor (the dancer's feet are at y ≈ 0.02 in the world).
    assert cal.stage is not None
    feet = apply(cal.stage @ cal.matrix("k1"), apply(np.linalg.inv(poses["k1"]), world[:, [15, 19]]))
    assert abs(np.median(feet[..., 1])) < 0.02


def test_the_path_of_lowest_residual_wins() -> None:
    from kuatro.calibration.base import CalibrationResult, PointPairs

    def edge(a: str, b: str, rms: float, shift: float) -> Edge:
        res = CalibrationResult(to_matrix(np.eye(3), np.array([shift, 0, 0])), "x", rms, 1.0, 100)
        z = np.zeros((0, 3))
        return Edge(a, b, res, PointPairs(z, z, np.zeros(0), np.zeros(0), np.zeros(0, int), np.zeros(0, int)))

    edges = [edge("a", "c", 0.05, 10.0), edge("a", "b", 0.01, 1.0), edge("b", "c", 0.01, 2.0)]
    paths = shortest_paths("a", edges)
    assert paths["c"][1] == ["a", "b", "c"]
    # p_a = M_ab⁻¹ ... : c's points reach a through b, shifts add up (inverted, as edges map a→b).
    assert np.allclose(compose(paths["c"][1], edges)[:3, 3], [-3.0, 0, 0])


def test_stage_floor_from_feet_on_a_tilted_sensor(make_dancer: Callable[..., np.ndarray]) -> None:
    times = np.arange(0, 20, 1 / 30)
    world = make_dancer(np.random.default_rng(1), times, start=(1.0, 2.0), walk_m=1.5, period_s=10.0)
    tilt = to_matrix(
        np.array([[1, 0, 0], [0, np.cos(0.3), -np.sin(0.3)], [0, np.sin(0.3), np.cos(0.3)]]), np.array([0.0, 1.2, 0.0])
    )
    seen = apply(np.linalg.inv(tilt), world)
    stage = estimate_stage(seen, np.ones(seen.shape[:2]))
    back = apply(stage, seen)
    assert np.median(back[:, [15, 19], 1]) == pytest.approx(0.0, abs=0.01)
    assert np.median(back[:, 3, 1]) == pytest.approx(1.7 - 0.02, abs=0.03)  # the head
    assert np.linalg.det(stage[:3, :3]) == pytest.approx(1.0)


def test_the_session_takes_a_method_object_not_a_name(make_dancer: Callable[..., np.ndarray]) -> None:
    """The caller looks methods up in the registry; the session takes an instance or a class
    (made with ``options`` and ``seed``), and says what to do when given a name."""
    records, poses, _ = _corridor(make_dancer)
    obs = observations_from_records(records)
    by_instance, _ = calibrate_observations(obs, Kabsch({"model": "rigid"}), reference="k1", stage=False)
    by_class, report = calibrate_observations(obs, Kabsch, reference="k1", stage=False, options={"model": "rigid"})
    assert {s.method for s in report.sensors} == {"kabsch"}
    for cid in poses:
        np.testing.assert_allclose(by_class.matrix(cid), by_instance.matrix(cid))
    with pytest.raises(TypeError, match="registry"):
        calibrate_observations(obs, "kabsch", reference="k1")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="options"):
        calibrate_observations(obs, Kabsch(), reference="k1", options={"model": "rigid"})
