"""``kuatro server`` serves before the compiled fusion step is loaded (issue 18: half a second
of every restart, 30 s at the first start after an install, with the port closed): the numpy
step serves meanwhile, and the compiled one is swapped in between two steps."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from bodies import body_at
from kuatro.commands.server import CompiledLater
from kuatro.fusion.compiled import AVAILABLE
from kuatro.fusion.core import FusionCore, SkeletonIn


def _feed(core: FusionCore, t: float) -> None:
    core.receive_skeleton(SkeletonIn("k1", 0, body_at(0.1 * t, 2.0), np.ones(25), None, t))


@pytest.mark.skipif(not AVAILABLE, reason="Numba is not installed: the numpy step serves throughout")
def test_the_compiled_step_is_swapped_in_between_two_steps_with_the_same_people():
    core = FusionCore(compiled=False)
    reference = FusionCore(compiled=False)
    for c in (core, reference):
        c.receive("/registerDevice", ("k1", "kinect2"), timetag=None, arrival_t=0.0)
    switch = sys.getswitchinterval()
    later = CompiledLater(core)
    assert sys.getswitchinterval() <= CompiledLater.SWITCH_S  # the serving thread is not kept waiting
    frames = []
    for k in range(1, 40):
        t = k / 30
        for c in (core, reference):
            _feed(c, t)
        if k == 20:
            later.wait(120)
            assert core.compiled and core.kernel is core.identity.kernel
            assert type(core.kernel).__name__ == "CompiledKernel"
        frames.append((core.step(t), reference.step(t)))
        later()
    assert sys.getswitchinterval() == switch
    for ours, theirs in frames:  # the swap changes nothing a view sees
        np.testing.assert_array_equal(ours.user_ids, theirs.user_ids)
        np.testing.assert_allclose(ours.positions, theirs.positions, atol=1e-9)
