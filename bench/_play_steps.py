"""One side of ``bench/fusion.py --against``: plays recorded steps through the ``FusionCore`` of
whatever checkout is first on ``PYTHONPATH`` and writes each step's thread CPU time.

    PYTHONPATH=CHECKOUT python bench/_play_steps.py STEPS.pkl OUT.npy ROUNDS [--instant-off]

STEPS.pkl: ``(steps, calibration)`` as ``bench/fusion.py`` simulates and pickles them. OUT.npy:
``(ROUNDS, steps after the first second)`` nanoseconds, a fresh core each round. Only
``FusionCore`` and its message door are used, so that an older checkout (before the door was
called ``receive``) plays the same messages. Prints the ``kuatro`` it imported.
"""

from __future__ import annotations

import pickle
import sys
import time

import numpy as np


def main() -> None:
    steps_file, out, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
    import kuatro
    from kuatro.fusion.core import FusionCore

    print(kuatro.__file__)  # (the parent checks that it is the checkout it meant)

    with open(steps_file, "rb") as f:
        steps, calibration = pickle.load(f)
    options = {"instant": None} if "--instant-off" in sys.argv[4:] else {}
    times = []
    for _ in range(rounds):
        core = FusionCore(calibration, **options)
        receive = getattr(core, "receive", None) or core.receive_message
        played = []
        for t, messages, _truth in steps:
            for address, args, timetag, arrival in messages:
                receive(address, args, timetag=timetag, arrival_t=arrival)
            c0 = time.thread_time_ns()
            core.step(t)
            c1 = time.thread_time_ns()
            if t > 1.0:  # once every dancer is in, as bench/fusion.py times them
                played.append(c1 - c0)
        times.append(played)
    np.save(out, np.array(times))


if __name__ == "__main__":
    main()
