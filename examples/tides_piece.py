"""Tides: a duet in three sections, written with the composer's language of issue 22.

A held drone that lasts as long as the arms stay up, a Euclidean ostinato in D dorian that runs
through the second section, and a cadence that answers every third kick.

    kuatro perform examples/tides_piece.py --fast --timeline tides.png --midi-file tides.mid
    kuatro perform examples/tides_piece.py --watch          # edit the phrases while it plays
"""

from kuatro.piece.api import *  # noqa: F403

D_DORIAN = scale("D", "dorian")

# The dancers' moves (person 0 and person 1 by order of entry).
# Hysteresis: one jittery frame of an inferred hand must not end the drone.
arms_up = all_of(
    above("HandLeft", "Head", by=0.05, hysteresis=0.1),
    above("HandRight", "Head", by=0.05, hysteresis=0.1),
    name="arms-up",
)
left_rises = above("HandLeft", "Head", hysteresis=0.15, name="left-rises", who=0)
kicks = above("FootRight", 0.45, hysteresis=0.1, name="kick", refractory_s=0.8)
close = people_near(1.0, name="close")
apart = people_apart(2.5, name="apart")
still_now = still(for_s=3.0, name="stillness")

ostinato = notes(
    pitch=euclid(3, 8, on=seq(["D3", "A3", "F3"])), duration=0.5, scale=D_DORIAN, events=8, name="ostinato"
)
swell = notes(
    degree=walk(0, low=-2, high=7), scale=D_DORIAN, duration=0.5, velocity=white(60, 90), events=8, name="swell"
)


def answer(moment):
    """The second dancer answers higher than the first."""
    return play("call", transpose=12 if moment.person == 1 else 0, dynamics=1.0)


piece = Piece(
    title="Tides",
    composer="Kuatro examples",
    tempo=72,
    program=42,
    programs={1: 89},  # channel 1: a warm pad for the drone
    phrases={
        "drone": phrase("D2+A2*4", velocity=70),
        "call": phrase("D4 F4 A4*2"),
        "cadence": phrase("E4 C#4 D4*2"),
        "ostinato": ostinato,
        "swell": swell,
    },
    sections=[
        Section(
            "I. Ebb",
            when(arms_up, hold("drone", channel=1, dynamics=1.0)),
            when(left_rises, answer),
            until=Transition(close, after_s=8, timeout_s=40),
        ),
        Section(
            "II. Flow",
            loop("ostinato", dynamics=0.9),
            when(kicks, every(3, play("cadence", dynamics=1.1)), nth(1, play("swell"))),
            when(arms_up, fade("ostinato", 4.0)),
            until=Transition(apart, after_s=10, timeout_s=45),
        ),
        Section(
            "III. Slack",
            when(arms_up, hold("drone", channel=1, dynamics=0.8)),
            when(left_rises, "call"),
            until=Transition(still_now, after_s=6, timeout_s=40, play=play("cadence", dynamics=0.8)),
        ),
    ],
    choreography=[
        Choreography(
            [
                walk_to((-1.0, 0.0), at=0.5),
                raise_hand("both", at=in_section("I. Ebb", 2.0), hold=3.0),
                raise_hand("left", at=in_section("I. Ebb", 7.0)),
                walk_to((-0.4, 0.0), at=in_section("I. Ebb", 10.0)),
                *[kick("right", at=in_section("II. Flow", 2.0 + 2.5 * k)) for k in range(6)],
                raise_hand("both", at=in_section("II. Flow", 17.0), hold=2.5),
                walk_to((-1.8, 0.5), at=in_section("II. Flow", 20.0)),
                raise_hand("both", at=in_section("III. Slack", 2.0), hold=4.0),
                keep_still(at=in_section("III. Slack", 8.0), duration=6.0),
            ]
        ),
        Choreography(
            [
                walk_to((1.0, 0.0), at=0.5),
                raise_hand("left", at=in_section("I. Ebb", 5.0)),
                walk_to((0.4, 0.0), at=in_section("I. Ebb", 10.0)),
                walk_to((1.8, 0.5), at=in_section("II. Flow", 20.0)),
                raise_hand("left", at=in_section("III. Slack", 4.0)),
                keep_still(at=in_section("III. Slack", 8.0), duration=6.0),
            ]
        ),
    ],
)
