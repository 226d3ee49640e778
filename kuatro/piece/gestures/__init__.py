"""Gestures: conditions on the fused, identified skeletons that make sound when a dancer means it.

Every gesture is evaluated once per ``SceneFrame``, vectorised over the people in it, and keeps
per-person state (keyed by server user id). All positions are in the output frame (stage
coordinates, metres, y = height above the floor, when the calibration has a ``stage`` frame);
velocities are finite differences, exponentially smoothed (m/s). The composer's reference is
docs/pieces.md; a piece script builds gestures with ``kuatro.piece.api``.

Modules, from the ground up:

- ``joints``: joint names as a composer writes them; ``directions``: named stage directions;
  ``checks``: checks of numeric options; ``state``: ``PersonState``, per-person memory.
- ``motion``: ``MotionTracker`` → ``Motion``, the frame a gesture reads.
- ``firing``: ``Fire``, what a firing tells the score.
- ``base``: ``Gesture``, the public base class (override ``level``): dwell, edges, ``who``,
  the refractory time, priming at a section's start, and the operators.
- ``thresholds``: ``Threshold``, a signal with hysteresis, under ``heights`` (``Above``,
  ``Below``), ``inside`` (``Inside`` a zone), ``speed`` (``Moves``), ``offsets`` (``Offset``),
  ``distances`` (``Distance``, ``PeopleDistance``).
- ``stillness`` (``Still``), ``hands`` (``Hand``), ``people`` (``Enters``, ``Leaves``).
- ``composition``: ``AllOf`` (``&``), ``AnyOf`` (``|``), ``Not`` (``~``), ``InSequence`` (``>>``).
"""

from __future__ import annotations

from kuatro.piece.gestures.base import Gesture, Who
from kuatro.piece.gestures.composition import AllOf, AnyOf, Composite, InSequence, Not
from kuatro.piece.gestures.distances import Distance, PeopleDistance
from kuatro.piece.gestures.firing import Fire
from kuatro.piece.gestures.hands import Hand
from kuatro.piece.gestures.heights import Above, Below
from kuatro.piece.gestures.inside import Inside
from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import Motion, MotionTracker
from kuatro.piece.gestures.offsets import Offset
from kuatro.piece.gestures.people import Enters, Leaves
from kuatro.piece.gestures.speed import Moves
from kuatro.piece.gestures.state import PersonState
from kuatro.piece.gestures.stillness import Still
from kuatro.piece.gestures.thresholds import Threshold

__all__ = [
    "Above",
    "AllOf",
    "AnyOf",
    "Below",
    "Composite",
    "Distance",
    "Enters",
    "Fire",
    "Gesture",
    "Hand",
    "InSequence",
    "Inside",
    "Leaves",
    "Motion",
    "MotionTracker",
    "Moves",
    "Not",
    "Offset",
    "PeopleDistance",
    "PersonState",
    "Still",
    "Threshold",
    "Who",
    "resolve_joint",
]
