"""Everything a piece script needs, in one import::

    from kuatro.piece.api import *

    left_hand_rises = above("HandLeft", "Head", name="left-hand-rises")
    piece = Piece(
        title="Minimal",
        phrases={"call": phrase("G3 B3 D4*2")},
        sections=[Section("only", when(left_hand_rises, play("call")))],
    )

Gestures (each takes ``name=``, ``who=``, ``refractory_s=``, ``hold_s=``; see
``kuatro.piece.gestures``): ``above``, ``below``, ``inside``, ``moves``, ``still``, ``offset``, ``hand``,
``enters``, ``leaves``, ``distance``, ``people_near``, ``people_apart``, and to compose them
``all_of``/``&``, ``any_of``/``|``, ``not_``/``~``, ``sequence``/``>>``. Zones: ``Box``,
``Cylinder``. The score: ``Piece``, ``Section``, ``Transition``, ``when``, ``play``. Music:
``phrase`` (``kuatro.music``'s notation), and chance drawn from the performance's seed:
``one_of``, ``markov``, ``humanized``. Choreography for the simulated dancer:
``kuatro.sim.choreography``'s moves, when the simulator is installed.
"""

from __future__ import annotations

from collections.abc import Sequence as _Seq
from typing import Any

from ..music import Note, Phrase, parse_pitch, phrase, pitch_name
from .gestures import (
    Above, AllOf, AnyOf, Below, Distance, Enters, Gesture, Hand, Inside, Leaves, Moves, Not,
    Offset, PeopleDistance, Sequence_, Still,
)  # fmt: skip
from .material import Humanized, Markov, Material, OneOf
from .score import Piece, Play, Section, Transition, play, when
from .where import caller
from .zones import Box, Cylinder, Zone


def above(joint: str, ref: str | float, *, by: float = 0.0, hysteresis: float = 0.05, **kw: Any) -> Gesture:
    """``joint`` higher than another joint or a height (metres above the floor) by ``by``."""
    return Above(joint, ref, by=by, hysteresis=hysteresis, where=caller(), **kw)


def below(joint: str, ref: str | float, *, by: float = 0.0, hysteresis: float = 0.05, **kw: Any) -> Gesture:
    """``joint`` lower than another joint or a height by ``by``."""
    return Below(joint, ref, by=by, hysteresis=hysteresis, where=caller(), **kw)


def inside(joint: str, zone: Zone, *, hysteresis: float = 0.05, **kw: Any) -> Gesture:
    """``joint`` inside a ``Box`` or ``Cylinder``."""
    return Inside(joint, zone, hysteresis=hysteresis, where=caller(), **kw)


def moves(joint: str, faster_than: float, *, direction: str | _Seq[float] | None = None, hysteresis: float = 0.4, **kw: Any) -> Gesture:
    """``joint`` faster than ``faster_than`` m/s, optionally in a ``direction``."""
    return Moves(joint, faster_than, direction=direction, hysteresis=hysteresis, where=caller(), **kw)


def still(joint: str | None = None, *, for_s: float = 2.0, within_m: float = 0.08, **kw: Any) -> Gesture:
    """``joint`` (or the whole body) still — within ``within_m`` of one place — for ``for_s``
    (``median_s=`` and ``ignore=`` tune the filtering of sensor jitter, see ``Still``)."""
    return Still(joint, for_s=for_s, within_m=within_m, where=caller(), **kw)


def offset(
    joint: str, ref: str, *, along: Any, beyond: float, either_way: bool = False, hysteresis: float = 0.02, **kw: Any
) -> Gesture:
    """``joint`` away from ``ref`` along an axis (two joints, a direction or a vector) by more
    than ``beyond`` metres: ``offset("Head", "Neck", along=("ShoulderRight", "ShoulderLeft"),
    beyond=0.05, either_way=True)`` is a head turn."""
    return Offset(joint, ref, along=along, beyond=beyond, either_way=either_way, hysteresis=hysteresis, where=caller(), **kw)


