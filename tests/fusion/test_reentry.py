"""Re-entry (``IdentityTracker.resolve``), against the simulator's truth: a dancer who leaves
(choreography ``leave``/``enter``) and comes back within ``reenter_s`` has her id again, with
no ``/newUser``; a different body entering where she left is someone new; six dancers, three
leaving and coming back in another order, each her own id."""

from __future__ import annotations

import numpy as np
import pytest

from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.server.pipeline import Pipeline
from kuatro.sim import Dancer, SimScene
from kuatro.sim.choreography import Choreography, enter, leave
from kuatro.sim.sensor import scene_sensors
from kuatro.skeleton import body_centres


def _run(scene: SimScene, seconds: float, reenter_s: float = 10.0) -> list:
    core = FusionCore(scene.true_calibration(), reenter_s=reenter_s)
    return list(Pipeline(core, scene_sensors(scene), VirtualClock(0.0), frame_hz=30.0).frames(seconds))


def _ids_of_dancers(scene: SimScene, frame) -> dict[int, int]:
    """Each dancer in ``frame`` (by the truth, nearest fused centre within 0.3 m): her id."""
    truth = body_centres(scene.truth(frame.t), np.ones((scene.n_dancers, 25)))
    fused = body_centres(frame.positions, frame.confidence)
    out = {}
    for d in range(scene.n_dancers):
        if len(fused):
            near = np.linalg.norm(fused - truth[d], axis=1)
            if near.min() < 0.3:
                out[d] = int(frame.user_ids[near.argmin()])
    return out


def _said(frames: list) -> tuple[list, list, list]:
    new = [(f.t, u) for f in frames for u in f.new_users]
    lost = [(f.t, u) for f in frames for u in f.lost_users]
    back = [(f.t, u) for f in frames for u in f.returned_users]
    return new, lost, back


@pytest.mark.parametrize("gap", [2.0, 5.0, 9.0])
@pytest.mark.parametrize("seed", [1, 2])
def test_a_dancer_who_leaves_and_comes_back_has_her_id_again(gap: float, seed: int) -> None:
    stays = Dancer(Choreography(), height_m=1.70)
    goes = Dancer(Choreography([leave(at=1.0, speed=1.6), enter(at=1.0 + gap, speed=1.6)]), height_m=1.78)
    scene = SimScene.around(3, 3.0, [stays, goes], seed=seed)
    frames = _run(scene, gap + 9.0)
    first = _ids_of_dancers(scene, frames[30])
    new, lost, back = _said(frames)
    assert sorted(u for _, u in new) == [0, 1]  # the two at the start, and nobody after
    assert [u for _, u in lost] == [first[1]] and [u for _, u in back] == [first[1]]
    assert lost[0][0] < back[0][0]
    assert _ids_of_dancers(scene, frames[-1]) == first
    # While she was watched (≤ 1 s) her id was not in the frames: no id that would be taken back.
    assert all(u in (first[0], first[1]) for f in frames for u in f.user_ids.tolist())


def test_a_different_body_entering_where_she_left_is_someone_new() -> None:
    goes = Dancer(Choreography([leave(at=1.0, speed=1.6)]), height_m=1.62, start=(0.8, 0.3))
    stranger = Dancer(Choreography([enter(at=5.0, to=(0.8, 0.3), speed=1.6)]), height_m=1.86)
    stays = Dancer(Choreography(), height_m=1.74, start=(-1.0, -0.5))
    scene = SimScene.around(3, 3.0, [goes, stays, stranger], seed=3)
    frames = _run(scene, 14.0)
    first = _ids_of_dancers(scene, frames[30])
    new, lost, back = _said(frames)
    assert back == []
    assert [u for _, u in lost] == [first[0]]
    last = _ids_of_dancers(scene, frames[-1])
    assert last[2] not in first.values() and last[1] == first[1]
    assert sorted(u for _, u in new) == sorted([*first.values(), last[2]])


def test_three_of_six_leave_and_come_back_in_another_order_each_with_her_id() -> None:
    heights = [1.62, 1.68, 1.74, 1.80, 1.86, 1.92]
    back_at = {0: 9.0, 2: 7.0, 4: 5.0}  # they left in order 0, 2, 4 and come back 4, 2, 0
    dancers = []
    for d, h in enumerate(heights):
        moves = [leave(at=1.0 + 0.5 * d, speed=1.6), enter(at=back_at[d], speed=1.6)] if d in back_at else []
        dancers.append(Dancer(Choreography(moves), height_m=h))
    scene = SimScene.around(4, 3.5, dancers, seed=4)
    frames = _run(scene, 16.0)
    first = _ids_of_dancers(scene, frames[30])
    assert len(set(first.values())) == 6
    new, lost, back = _said(frames)
    assert sorted(u for _, u in new) == sorted(first.values())
    assert sorted(u for _, u in back) == sorted(first[d] for d in back_at)
    assert _ids_of_dancers(scene, frames[-1]) == first


def test_without_reenter_s_a_dancer_who_comes_back_is_someone_new() -> None:
    goes = Dancer(Choreography([leave(at=1.0, speed=1.6), enter(at=5.0, speed=1.6)]), height_m=1.78)
    scene = SimScene.around(3, 3.0, [goes], seed=1)
    new, lost, back = _said(_run(scene, 12.0, reenter_s=0.0))
    assert [u for _, u in new] == [0, 1] and [u for _, u in lost] == [0] and back == []
