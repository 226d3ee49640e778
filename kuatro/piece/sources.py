"""Sources of continuous control: one number per frame read off the dancers.

A source names *whose* movement it reads by the order of entry (``person(0)`` is the first
person seen in the performance, ``person(1)`` the second, as ``who=0`` of a gesture), and reads
``value(motion)``: a float, NaN while the person (or the joint) is not seen. Every source reads
whole arrays of the frame (people × joints) with numpy; none loops over joints.

```python
height("HandRight", who=1)             # metres above the floor
position("SpineBase", "x")             # metres on the stage's x axis
distance(person(0), person(1))         # metres between two dancers' centres (on the floor)
distance(joint("HandLeft"), joint("HandRight"))  # between two joints of one dancer
speed("HandLeft")                      # m/s, smoothed
quantity_of_motion()                   # mean speed of every joint, m/s
contraction()                          # 0 spread wide … 1 curled up
hand_closure("right")                  # 1 closed, 0 open, 0.5 lasso
```
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.where import Where, caller
from kuatro.skeleton import JOINT_INDEX, HandState

# What `from ... import *` gives: the names a composer uses, not this module's imports.
__all__ = [
    "Contraction",
    "Distance",
    "HandStateSource",
    "Point",
    "Position",
    "QuantityOfMotion",
    "Source",
    "Speed",
    "contraction",
    "hand_closure",
    "height",
    "joint",
    "person",
    "position",
    "quantity_of_motion",
    "speed",
]

AXES = {"x": 0, "y": 1, "z": 2}
# The extremities whose spread from the spine says how open a body is (contraction index).
_EXTREMITIES = np.array([JOINT_INDEX[j] for j in ("Head", "HandLeft", "HandRight", "FootLeft", "FootRight")])
_SPINE = JOINT_INDEX["SpineMid"]
_OPEN_SPREAD_M = 0.95  # mean extremity distance of a dancer with arms and legs spread wide
_CLOSED_SPREAD_M = 0.35  # … and curled up


def _who(who: Any, where: Where) -> int:
    if isinstance(who, bool) or not isinstance(who, int) or who < 0:
        raise where.error(f"who= is a person's number in order of entry (0, 1, ...), got {who!r}")
    return who


def _nanmean_rows(a: np.ndarray) -> np.ndarray:
    """The mean of each row over its finite values (NaN for a row with none), without
    ``np.nanmean``'s warning machinery, which costs more than the sum on the per-frame path."""
    ok = np.isfinite(a)
    count = ok.sum(axis=1)
    total = np.where(ok, a, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / count


def _rows(m: Motion, who: int) -> np.ndarray:
    """The row of person ``who`` (order of entry) in ``m``: an array of 0 or 1 index."""
    return np.flatnonzero(m.order == who)[:1]


class Source:
    """A number read off the dancers each frame (``value``); NaN when it cannot be read."""

    unit = ""

    def __init__(self, where: Where | None = None) -> None:
        self.where = where or caller()

    def value(self, m: Motion) -> float:
        raise NotImplementedError

    @staticmethod
    def _one(values: np.ndarray) -> float:
        return float(values[0]) if len(values) else math.nan

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.describe()}>"

    def describe(self) -> str:
        return type(self).__name__.lower()


class Point:
    """A place on a dancer that ``distance`` measures between: ``person(k)`` (their centre on
    the floor) or ``joint(name, who=k)`` (a joint in 3-D)."""

    def __init__(self, who: int, joint: int | None, where: Where) -> None:
        self.who, self.joint, self.where = who, joint, where

    def points(self, m: Motion) -> np.ndarray:
        """``(0 or 1, 3)`` metres: this point in ``m`` (the centre has its height zeroed)."""
        rows = _rows(m, self.who)
        if self.joint is None:
            c = m.centres[rows].copy()
            c[:, 1] = 0.0  # people are apart on the floor, whatever their height
            return c
        return m.positions[rows, self.joint]

    def describe(self) -> str:
        return f"person {self.who}" + ("" if self.joint is None else f" {_joint_name(self.joint)}")


def _joint_name(index: int) -> str:
    from kuatro.skeleton import JOINTS

    return JOINTS[index]


def person(who: int = 0) -> Point:
    """The ``who``-th person to appear (0 first): their centre on the floor, for ``distance``."""
    where = caller()
    return Point(_who(who, where), None, where)


def joint(name: str, who: int = 0) -> Point:
    """Joint ``name`` of the ``who``-th person, for ``distance``."""
    where = caller()
    return Point(_who(who, where), resolve_joint(name, where), where)


