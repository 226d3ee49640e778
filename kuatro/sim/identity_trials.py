"""Scenes and scoring for the identity's trials against the simulator's truth (re-entry,
crossing dancers), shared by ``bench/identity.py`` and the tests.

``ids_of_dancers`` reads each dancer's id off a scene frame by the truth (the fused person whose
centre is within 0.3 m of hers); ``crossing`` is six dancers walking through the stage centre
to the far side, in turn; ``absence`` is one dancer of three leaving and coming back — or a
different body entering where she left."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kuatro.scene import SceneFrame
from kuatro.sim.choreography import Choreography, enter, leave, walk_to
from kuatro.sim.scene import Dancer, SimScene
from kuatro.skeleton import body_centres

NEAR_M = 0.3  # a fused person this close to a dancer's true centre is of her
CROSSING_S = 14.0  # the crossing's length


def ids_of_dancers(scene: SimScene, frame: SceneFrame) -> tuple[dict[int, int], int]:
    """Each dancer seen in ``frame``: her id; and how many dancers have more than one person
    within ``NEAR_M`` (duplicates)."""
    truth = body_centres(scene.truth(frame.t), np.ones((scene.n_dancers, 25)))
    if not len(frame.user_ids):
        return {}, 0
    fused = body_centres(frame.positions, frame.confidence)
    near = np.linalg.norm(fused[:, None, :] - truth[None, :, :], axis=2)  # (people, dancers)
    own = near.argmin(axis=1)
    close = near[np.arange(len(own)), own] < NEAR_M
    out: dict[int, int] = {}
    duplicates = 0
    for d in range(scene.n_dancers):
        mine = np.flatnonzero(close & (own == d))
        if len(mine):
            out[d] = int(frame.user_ids[mine[np.argmin(near[mine, d])]])
            duplicates += len(mine) > 1
    return out, duplicates


@dataclass
class Switches:
    """Identity switches (a dancer's id changing while she is seen) and duplicates (frames where
    a dancer is two persons) over a run."""

    switches: int = 0
    duplicates: int = 0
    frames: int = 0

    def count(self, scene: SimScene, frames: Sequence[SceneFrame], skip: int = 15) -> Switches:
        last: dict[int, int] = {}
        for f in frames[skip:]:
            ids, dup = ids_of_dancers(scene, f)
            self.duplicates += dup
            self.frames += 1
            for d, pid in ids.items():
                if d in last and last[d] != pid:
                    self.switches += 1
                last[d] = pid
        return self


def crossing(seed: int, sensors: int = 4) -> SimScene:
    """Six dancers on a 1.8 m circle walking, one after another (1.5 s apart, ``CROSSING_S`` in
    all), through the centre to the far side: every path crosses the others, and no two dancers
    come closer than about half a metre. Seen by ``sensors`` sensors with the usual faults."""
    dancers = []
    for d in range(6):
        a = 2 * np.pi * d / 6
        here = (1.8 * float(np.sin(a)), 1.8 * float(np.cos(a)))
        b = a + np.pi + np.pi / 6  # through the centre, to between two who stand on the far side
        there = (1.2 * float(np.sin(b)), 1.2 * float(np.cos(b)))
        dancers.append(Dancer(Choreography([walk_to(there, at=1.0 + 1.5 * d, speed=1.0)]), start=here))
    return SimScene.around(sensors, 3.5, dancers, seed=seed)


def absence(seed: int, gap_s: float, *, stranger: bool) -> SimScene:
    """Three dancers of the simulator's sizes; dancer 0 leaves at 1 s and comes back ``gap_s``
    later — or, with ``stranger``, another body (at least 8 % taller or shorter) enters where
    she left instead."""
    rng = np.random.default_rng([seed, 19])
    heights = rng.uniform(1.6, 1.9, size=3)
    goes = Choreography([leave(at=1.0, speed=1.6)] + ([] if stranger else [enter(at=1.0 + gap_s, speed=1.6)]))
    dancers = [
        Dancer(goes, height_m=float(heights[0]), start=(0.9, 0.2)),
        Dancer(height_m=float(heights[1])),
        Dancer(height_m=float(heights[2])),
    ]
    if stranger:
        h = heights[0] * (1.1 if heights[0] < 1.75 else 0.9)
        dancers.append(Dancer(Choreography([enter(at=1.0 + gap_s, to=(0.9, 0.2), speed=1.6)]), height_m=float(h)))
    return SimScene.around(3, 3.0, dancers, seed=seed)


__all__ = ["CROSSING_S", "NEAR_M", "Switches", "absence", "crossing", "ids_of_dancers"]
