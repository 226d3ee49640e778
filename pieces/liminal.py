"""*Liminal Space* — for cello and dance (the paper, §5).

The past meets the present: J. S. Bach's Sarabande from the Cello Suite No. 1 in G major
(BWV 1007) meets movement computing and stochastic music. In five sections, different movements
of the dancer — sometimes the left hand, sometimes the head, sometimes the right foot — sound
predetermined phrases, a different set in each section: first the Sarabande's opening chords and
their answer, then its melodic fragments, then those fragments mirrored, reversed and stretched,
then new melodies that chance draws from its idiom, until the opening returns, slowed, and the
piece closes on its final cadence. The dancer drives every transition with a deliberate gesture
(both arms raised and held, a walk across the threshold, a deep squat, a walk back to the centre,
stillness); a time limit in each section keeps the piece moving if the gesture never comes.

In space (``--view spatial`` live, ``--speakers quad --audio`` offline), each phrase sounds where
the gesture that called it happened. The past is anchored: the Sarabande of I, II and V rises
from the centre of the stage, where the dancer stays, equally from every side — a memory that
fills the room. At the threshold (III, the mirror) the sound leans to one side, off balance. The
present roams: in IV the dancer wanders the stage between her gestures, so each phrase that
chance draws sounds from wherever she is when it is drawn, and no two come from the same place.

Stage coordinates: metres, y = height above the floor, (x, z) on the floor. The simulated stage
is a circle of three sensors round the centre (0, 0); the dancer faces the first of them, at
(0, −3) looking along +z.
"""

from __future__ import annotations

from kuatro.piece.api import *  # noqa: F403
from kuatro.pieces._sarabande import BEATS_PER_BAR, BPM, MELODIC, PHRASES, PROGRAM
from kuatro.sim.choreography import Choreography, keep_still, kick, raise_hand, squat, turn_head, walk_to

# ------------------------------------------------------------------------------ the stage

CENTRE = (0.0, 0.0)  # (x, z) on the floor: where the dancer begins and returns
THRESHOLD = (-1.0, 0.6)  # a doorway between past and present, off centre
WANDER = [(1.2, -0.6), (0.9, 1.1), (-1.3, 0.9)]  # IV: where chance finds her, off centre, in every sensor's view

# ------------------------------------------------------------------------------ gestures
# What moved, in the events' words. Each waits for a deliberate movement: hysteresis bands are
# wide, the refractory times long, so that dancing between the gestures stays silent.

left_hand_rises = all_of(
    above("HandLeft", "Head", by=0.08, hysteresis=0.25),
    not_(above("HandRight", "Head")),
    hold_s=0.2,
    refractory_s=2.0,
    name="left-hand-rises",
)

# The Kinect sees the head as one point: a turn shows as the Head leaving the Neck's vertical
# along the shoulders (either way). Turning back through the middle must not count again.
head_turns = offset(
    "Head",
    "Neck",
    along=("ShoulderRight", "ShoulderLeft"),
    beyond=0.05,
    either_way=True,
    hysteresis=0.03,
    hold_s=0.25,
    refractory_s=3.0,
    name="head-turns",
)

right_foot_kicks = above("FootRight", 0.35, hysteresis=0.2, hold_s=0.1, refractory_s=1.5, name="right-foot-kicks")

arms_open = all_of(
    above("HandLeft", "Head", by=0.05), above("HandRight", "Head", by=0.05), hold_s=1.0, name="both-arms-raised"
)

crosses_threshold = inside("SpineBase", Cylinder(THRESHOLD, 0.45), name="walks-to-the-threshold")
returns_to_centre = inside("SpineBase", Cylinder(CENTRE, 0.35), hold_s=0.5, name="returns-to-the-centre")
sinks = below("SpineBase", 0.72, hysteresis=0.08, hold_s=0.5, name="sinks-low")
stillness = still(for_s=4.0, name="stillness")

# Between the cues the cello breathes with the dancer: its expression (CC 11) swells with how
# much her whole body moves, and falls back as she stills.
expression = control(
    cc=11,
    source=quantity_of_motion(),
    range=(0.03, 0.6),
    curve="logarithmic",
    smooth_s=0.6,
    rate_hz=10,
    name="expression",
)

# ------------------------------------------------------------------------------ phrases
# I: the Sarabande as written. II: its melodic fragments. III: the fragments transformed.
# IV: chance in its idiom. V: the opening returns, slowed, and the cadence. Everything stays
# within the cello's range (C2 and up), as the instrument of the piece would play it.