class Position(Source):
    """Joint ``name``'s coordinate on ``axis`` (``"x"``, ``"y"`` height, ``"z"``), metres."""

    unit = "m"

    def __init__(self, name: str, axis: str = "y", *, who: int = 0, where: Where | None = None) -> None:
        super().__init__(where or caller())
        self.joint = resolve_joint(name, self.where)
        if axis not in AXES:
            raise self.where.error(f"axis is 'x', 'y' or 'z', got {axis!r}")
        self.axis, self.who = AXES[axis], _who(who, self.where)

    def value(self, m: Motion) -> float:
        return self._one(m.positions[_rows(m, self.who), self.joint, self.axis])

    def describe(self) -> str:
        return f"person {self.who} {_joint_name(self.joint)} {'xyz'[self.axis]}"


def position(name: str, axis: str = "y", *, who: int = 0) -> Position:
    """Joint ``name``'s coordinate on ``axis`` (metres, stage frame)."""
    return Position(name, axis, who=who, where=caller())


def height(name: str, *, who: int = 0) -> Position:
    """Joint ``name``'s height above the floor (metres)."""
    return Position(name, "y", who=who, where=caller())


class Distance(Source):
    """Metres between two ``Point``s (``person(k)`` or ``joint(name, who=k)``)."""

    unit = "m"

    def __init__(self, a: Point, b: Point, where: Where | None = None) -> None:
        super().__init__(where or caller())
        for p in (a, b):
            if not isinstance(p, Point):
                raise self.where.error(f"distance between person(k) or joint(name, who=k), got {p!r}")
        self.a, self.b = a, b

    def value(self, m: Motion) -> float:
        pa, pb = self.a.points(m), self.b.points(m)
        if not (len(pa) and len(pb)):
            return math.nan
        return float(np.linalg.norm(pa[0] - pb[0]))

    def describe(self) -> str:
        return f"distance {self.a.describe()} – {self.b.describe()}"


class Speed(Source):
    """The smoothed speed of joint ``name`` (m/s)."""

    unit = "m/s"

    def __init__(self, name: str = "SpineMid", *, who: int = 0, where: Where | None = None) -> None:
        super().__init__(where or caller())
        self.joint, self.who = resolve_joint(name, self.where), _who(who, self.where)

    def value(self, m: Motion) -> float:
        return self._one(m.speed[_rows(m, self.who), self.joint])


def speed(name: str = "SpineMid", *, who: int = 0) -> Speed:
    """The speed of joint ``name`` (m/s, smoothed)."""
    return Speed(name, who=who, where=caller())


class QuantityOfMotion(Source):
    """The mean speed of every seen joint of a person (m/s): how much the whole body moves."""

    unit = "m/s"

    def __init__(self, *, who: int = 0, where: Where | None = None) -> None:
        super().__init__(where or caller())
        self.who = _who(who, self.where)

    def value(self, m: Motion) -> float:
        return self._one(_nanmean_rows(m.speed[_rows(m, self.who)]))


def quantity_of_motion(*, who: int = 0) -> QuantityOfMotion:
    """How much the whole body of the ``who``-th person moves: the mean joint speed (m/s)."""
    return QuantityOfMotion(who=who, where=caller())


class Contraction(Source):
    """The contraction index: 0 with head, hands and feet spread far from the spine (mean
    distance 0.95 m or more), 1 curled up (0.35 m or less)."""

    def __init__(self, *, who: int = 0, where: Where | None = None) -> None:
        super().__init__(where or caller())
        self.who = _who(who, self.where)

    def value(self, m: Motion) -> float:
        rows = _rows(m, self.who)
        p = m.positions[rows]
        spread = np.linalg.norm(p[:, _EXTREMITIES] - p[:, _SPINE, None], axis=-1)
        mean = self._one(_nanmean_rows(spread))
        return float(np.clip((_OPEN_SPREAD_M - mean) / (_OPEN_SPREAD_M - _CLOSED_SPREAD_M), 0.0, 1.0))


def contraction(*, who: int = 0) -> Contraction:
    """How curled up the ``who``-th person is: 0 spread wide … 1 curled up."""
    return Contraction(who=who, where=caller())


class HandStateSource(Source):
    """A hand's state: 1 closed, 0 open, 0.5 lasso; NaN when the sensor does not know."""

    _VALUE = np.full(8, np.nan)
    _VALUE[int(HandState.OPEN)] = 0.0
    _VALUE[int(HandState.CLOSED)] = 1.0
    _VALUE[int(HandState.LASSO)] = 0.5

    def __init__(self, side: str = "right", *, who: int = 0, where: Where | None = None) -> None:
        super().__init__(where or caller())
        if side not in ("left", "right"):
            raise self.where.error(f"hand_closure() takes 'left' or 'right', got {side!r}")
        self.side, self.who = (0 if side == "left" else 1), _who(who, self.where)

    def value(self, m: Motion) -> float:
        states = m.hands[_rows(m, self.who), self.side].astype(int)
        return self._one(self._VALUE[np.clip(states, 0, 7)])


def hand_closure(side: str = "right", *, who: int = 0) -> HandStateSource:
    """The ``side`` hand of the ``who``-th person: 1 closed, 0 open, 0.5 lasso."""
    return HandStateSource(side, who=who, where=caller())
