"""The identity against the simulator's truth: re-entry precision and recall, and identity
switches and duplicates of six dancers crossing.

    python bench/identity.py [--absences 50] [--crossings 3]

Re-entry: ``absences`` seeded trials of three dancers of the simulator's sizes, one leaving and
coming back 2–9 s later (recall: how many have their id again), and as many where a different
body enters where she left instead (precision: of the ids given back, how many went to the
person who had it). Crossing: six dancers walking through the centre in turn, four sensors,
the usual faults (noise, 2 % outliers, swaps): identity switches and duplicate persons.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.fusion.identity import REENTER_S
from kuatro.server.pipeline import Pipeline
from kuatro.sim.identity_trials import CROSSING_S, Switches, absence, crossing, ids_of_dancers
from kuatro.sim.sensor import scene_sensors


def _frames(scene, seconds: float) -> list:
    core = FusionCore(scene.true_calibration(), reenter_s=REENTER_S)
    return list(Pipeline(core, scene_sensors(scene), VirtualClock(0.0), frame_hz=30.0).frames(seconds))


def reentry(trials: int) -> tuple[int, int, int, int]:
    """``(returned right, returns, wrongly given back, strangers)`` over ``trials`` of each."""
    right = wrong = 0
    rng = np.random.default_rng(19)
    gaps = rng.uniform(2.0, 9.0, size=trials)
    for seed, gap in enumerate(gaps.tolist()):
        for stranger in (False, True):
            scene = absence(seed, gap, stranger=stranger)
            frames = _frames(scene, gap + 8.0)
            first, _ = ids_of_dancers(scene, frames[30])
            her = first.get(0)
            back = {u for f in frames for u in f.returned_users}
            if stranger:
                wrong += her in back
            else:
                last, _ = ids_of_dancers(scene, frames[-1])
                right += her in back and last.get(0) == her
    return right, trials, wrong, trials


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--absences", type=int, default=50)
    p.add_argument("--crossings", type=int, default=3, help="seeded runs of the crossing")
    args = p.parse_args()
    wall = time.perf_counter()
    right, returns, wrong, strangers = reentry(args.absences)
    given = right + wrong
    precision = right / given if given else float("nan")
    print(f"re-entry over {returns} absences of 2–9 s and {strangers} strangers entering where she left:")
    print(
        f"  recall {right}/{returns} = {right / returns:.0%}, precision {right}/{given} = {precision:.0%} "
        f"({wrong} strangers given someone's id)"
    )
    total = Switches()
    for seed in range(args.crossings):
        scene = crossing(seed)
        total.count(scene, _frames(scene, CROSSING_S))
    print(
        f"6 dancers crossing, 4 sensors, outliers on, {args.crossings} runs of {CROSSING_S:g} s ({total.frames} "
        "frames): "
        f"{total.switches} identity switches, {total.duplicates} duplicate-person frames"
    )
    print(f"({time.perf_counter() - wall:.0f} s)")


if __name__ == "__main__":
    main()
