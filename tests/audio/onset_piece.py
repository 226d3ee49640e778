"""A test piece for the live sound's timing: a raised left hand plays a piano line of short,
separate notes (clear onsets), twice."""

from kuatro.piece.api import *  # noqa: F403
from kuatro.sim.choreography import Choreography, raise_hand

left_hand_rises = above("HandLeft", "Head", hysteresis=0.15, name="left-hand-rises")

piece = Piece(
    title="Onsets",
    program=0,  # General MIDI acoustic grand piano: a sharp attack
    tempo=120,
    phrases={"line": phrase("f C4/4 r/2 E4/4 r/2 G4/4 r/2 C5/4 r*3/4 A4/4 r/2 D4/4 r/2 F4/4", name="line")},
    sections=[Section("only", when(left_hand_rises, play("line")))],
    choreography=Choreography([raise_hand("left", at=t, hold=1.0) for t in (1.0, 4.0)]),
)
