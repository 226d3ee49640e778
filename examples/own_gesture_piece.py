"""A piece with a gesture of its own: a crouch measured against each dancer's own height, so
that a tall dancer and a short one crouch alike. Crouch and the cello answers; crouch with the
right hand closed and it plays the chord.

A gesture is a subclass of ``Gesture`` that overrides one method, ``level``: given the frame's
``Motion`` (every person's joints in stage metres, y = height above the floor), say for each
person whether the condition holds now. The base class does the rest — the dwell time
``hold_s``, the rising edge that fires, ``who``, the refractory time — and the gesture composes
with ``&``, ``|``, ``~`` and ``>>`` like any other (docs/pieces.md, "Gesture").

    kuatro perform examples/own_gesture_piece.py --fast --events crouches.jsonl
"""

import numpy as np

from kuatro.piece.api import *  # noqa: F403
from kuatro.sim.choreography import Choreography, hand_state, squat


class Crouches(Gesture):
    """The head lower than ``fraction`` of the highest it has been for this dancer."""

    def __init__(self, fraction: float = 0.85, **common):
        self.fraction = fraction
        self.tallest = PersonState(0.0)  # each dancer's highest head so far, metres
        super().__init__(**common)

    def level(self, m):
        head = m.joint("Head")[:, 1]
        tallest = np.fmax(self.tallest.get(m.user_ids), head)  # NaN (head not seen) keeps it
        self.tallest.set(m.user_ids, tallest)
        return head < self.fraction * tallest


crouches = Crouches(hold_s=0.2, refractory_s=1.5, focus="Head", name="crouches")
crouches_holding_on = (crouches & hand("right", "closed")).named("crouches-holding-on")

piece = Piece(
    title="Own gesture",
    program=42,  # General MIDI cello
    phrases={"answer": phrase("D3 C3 B2 A2*2", name="answer"), "chord": phrase("G2+D3+B3*2", name="chord")},
    sections=[
        Section("only", when(crouches, play("answer")), when(crouches_holding_on, play("chord", dynamics=1.0))),
    ],
    choreography=Choreography(
        [
            squat(at=2.0, depth_m=0.4, hold=1.0),
            hand_state("right", "closed", at=5.5, hold=2.5),
            squat(at=6.0, depth_m=0.4, hold=1.0),
        ]
    ),
)
