"""The cost of continuous mappings per frame, as a ratio against the gestures of the same
piece in the same run: six people, the Duet's mappings (a distance between people, a hand's
height, a follow of the quantity of motion) and, for scale, eight more of every source kind.

    python bench/controls.py

Prints microseconds per frame and the ratio of one mapping's cost to one gesture's (the
per-frame path of both is numpy over people and joints, so neither grows with a loop over
joints; a mapping reads one number, a gesture a level per person).
"""

from __future__ import annotations

import time

import numpy as np

from kuatro.piece.api import (
    above,
    all_of,
    contraction,
    control,
    distance,
    follow,
    hand_closure,
    height,
    joint,
    person,
    position,
    quantity_of_motion,
    speed,
)
from kuatro.piece.gestures import MotionTracker
from kuatro.scene import SceneFrame
from kuatro.sim.scene import SimScene

FRAMES = 600


def frames(n_people: int) -> list[SceneFrame]:
    scene = SimScene.around(3, dancers=n_people, seed=1)
    truth = scene.truth_many(np.arange(FRAMES) / 30)
    ids = np.arange(n_people)
    return [
        SceneFrame(
            t=k / 30,
            user_ids=ids,
            positions=truth[k],
            confidence=np.ones((n_people, 25)),
            hands=np.ones((n_people, 2), dtype=np.int8),
            new_users=tuple(ids) if k == 0 else (),
        )
        for k in range(FRAMES)
    ]


def timed(step, motions) -> float:  # type: ignore[no-untyped-def]
    start = time.perf_counter()
    for m in motions:
        step(m)
    return (time.perf_counter() - start) / len(motions) * 1e6


def main() -> None:
    for n in (1, 2, 6):
        tracker = MotionTracker()
        motions = [tracker.update(f) for f in frames(n)]
        gestures = [
            above("HandLeft", "Head", by=0.08),
            above("FootRight", 0.35),
            all_of(above("HandLeft", "Head"), above("HandRight", "Head")),
        ]
        k = min(1, n - 1)
        controls = [
            control(cc=74, source=distance(person(0), person(k)), range=(0.5, 3.0)),
            control(bend=2, source=height("HandRight", who=k), range=(0.9, 2.1)),
            control(cc=1, source=position("SpineBase", "x")),
            control(cc=2, source=speed("HandLeft")),
            control(cc=3, source=quantity_of_motion()),
            control(cc=4, source=contraction()),
            control(cc=5, source=hand_closure("left")),
            control(osc="reach", source=distance(joint("HandLeft"), joint("HandRight"))),
        ]
        follows = [follow(quantity_of_motion(), to=(0.5, 1.3))]
        g_us = timed(lambda m, gs=gestures: [g.fires(m) for g in gs], motions)
        c_us = timed(lambda m, cs=controls, fs=follows: [c.step(m) for c in cs] + [f.update(m) for f in fs], motions)
        per = (c_us / (len(controls) + len(follows))) / (g_us / len(gestures))
        print(
            f"{n} people: 3 gestures {g_us:6.1f} µs/frame, 8 mappings + 1 follow {c_us:6.1f} µs/frame; one mapping / "
            f"one gesture = {per:.2f}"
        )


if __name__ == "__main__":
    main()