def hand(side: str, state: str, *, settle_s: float = 0.15, **kw: Any) -> Gesture:
    """A hand (``"left"``/``"right"``) becomes ``"open"``, ``"closed"`` or ``"lasso"``."""
    return Hand(side, state, settle_s=settle_s, where=caller(), **kw)


def enters(**kw: Any) -> Gesture:
    """A person enters the stage."""
    return Enters(where=caller(), **kw)


def leaves(**kw: Any) -> Gesture:
    """A person leaves the stage."""
    return Leaves(where=caller(), **kw)


def distance(a: str, b: str, *, below: float | None = None, above: float | None = None, hysteresis: float = 0.05, **kw: Any) -> Gesture:
    """Two joints of one person closer than ``below`` (or farther than ``above``) metres."""
    return Distance(a, b, below=below, above=above, hysteresis=hysteresis, where=caller(), **kw)


def people_near(within: float, *, joint: str | None = None, hysteresis: float = 0.1, **kw: Any) -> Gesture:
    """A person within ``within`` metres of another person."""
    return PeopleDistance(below=within, joint=joint, hysteresis=hysteresis, where=caller(), **kw)


def people_apart(beyond: float, *, joint: str | None = None, hysteresis: float = 0.1, **kw: Any) -> Gesture:
    """A person farther than ``beyond`` metres from everyone else."""
    return PeopleDistance(above=beyond, joint=joint, hysteresis=hysteresis, where=caller(), **kw)


def all_of(*gestures: Gesture, **kw: Any) -> Gesture:
    """Held while every gesture is held (``a & b``)."""
    return AllOf(*gestures, where=caller(), **kw)


def any_of(*gestures: Gesture, **kw: Any) -> Gesture:
    """Held while any gesture is held (``a | b``)."""
    return AnyOf(*gestures, where=caller(), **kw)


def not_(gesture: Gesture, **kw: Any) -> Gesture:
    """Held while ``gesture`` is not (``~g``): fires when it is released."""
    return Not(gesture, where=caller(), **kw)


def sequence(*gestures: Gesture, within_s: float = 2.0, **kw: Any) -> Gesture:
    """The gestures one after the other, each within ``within_s`` of the previous (``a >> b``)."""
    return Sequence_(*gestures, within_s=within_s, where=caller(), **kw)


def one_of(items: Any, *, repeat: bool = False, name: str = "") -> Material:
    """A weighted choice at each trigger: ``one_of({"opening": 3, "answer": 1})`` or
    ``one_of(["a", "b", "c"])``; never the same twice running unless ``repeat``."""
    return OneOf(items, repeat=repeat, name=name, where=caller())


def markov(phrases: Any, *, notes: int = 8, start_pitch: int | None = None, low: int = 36, high: int = 84, order: int = 1, name: str = "markov") -> Material:
    """A new phrase in the idiom of ``phrases`` at each trigger (a Markov chain over their
    melodic steps)."""
    return Markov(phrases, notes=notes, start_pitch=start_pitch, low=low, high=high, order=order, name=name, where=caller())


def humanized(material: Any, *, timing_beats: float = 0.02, velocity: float = 6.0) -> Material:
    """``material`` with small random deviations of timing and loudness each time."""
    return Humanized(material, timing_beats=timing_beats, velocity=velocity, where=caller())


__all__ = [
    "Piece", "Section", "Transition", "Play", "when", "play",
    "Phrase", "Note", "phrase", "pitch_name", "parse_pitch", "one_of", "markov", "humanized",
    "Gesture", "Box", "Cylinder", "Zone",
    "above", "below", "inside", "moves", "still", "offset", "hand", "enters", "leaves", "distance",
    "people_near", "people_apart", "all_of", "any_of", "not_", "sequence",
]  # fmt: skip

try:  # choreography for the simulated dancer
    from ..sim import choreography as _choreography

    for _name in getattr(_choreography, "__all__", ()):
        if _name not in globals():
            globals()[_name] = getattr(_choreography, _name)
            __all__.append(_name)
    choreography = _choreography
    __all__.append("choreography")
except ImportError:
    pass
