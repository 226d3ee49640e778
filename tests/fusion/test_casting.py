"""Casting by part (``IdentityTracker.cast``): with the simulation's knowledge of which part each
body dances, part k is ``person(k)`` however the dancers enter; people who appear together
without it are numbered left to right as the audience sees them."""

from __future__ import annotations

import numpy as np
import pytest

from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.fusion.identity import IdentityTracker
from kuatro.server.pipeline import Pipeline
from kuatro.sim import Dancer, SimScene
from kuatro.sim.choreography import Choreography, enter
from kuatro.sim.sensor import scene_sensors
from kuatro.skeleton import body_centres


def _cast(scene: SimScene, seconds: float, *, parts: int) -> tuple[FusionCore, list]:
    """The scene's sensors through a core casting ``parts`` parts for ``seconds``; the frames."""
    clock = VirtualClock(0.0)
    core = FusionCore(scene.true_calibration())
    core.identity.cast(parts)
    frames = list(Pipeline(core, scene_sensors(scene), clock, frame_hz=30.0).frames(seconds))
    return core, frames


def _dancer_of(scene: SimScene, frame) -> dict[int, int]:
    """Each person of ``frame``: the dancer (the part) nearest her fused centre, by the truth."""
    truth = body_centres(scene.truth(frame.t), np.ones((scene.n_dancers, 25)))
    fused = body_centres(frame.positions, frame.confidence)
    distance = np.linalg.norm(fused[:, None, :] - truth[None, :, :], axis=2)
    return {int(pid): int(d) for pid, d in zip(frame.user_ids.tolist(), distance.argmin(axis=1).tolist())}


@pytest.mark.parametrize("n", [2, 3, 4])
@pytest.mark.parametrize("seed", range(8))
def test_dancers_entering_together_are_cast_by_part(n: int, seed: int) -> None:
    # Every dancer walks in at the same instant from outside the sensors' view.
    dancers = [Dancer(Choreography([enter(at=0.0)])) for _ in range(n)]
    scene = SimScene.around(3, 3.0, dancers, seed=seed)
    core, frames = _cast(scene, 6.0, parts=n)
    last = frames[-1]
    assert sorted(last.user_ids.tolist()) == list(range(n))
    assert _dancer_of(scene, last) == {k: k for k in range(n)}
    assert sorted(pid for f in frames for pid in f.new_users) == list(range(n))  # no one else ever appeared


@pytest.mark.parametrize("seed", range(4))
def test_a_part_that_enters_late_keeps_its_id(seed: int) -> None:
    # Part 1 is on stage from the start, part 0 walks in two seconds later.
    dancers = [Dancer(Choreography([enter(at=2.0)])), Dancer(Choreography())]
    scene = SimScene.around(3, 3.0, dancers, seed=seed)
    _, frames = _cast(scene, 6.0, parts=2)
    assert frames[0].user_ids.tolist() in ([], [1])
    assert _dancer_of(scene, frames[-1]) == {0: 0, 1: 1}


def test_people_who_appear_together_are_numbered_left_to_right_from_the_audience() -> None:
    # No parts known (real sensors): the audience looks towards +z, its left is +x.
    tracker = IdentityTracker(compiled=False)
    tracker.left_to_right = True  # a stage frame (FusionCore: the calibration has a stage)
    keys = [("a", 0), ("a", 1), ("a", 2)]
    centres = np.array([[-1.0, 1.0, 0.0], [2.0, 1.0, 0.0], [0.5, 1.0, 0.0]])
    new, lost = tracker.update(0.0, keys, centres)
    assert new == [0, 1, 2] and lost == []
    assert [tracker.assignment[k] for k in keys] == [2, 0, 1]
    assert {pid: p.centre[0] for pid, p in tracker.persons.items()} == {0: 2.0, 1: 0.5, 2: -1.0}
    # The tracks keep their persons afterwards.
    tracker.update(1 / 30, keys, centres + 0.01)
    assert [tracker.assignment[k] for k in keys] == [2, 0, 1]


def test_a_stranger_gets_an_id_after_the_parts() -> None:
    tracker = IdentityTracker(compiled=False)
    tracker.cast(2)
    tracker.track_parts[("a", 5)] = 1
    new, _ = tracker.update(0.0, [("a", 5), ("a", 6)], np.array([[0.0, 1.0, 0.0], [2.0, 1.0, 0.0]]))
    assert sorted(new) == [1, 2]
    assert tracker.assignment == {("a", 5): 1, ("a", 6): 2}


def test_in_camera_space_people_who_appear_together_keep_the_order_of_arrival() -> None:
    tracker = IdentityTracker(compiled=False)
    keys = [("a", 0), ("a", 1)]
    new, _ = tracker.update(0.0, keys, np.array([[-1.0, 1.0, 0.0], [2.0, 1.0, 0.0]]))
    assert [tracker.assignment[k] for k in keys] == [0, 1]
