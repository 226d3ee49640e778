"""Pairing skeletons of two sensors in time and identity."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from kuatro.calibration.pairing import Track, observations_from_records, pair_sensors
from kuatro.calibration.rigid import apply, fit_rigid, transform_error
from kuatro.wire.protocol import client_joint_message


def test_interpolation_reaches_the_other_sensors_capture_time() -> None:
    t = np.arange(10) / 30.0
    pos = np.zeros((10, 25, 3))
    pos[:, :, 0] = t[:, None]  # x moves at 1 m/s
    track = Track("b", 0, t, pos, np.ones((10, 25)))
    at, conf = track.at(t[:-1] + 0.016, max_gap_s=0.1)
    assert np.allclose(at[:, :, 0], (t[:-1] + 0.016)[:, None])
    assert (conf == 1).all()
    outside, c_out = track.at(np.array([-1.0, 5.0]), max_gap_s=0.1)
    assert np.isnan(outside).all() and (c_out == 0).all()


def test_a_read_with_a_gap_per_time_is_the_reads_with_each_gap() -> None:
    """The offset estimate reads a track at three sets of times with two gaps in one call."""
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 3, 80))
    t = t[np.concatenate([[True], np.diff(t) > 1e-3])]
    pos = rng.normal(0, 1, (len(t), 25, 3))
    pos[rng.random((len(t), 25)) < 0.1] = np.nan
    track = Track("b", 0, t, pos, rng.uniform(0, 1, (len(t), 25)))
    a, b = rng.uniform(-0.2, 3.2, 40), rng.uniform(-0.2, 3.2, 30)
    both, c_both = track.at(np.concatenate([a, b]), np.concatenate([np.full(40, 0.04), np.full(30, 0.11)]))
    pa, ca = track.at(a, 0.04)
    pb, cb = track.at(b, 0.11)
    np.testing.assert_array_equal(both, np.concatenate([pa, pb]))
    np.testing.assert_array_equal(c_both, np.concatenate([ca, cb]))


def _records(
    rng: np.random.Generator,
    make_dancer: Callable[..., np.ndarray],
    pose_a: np.ndarray,
    pose_b: np.ndarray,
    *,
    offset_s: float = 0.016,
    seconds: float = 12.0,
) -> list[tuple[float, str, tuple]]:
    """Sensor a sees two dancers and a bystander; sensor b (frames ``offset_s`` later, other user
    ids) sees the two dancers only. Poses map each sensor's space into the world."""
    ta = np.arange(0, seconds, 1 / 30)
    tb = ta + offset_s
    starts = [(-1.0, 3.0), (1.2, 3.5), (0.0, 6.0)]

    def world(k: int, times: np.ndarray) -> np.ndarray:
        return make_dancer(np.random.default_rng(k), times, start=starts[k], walk_m=0.8, period_s=7.0 + k)

    records = []
    inv_a, inv_b = np.linalg.inv(pose_a), np.linalg.inv(pose_b)
    for cid, times, inv, users in (("a", ta, inv_a, {0: 0, 1: 1, 2: 2}), ("b", tb, inv_b, {0: 3, 1: 0})):
        for k, uid in users.items():
            body = apply(inv, world(k, times)) + rng.normal(0, 0.01, (len(times), 25, 3))
            for t, pos in zip(times, body):
                records.append((float(t), *client_joint_message(cid, uid, pos, np.ones(25))))
    records.sort(key=lambda r: r[0])
    return records


def test_pairs_the_right_bodies_despite_a_constant_offset_and_a_bystander(
    rng: np.random.Generator, make_dancer: Callable[..., np.ndarray], make_rigid: Callable[..., np.ndarray]
) -> None:
    pose_a, pose_b = make_rigid(rng, max_t_m=2.0), make_rigid(rng, max_t_m=2.0)
    obs = observations_from_records(_records(rng, make_dancer, pose_a, pose_b))
    assert [len(obs.tracks[c]) for c in ("a", "b")] == [3, 2]
    pairing = pair_sensors(obs, "a", "b")
    assert pairing is not None
    # Both dancers, each frame of a (none lost to the 16 ms offset), never the bystander.
    users = {(obs.tracks["a"][i].user_id, obs.tracks["b"][j].user_id) for i, j in pairing.track_pairs}
    assert users == {(0, 3), (1, 0)}
    assert pairing.bodies >= 2 * 355
    truth = np.linalg.inv(pose_b) @ pose_a
    p = pairing.pairs
    rot, trans = transform_error(fit_rigid(p.source, p.target, p.weight), truth, at=p.source.mean(axis=0))
    assert rot < 0.2 and trans < 0.005


def test_sensors_that_never_see_the_same_person_do_not_pair(make_dancer: Callable[..., np.ndarray]) -> None:
    times = np.arange(0, 3, 1 / 30)
    body = make_dancer(np.random.default_rng(0), times)
    records = [(float(t), *client_joint_message("a", 0, pos, np.ones(25))) for t, pos in zip(times, body)]
    records += [(float(t) + 10, *client_joint_message("b", 0, pos, np.ones(25))) for t, pos in zip(times, body)]
    obs = observations_from_records(sorted(records, key=lambda r: r[0]))
    assert pair_sensors(obs, "a", "b") is None
