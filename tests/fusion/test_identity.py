"""One identity per person, whatever sensors see them (``kuatro.fusion.identity``), against the
simulator's ground truth: each dancer's tracks from every sensor are one person, ids hold while
the dancers move, a person outlives a short loss and ids are never reused; the same with the
compiled and the numpy kernel."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from kuatro.fusion.identity import IdentityTracker
from kuatro.sim import SimScene
from kuatro.skeleton import body_centres

SENSORS = 4


@functools.cache
def dancers(seconds: float) -> np.ndarray:
    """Four dancers' joints at 30 Hz for ``seconds``."""
    return SimScene.around(SENSORS, 3.0, 4, seed=3).truth_many(np.arange(int(seconds * 30)) / 30)


def seen(
    scene: SimScene, t: float, rng: np.random.Generator, hidden: set[int] = frozenset()
) -> tuple[list, np.ndarray, list[int]]:
    """Every sensor's track of every dancer not ``hidden`` at ``t``: keys ``(sensor, user id)``
    (each sensor numbers the dancers its own way), centres with 2 cm of tracking noise, and the
    dancer each track is of."""
    centres = body_centres(scene.truth(t), np.ones((scene.n_dancers, 25)))
    keys, out, dancer = [], [], []
    for s in range(SENSORS):
        for d in range(scene.n_dancers):
            if d not in hidden:
                keys.append((f"sim{s}", (d * 7 + s) % 11))
                out.append(centres[d] + rng.normal(scale=0.02, size=3))
                dancer.append(d)
    return keys, np.array(out).reshape(-1, 3), dancer


def run(compiled: bool, seconds: float = 6.0, gap: tuple[float, float] = (2.0, 2.5), grace_s: float = 1.0):
    """Four dancers seen by four sensors at 30 Hz; dancer 2 unseen during ``gap``. Returns, per
    step, the person id of each dancer (from its tracks) and the new and lost ids."""
    scene = SimScene.around(SENSORS, 3.0, 4, seed=3)
    tracker = IdentityTracker(grace_s, compiled=compiled)
    rng = np.random.default_rng(0)
    steps = []
    for k in range(int(seconds * 30)):
        t = k / 30
        hidden = {2} if gap[0] <= t < gap[1] else set()
        keys, centres, dancer = seen(scene, t, rng, hidden)
        new, lost = tracker.update(t, keys, centres)
        of_dancer: dict[int, set[int]] = {}
        for key, d in zip(keys, dancer):
            of_dancer.setdefault(d, set()).add(tracker.assignment[key])
        steps.append((of_dancer, new, lost, dict(tracker.assignment)))
    return steps


@pytest.mark.parametrize("compiled", [True, False])
def test_each_dancer_is_one_person_across_sensors_and_keeps_its_id(compiled):
    steps = run(compiled, gap=(99.0, 99.0))
    first = steps[0][0]
    assert all(len(pids) == 1 for pids in first.values())  # every sensor's track of a dancer: one person
    ids = {d: next(iter(p)) for d, p in first.items()}
    assert len(set(ids.values())) == 4
    for of_dancer, new, lost, _ in steps[1:]:
        assert {d: next(iter(p)) for d, p in of_dancer.items()} == ids and all(len(p) == 1 for p in of_dancer.values())
        assert not new and not lost


@pytest.mark.parametrize("compiled", [True, False])
def test_a_short_loss_keeps_the_id_and_a_long_one_gives_a_new_one_never_reused(compiled):
    short = run(compiled, gap=(2.0, 2.5))  # within the grace period
    ids = {d: next(iter(p)) for d, p in short[0][0].items()}
    after = short[int(2.6 * 30)][0]
    assert next(iter(after[2])) == ids[2]
    assert not any(lost for _, _, lost, _ in short)
    long = run(compiled, gap=(2.0, 3.5))  # beyond it
    lost = [pid for _, _, gone, _ in long for pid in gone]
    assert lost == [ids[2]]
    new = [pid for _, fresh, _, _ in long[1:] for pid in fresh]
    assert len(new) == 1 and new[0] not in ids.values()  # someone new, with an id never used before
    assert next(iter(long[-1][0][2])) == new[0]


def test_the_kernels_assign_alike():
    for a, b in zip(run(True, gap=(2.0, 3.5)), run(False, gap=(2.0, 3.5))):
        assert a[1:] == b[1:]


def test_reserved_ids_are_asked_for_before_they_are_used():
    asked = []

    def reserve(next_id: int) -> int:
        asked.append(next_id)
        return next_id + 2

    tracker = IdentityTracker(first_id=10, reserve=reserve)
    for i in range(5):
        tracker.update(0.0, [("k", i)], np.array([[3.0 * i, 0.0, 0.0]]))
    assert sorted(tracker.persons) == [10, 11, 12, 13, 14]
    assert asked == [10, 12, 14]
