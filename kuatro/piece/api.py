"""Everything a piece script needs, in one import::

    from kuatro.piece.api import *

    left_hand_rises = above("HandLeft", "Head", name="left-hand-rises")
    piece = Piece(
        title="Minimal",
        phrases={"call": phrase("G3 B3 D4*2")},
        sections=[Section("only", when(left_hand_rises, play("call")))],
    )

The reference, name by name with units and defaults, is docs/pieces.md.

Gestures (each also takes the common options ``name=``, ``who=``, ``refractory_s=``,
``hold_s=``, ``focus=`` of ``Gesture``): ``above``, ``below``, ``inside``, ``moves``, ``still``,
``offset``, ``hand``, ``enters``, ``leaves``, ``distance``, ``people_near``, ``people_apart``,
and to compose them ``all_of``/``&``, ``any_of``/``|``, ``not_``/``~``, ``sequence``/``>>``; a
piece's own gesture subclasses ``Gesture`` and overrides ``level``. Zones: ``Box``,
``Cylinder``. The score: ``Piece``, ``Section``, ``Transition``, ``when``, ``play``. Music:
``phrase`` (``kuatro.music``'s notation); harmony: ``scale``, ``chord`` (``Scale``, ``Chord``);
patterns, streams of values for any parameter and note events to play: ``notes``, ``mini``,
``seq``, ``choose``, ``shuffle``, ``walk``, ``white``, ``series``, ``euclid``, ``stutter``,
``snap`` (``Pattern``, ``NotePattern``, ``Event``); and chance drawn from the performance's
seed: ``one_of``, ``markov``, ``humanized``. Continuous control: ``control``
(to a MIDI CC, pitch bend, aftertouch, the tempo or OSC) and ``follow`` (a phrase's dynamics or
transposition) from the sources ``height``, ``position``, ``distance`` between ``person``s or
``joint``s, ``speed``, ``quantity_of_motion``, ``contraction``, ``hand_closure``.
Choreography for the simulated dancers: ``kuatro.sim.choreography``'s moves (and
``in_section``), when the simulator is installed.

The builders are the classes themselves under the composer's names (``above`` is ``Above``),
so that every option and its default is written once, in the class that uses it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from kuatro.music import Note, Phrase, parse_pitch, phrase, pitch_name
from kuatro.music.patterns import (
    Event,
    NotePattern,
    Pattern,
    choose,
    euclid,
    mini,
    notes,
    seq,
    series,
    shuffle,
    snap,
    stutter,
    walk,
    white,
)
from kuatro.music.scales import Chord, Scale, chord, scale
from kuatro.piece.actions import Moment, call, disable, enable, every, fade, hold, loop, nth, stop
from kuatro.piece.controls import Control, Follow, control, follow
from kuatro.piece.gestures import (
    Above,
    AllOf,
    AnyOf,
    Below,
    Distance,
    Enters,
    Gesture,
    Hand,
    InSequence,
    Inside,
    Leaves,
    Motion,
    Moves,
    Not,
    Offset,
    PeopleDistance,
    PersonState,
    Still,
)
from kuatro.piece.gestures.checks import nonnegative as _nonnegative
from kuatro.piece.material import Humanized, Markov, OneOf
from kuatro.piece.score import Piece, Play, Section, Transition, play, when
from kuatro.piece.sources import Distance as _DistanceSource
from kuatro.piece.sources import (
    Point,
    Source,
    contraction,
    hand_closure,
    height,
    joint,
    person,
    position,
    quantity_of_motion,
    speed,
)
from kuatro.piece.where import caller as _caller
from kuatro.piece.zones import Box, Cylinder, Zone

if TYPE_CHECKING:  # annotations only: ``Any`` is no name of the composer's namespace
    from typing import Any

above = Above
below = Below
inside = Inside
moves = Moves
still = Still
offset = Offset
hand = Hand
enters = Enters
leaves = Leaves


def distance(a: Any, b: Any, **options: Any) -> Any:
    """Between two joints of one dancer: ``distance("HandLeft", "HandRight", below=0.2)`` is
    a gesture (``Distance``: ``below=``/``above=`` metres, ``hysteresis=``, the common options).
    Between two points, ``distance(person(0), person(1))`` or ``distance(joint("HandLeft"),
    joint("HandLeft", who=1))``, it is a continuous source (metres) for ``control``/``follow``."""
    if isinstance(a, Point) or isinstance(b, Point):
        if options:
            raise _caller().error(
                f"distance(person(...), person(...)) is a source and takes no options, got {', '.join(options)}"
            )
        return _DistanceSource(a, b, where=_caller())
    return Distance(a, b, where=_caller(), **options)


all_of = AllOf
any_of = AnyOf
not_ = Not
sequence = InSequence

one_of = OneOf
markov = Markov
humanized = Humanized


def people_near(within: float, **options: Any) -> Gesture:
    """A person within ``within`` metres of the nearest other person (``joint=`` and
    ``hysteresis=`` as ``PeopleDistance``, and the common options)."""
    _nonnegative(within, "people_near(within)", _caller(), unit="metres")
    return PeopleDistance(below=within, **options)


def people_apart(beyond: float, **options: Any) -> Gesture:
    """A person farther than ``beyond`` metres from everyone else (``joint=`` and
    ``hysteresis=`` as ``PeopleDistance``, and the common options)."""
    _nonnegative(beyond, "people_apart(beyond)", _caller(), unit="metres")
    return PeopleDistance(above=beyond, **options)


__all__ = [
    "Piece",
    "Section",
    "Transition",
    "Play",
    "when",
    "play",
    "Phrase",
    "Note",
    "phrase",
    "pitch_name",
    "parse_pitch",
    "one_of",
    "markov",
    "humanized",
    "scale",
    "chord",
    "Scale",
    "Chord",
    "notes",
    "mini",
    "seq",
    "choose",
    "shuffle",
    "walk",
    "white",
    "series",
    "euclid",
    "stutter",
    "snap",
    "Pattern",
    "NotePattern",
    "Event",
    "Gesture",
    "Motion",
    "PersonState",
    "Box",
    "Cylinder",
    "Zone",
    "above",
    "below",
    "inside",
    "moves",
    "still",
    "offset",
    "hand",
    "enters",
    "leaves",
    "distance",
    "people_near",
    "people_apart",
    "all_of",
    "any_of",
    "not_",
    "sequence",
    "control",
    "follow",
    "Control",
    "Follow",
    "Source",
    "Point",
    "person",
    "joint",
    "position",
    "height",
    "speed",
    "quantity_of_motion",
    "contraction",
    "hand_closure",
]

# Cue logic and sounds that last (kuatro.piece.actions).
__all__ += ["hold", "loop", "stop", "fade", "enable", "disable", "every", "nth", "call", "Moment"]

# The module's own helpers stay out of a composer's namespace (``dir``, ``help``, completion):
# ``annotations`` is the __future__ feature (already applied when the module was compiled).
del annotations, TYPE_CHECKING


def _offer_vocabularies() -> None:
    """Offer the names of every installed composer's vocabulary (the ``kuatro.vocabulary``
    entry points: ``choreography`` is the simulator's ``kuatro.sim.choreography``) to
    ``import *``, and each module under its entry point's name. The piece package itself never
    imports the simulator: whatever provides a vocabulary registers it, as a plugin would."""
    from importlib.metadata import entry_points

    for ep in sorted(entry_points(group=_VOCABULARY_GROUP), key=lambda e: e.name):
        try:
            module = ep.load()
        except ImportError:
            continue  # not installed here (an optional part): its names are simply not offered
        for name in getattr(module, "__all__", ()):
            if name not in globals():
                globals()[name] = getattr(module, name)
                __all__.append(name)
        if ep.name not in globals():
            globals()[ep.name] = module
            __all__.append(ep.name)


_VOCABULARY_GROUP = "kuatro.vocabulary"
_offer_vocabularies()
