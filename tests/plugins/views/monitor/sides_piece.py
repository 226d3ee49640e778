"""Two dancers who change sides (the monitor's left-to-right tests): the audience's left (+x)
is dancer 1's at first, then dancer 0's, the two walking past each other 1.4 m apart."""

from kuatro.piece.api import Choreography, Piece, Section, Transition, phrase, walk_to

piece = Piece(
    title="Sides",
    tempo=90,
    phrases={"a": phrase("C4")},
    sections=[Section("one", until=Transition(timeout_s=30))],
    choreography=[
        Choreography([walk_to((-1.0, 0.7), at=0.0, speed=1.0), walk_to((1.1, 0.7), at=5.0, speed=0.6)]),
        Choreography([walk_to((1.0, -0.7), at=0.0, speed=1.0), walk_to((-1.1, -0.7), at=5.0, speed=0.6)]),
    ],
)
