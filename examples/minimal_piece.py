"""The smallest piece: one section, one gesture. Raise the left hand above your head and the
cello plays the first chord of Bach's Sarabande.

    kuatro perform examples/minimal_piece.py              # a simulated dancer raises it
    kuatro perform examples/minimal_piece.py --fast --midi-file chord.mid
    kuatro perform examples/minimal_piece.py --listen 0.0.0.0:7000   # real sensors
"""

from kuatro.piece.api import *  # noqa: F403
from kuatro.sim.choreography import Choreography, raise_hand

left_hand_rises = above("HandLeft", "Head", hysteresis=0.15, name="left-hand-rises")

piece = Piece(
    title="Minimal",
    program=42,  # General MIDI cello
    phrases={"chord": phrase("G2+D3+B3*2", name="chord")},
    sections=[Section("only", when(left_hand_rises, play("chord")))],
    # What the simulated dancer does when there are no real sensors: raise the hand three times.
    choreography=Choreography([raise_hand("left", at=t, hold=1.0) for t in (2.0, 6.0, 10.0)]),
)
