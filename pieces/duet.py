"""*Duet* — for two dancers, a string pad and a solo voice.

The space between the dancers is the timbre: their distance opens and closes the pad's
brightness (MIDI CC 74, for synths that map it: General MIDI ones ignore it). The second
dancer's right hand is the solo voice's pitch: raised, it bends the note up; lowered, down. In
the second section the voice is held: it sounds as long as the first dancer keeps her hand up. Four sections: the
dancers meet, part, reach, and close again; each ends on their own gesture (or a time limit).

Dancer 0 (``person(0)``, ``who=0``) travels; dancer 1 stays near the centre and sings with her
right hand. Each dances her own part of the choreography, timed within its section
(``in_section``), so that lengthening one section re-times the rest.
"""

from __future__ import annotations

from kuatro.piece.api import *  # noqa: F403

# (x, z) on the floor, metres; the sensors stand on a 3 m circle round (0, 0).
HOME = (-0.8, 0.0)  # dancer 1's place
MEET, FAR, AWAY, CLOSE = (0.2, 0.1), (1.4, 0.4), (1.5, -0.6), (-0.2, 0.2)

apart = people_apart(2.0, name="dancers-apart")
together = people_near(1.0, hold_s=0.5, name="dancers-together")
both_reach = all_of(
    above("HandLeft", "Head", by=0.05), above("HandRight", "Head", by=0.05), who=1, hold_s=0.8, name="reaches-up"
)
kicks = above("FootRight", 0.35, hysteresis=0.2, refractory_s=1.5, who=0, name="kicks")
first_rises = above("HandLeft", "Head", by=0.08, hysteresis=0.2, who=0, refractory_s=2.0, name="hand-rises")

brightness = control(cc=74, source=distance(person(0), person(1)), range=(0.5, 3.0), name="distance")
bend = control(
    bend=2, source=height("HandRight", who=1), range=(0.9, 2.1), channel=1, smooth_s=0.08, name="hand-height"
)
breath = follow(quantity_of_motion(who=0), range=(0.05, 0.8), to=(0.5, 1.3))

piece = Piece(
    title="Duet",
    description="two dancers; their distance is the pad's brightness, a raised hand bends the voice",
    tempo=72,
    beats_per_bar=3,
    program=48,  # string ensemble
    programs={1: 73},  # the solo voice: a flute
    phrases={
        "pad": phrase("D3+A3+F4*3 C3+G3+E4*3"),
        "voice": phrase("A4*6", velocity=80),
        "call": phrase("D5/2 E5/2 F5 A5*2"),
        "close": phrase("D3+A3+D4+F4*6"),
    },
    sections=[
        Section(
            "I. Meeting",
            when(first_rises, play("pad", dynamics=breath)),
            when(kicks, play("call", channel=1)),
            until=Transition(apart, after_s=6, timeout_s=30),
            controls=[brightness],
        ),
        Section(
            "II. Apart",
            when(first_rises, hold("voice", channel=1, dynamics=1.0)),
            until=Transition(both_reach, after_s=4, timeout_s=30),
            controls=[brightness, bend],
        ),
        Section(
            "III. Reach",
            when(first_rises, play("pad", transpose=follow(height("HandRight", who=1), range=(0.9, 2.1), to=(-5, 7)))),
            until=Transition(together, after_s=4, timeout_s=30),
            controls=[bend],
            tempo=60,
        ),
        Section(
            "IV. Close",
            when(kicks, play("call", channel=1)),
            until=Transition(still(for_s=3.0, who="all"), after_s=4, timeout_s=20, play="close"),
            controls=[brightness],
        ),
    ],
    choreography=[
        Choreography(
            [  # dancer 0: travels
                walk_to(MEET, at=0.0, speed=0.8, face_deg=180),
                raise_hand("left", at=in_section("I. Meeting", 2.0), hold=1.0),
                kick("right", at=in_section("I. Meeting", 5.0)),
                walk_to(FAR, at=in_section("I. Meeting", 7.0), speed=0.7),
                raise_hand("left", at=in_section("II. Apart", 1.0), hold=3.0),  # the voice sounds while it is up
                walk_to(AWAY, at=in_section("II. Apart", 3.0), speed=0.4),
                raise_hand("left", at=in_section("III. Reach", 1.0), hold=1.0),
                walk_to(CLOSE, at=in_section("III. Reach", 6.0), speed=0.6),
                kick("right", at=in_section("IV. Close", 1.0)),
                keep_still(at=in_section("IV. Close", 3.0), duration=6.0),
            ]
        ),
        Choreography(
            [  # dancer 1: stays, and sings with her right hand
                walk_to(HOME, at=0.0, speed=0.6, face_deg=180),
                raise_hand("right", at=in_section("II. Apart", 0.5), hold=0.5, ramp=1.5),
                raise_hand("right", at=in_section("II. Apart", 4.5), hold=1.0, ramp=2.0),
                raise_hand("both", at=in_section("II. Apart", 9.5), hold=1.0),
                raise_hand("right", at=in_section("III. Reach", 0.5), hold=0.5, ramp=1.2),
                raise_hand("right", at=in_section("III. Reach", 4.0), hold=0.5, ramp=1.5),
                keep_still(at=in_section("IV. Close", 3.0), duration=6.0),
            ]
        ),
    ],
)