S = PHRASES
phrases = {
    # I. Threshold
    "opening-chords": S["opening-chords"],
    "answer": S["answer"],
    "opening-chord": S["opening-chord"].augment(2),
    # II. Memory
    "descent": S["descent"],
    "ascent": S["ascent"],
    "turn": S["turn"],
    "half-cadence": S["half-cadence"],
    "fragment": one_of({"ascent": 2, "turn": 2, "triplet-turn": 1}),
    "triplet-turn": S["triplet-turn"],
    # III. Mirror
    "opening-mirrored": S["opening-chords"].invert("D3"),
    "chromatic-reversed": S["chromatic"].retrograde(),
    "sequence-stretched": S["sequence"].augment(2),
    "answer-inverted": S["answer"].invert("A3").retrograde(),
    "mirror": one_of({"chromatic-reversed": 2, "answer-inverted": 1}),
    # IV. Chance, kept in the Sarabande's key: the chains walk G major's degrees, so chance never
    # draws a note the suite would not (before, a chain of semitone steps could land on G#4).
    "chance-melody": markov(
        [S[name] for name in MELODIC], notes=12, start_pitch=62, low=54, high=74, scale="G major", name="chance-melody"
    ),
    "chance-low": markov(
        [S[name] for name in MELODIC], notes=6, start_pitch=55, low=53, high=65, scale="G major", name="chance-low"
    ),
    "chance-fragment": humanized(
        one_of(["descent", "turn", "chromatic-reversed", "answer-inverted"]), timing_beats=0.05
    ),
    # V. Return
    "opening-slow": S["opening-chords"].augment(2),
    "d-major": S["d-major-chords"],
    "memory": one_of({"chance-melody": 1, "turn": 1, "descent": 1}),
    "final-cadence": S["final-cadence"],
}

# ------------------------------------------------------------------------------ the score

piece = Piece(
    title="Liminal Space",
    composer="after J. S. Bach, Sarabande BWV 1007",
    description="cello and dance in five sections; the Sarabande meets movement and chance",
    tempo=BPM,
    beats_per_bar=BEATS_PER_BAR,
    quantise="beat",
    program=PROGRAM,
    controls=[expression],
    phrases=phrases,
    sections=[
        Section(
            "I. Threshold",
            when(left_hand_rises, play("opening-chords")),
            when(head_turns, play("answer")),
            when(right_foot_kicks, play("opening-chord", dynamics=1.2)),
            until=Transition(arms_open, after_s=15, timeout_s=60),
            tempo=54,
        ),
        Section(
            "II. Memory",
            when(left_hand_rises, play("descent")),
            when(head_turns, play("fragment")),
            when(right_foot_kicks, play("half-cadence")),
            until=Transition(crosses_threshold, after_s=10, timeout_s=60),
            tempo=60,
        ),
        Section(
            "III. Mirror",
            when(left_hand_rises, play("opening-mirrored")),
            when(head_turns, play("mirror")),
            when(right_foot_kicks, play("sequence-stretched")),
            until=Transition(sinks, after_s=10, timeout_s=60),
            tempo=66,
        ),
        Section(
            "IV. Chance",
            when(left_hand_rises, play("chance-melody")),
            when(head_turns, play("chance-fragment")),
            when(right_foot_kicks, play("chance-low")),
            until=Transition(returns_to_centre, after_s=10, timeout_s=60),
            tempo=72,
        ),
        Section(
            "V. Return",
            when(left_hand_rises, play("opening-slow")),
            when(head_turns, play("memory")),
            when(right_foot_kicks, play("d-major")),
            until=Transition(stillness, after_s=10, timeout_s=60, play="final-cadence"),
            tempo=50,
        ),
    ],
    # The simulated dancer's part: every section's three movements, then its transition.
    choreography=Choreography(
        [
            walk_to(CENTRE, at=0.0, speed=0.8, face_deg=180),  # wherever she stands, she comes to the centre
            # I. Threshold
            raise_hand("left", at=3.0, hold=1.5),
            turn_head(at=8.0, yaw_deg=60),
            kick("right", at=12.5),
            raise_hand("left", at=16.0, hold=1.5),
            turn_head(at=21.0, yaw_deg=-60),
            kick("right", at=25.5),
            raise_hand("both", at=29.0, hold=2.5),
            # II. Memory
            raise_hand("left", at=36.0, hold=1.5),
            kick("right", at=40.5),
            turn_head(at=44.0, yaw_deg=60),
            raise_hand("left", at=48.5, hold=1.5),
            turn_head(at=53.0, yaw_deg=-60),
            kick("right", at=57.0),
            walk_to(THRESHOLD, at=59.0, speed=0.7),
            # III. Mirror
            raise_hand("left", at=68.5, hold=1.5),
            turn_head(at=73.0, yaw_deg=-60),
            kick("right", at=77.0),
            raise_hand("left", at=81.0, hold=1.5),
            kick("right", at=85.5),
            turn_head(at=89.0, yaw_deg=60),
            squat(at=93.0, depth_m=0.35, hold=2.0),
            # IV. Chance: she roams, and each chance phrase sounds where she is
            walk_to(WANDER[0], at=97.0, speed=1.0),
            raise_hand("left", at=101.0, hold=1.5),
            walk_to(WANDER[1], at=103.0, speed=1.0),
            kick("right", at=106.8),
            turn_head(at=108.5, yaw_deg=60),
            walk_to(WANDER[2], at=111.0, speed=1.0),
            raise_hand("left", at=115.0, hold=1.5),
            turn_head(at=118.5, yaw_deg=-60),
            kick("right", at=121.5),
            walk_to(CENTRE, at=123.5, speed=0.7, face_deg=180),
            # V. Return
            raise_hand("left", at=133.0, hold=2.0),
            turn_head(at=137.5, yaw_deg=-60),
            kick("right", at=141.5),
            raise_hand("left", at=144.5, hold=2.0),
            turn_head(at=149.0, yaw_deg=60),
            kick("right", at=153.0),
            keep_still(at=155.0, duration=8.0),
        ],
        energy=0.35,
    ),
)
