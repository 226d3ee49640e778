"""``Gesture``: the public base class of every gesture, and the machinery they share.

A gesture says, once per frame and for every person in it, whether its condition holds: that is
``level(motion)``, the one method a new gesture overrides. The base class turns those levels
into firings that make sound only when a dancer means it:

- optionally a dwell time ``hold_s`` before a level counts;
- a **rising edge** (held now, not held before) — that is what fires; a person seen for the
  first time starts "as they are", and a section starts with what is held already held;
- ``who``: ``"any"`` person (one firing at a time, the lowest user id first), ``"each"`` person
  (independently), ``"all"`` people together, or the ``k``-th person to appear (``who=0``);
- a **refractory time** ``refractory_s`` after each firing during which it cannot fire again.

Together they keep the paper's "Midas touch" away: the dancer can dance without every movement
making sound. Gestures compose with ``&``, ``|``, ``~`` and ``>>`` (see ``composition``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from typing import Any, ClassVar

import numpy as np

from kuatro.piece.gestures.checks import nonnegative
from kuatro.piece.gestures.firing import Fire, point
from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.state import PersonState
from kuatro.piece.where import Where, caller
from kuatro.skeleton import JOINT_INDEX

Who = str | int


def origin(common: dict[str, Any]) -> Where:
    """Where a gesture was written: ``common``'s ``where`` if given (taken out of it), else the
    piece script's line that is building it. A subclass needs it before ``super().__init__``
    to report a mistake in its own options."""
    where: Where | None = common.pop("where", None)
    return where or caller()


class Gesture:
    """A condition on the dancers that fires when it becomes true.

    Subclass it and override ``level``; the constructor's options are every gesture's options::

        class Crouches(Gesture):
            \"\"\"The head lower than 1.2 m above the floor.\"\"\"

            def level(self, m):
                return m.joint("Head")[:, 1] < 1.2

        crouch = Crouches(name="crouches", refractory_s=1.0, focus="Head")

    ``name``: what the events call it (default: the class name, lower case). ``who``: whose
    movement counts (``"any"``, ``"each"``, ``"all"`` or a person's number by order of
    appearance, from 0). ``refractory_s``: seconds after a firing during which it cannot fire
    again. ``hold_s``: seconds the level must hold before it counts. ``focus``: the joint whose
    position places the sound and whose speed sets movement-driven dynamics (default
    ``"SpineMid"``). Mistakes raise ``PieceError`` naming the script's line.
    """

    #: A pulse fires whenever it is held (events like entering), not only on a rising edge.
    pulse: ClassVar[bool] = False
    #: The joint whose position and speed a firing reports (an index of ``kuatro.skeleton.JOINTS``).
    focus: int = JOINT_INDEX["SpineMid"]
    #: The operator (``"&"``, ``"|"``, ``"~"``, ``">>"``) that built this gesture, if any.
    operator: str | None = None
    # The composites the operators build. Each composite declares its own operator
    # (``class AllOf(Composite, operator="&")``), so this module does not import them.
    _operators: ClassVar[dict[str, type[Gesture]]] = {}

    def __init_subclass__(cls, *, operator: str | None = None, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        if operator is not None:
            taken = Gesture._operators.get(operator)
            if taken is not None and taken.__qualname__ != cls.__qualname__:
                raise TypeError(f"the operator {operator} already builds {taken.__qualname__}")
            Gesture._operators[operator] = cls

    def __init__(
        self,
        *,
        name: str | None = None,
        who: Who = "any",
        refractory_s: float = 0.5,
        hold_s: float = 0.0,
        focus: str | None = None,
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        if type(self).level is Gesture.level:
            raise self.where.error(f"{type(self).__name__} is a gesture that must override level(motion)")
        if not (who in ("any", "each", "all") or (isinstance(who, int) and not isinstance(who, bool) and who >= 0)):
            raise self.where.error(f"who must be 'any', 'each', 'all' or a person's number (0, 1, ...), got {who!r}")
        self.who: Who = who
        self.refractory_s = nonnegative(refractory_s, "refractory_s", self.where)
        self.hold_s = nonnegative(hold_s, "hold_s", self.where)
        if focus is not None:
            self.focus = resolve_joint(focus, self.where)
        self.name = name if name is not None else self._default_name()
        if not isinstance(self.name, str) or not self.name:
            raise self.where.error(f"a gesture name is non-empty text, got {self.name!r}")
        self._step = -1
        self._held = np.zeros(0, dtype=bool)
        self._rise = np.zeros(0, dtype=bool)
        self._prev = PersonState(False)
        self._dwell = PersonState(0.0)
        self._fires: list[Fire] = []
        self._fire_step = -1
        self._last_fire = PersonState(-math.inf)
        self._last_fire_any = -math.inf
        self._all_prev = False

    # -- the method a gesture overrides ---------------------------------------------------------

    def level(self, m: Motion) -> np.ndarray:
        """Whether the condition holds now, per person: a bool array ``(len(m),)`` row-aligned
        with ``m.user_ids``. Called once per frame; whatever it remembers between frames (a
        hysteresis, a timer) it keeps per person in a ``PersonState``."""
        raise NotImplementedError  # checked when the gesture is made

    # -- what the built-in gestures refine ------------------------------------------------------

    def _default_name(self) -> str:
        return type(self).__name__.lower()

    def children(self) -> tuple[Gesture, ...]:
        """The gestures this one is made of (composites)."""
        return ()

    def _reset(self) -> None:
        """Forget timers (called when a section begins)."""

    def _focus_points(self, m: Motion) -> np.ndarray:
        pts = m.positions[:, self.focus]
        return np.where(np.isnan(pts), m.centres, pts)

    # -- levels to edges ------------------------------------------------------------------------

    def walk(self) -> Iterator[Gesture]:
        """This gesture and every gesture inside it."""
        yield self
        for child in self.children():
            yield from child.walk()

    def held(self, m: Motion) -> np.ndarray:
        """Per-person held state at ``m`` (computed once per frame)."""
        self._evaluate(m)
        return self._held

    def rise(self, m: Motion) -> np.ndarray:
        """Per-person: became held at ``m`` (a pulse: is held at ``m``)."""
        self._evaluate(m)
        return self._rise

    def _evaluate(self, m: Motion) -> None:
        if self._step == m.step:
            return
        level = np.asarray(self.level(m), dtype=bool)
        if self.hold_s > 0:
            dwell = np.where(level, self._dwell.get(m.user_ids) + m.dt, 0.0)
            self._dwell.set(m.user_ids, dwell)
            level = level & (dwell >= self.hold_s - 1e-9)
        # A person seen for the first time starts "as they are": someone who walks in with a
        # hand up has not raised it.
        prev = self._prev.get(m.user_ids, default=level)
        self._rise = level.copy() if self.pulse else level & ~prev
        self._held = level
        self._prev.set(m.user_ids, level)
        self._step = m.step

    def clear(self) -> None:
        """Forget everything (a new performance begins with this gesture)."""
        for g in self.walk():
            for value in vars(g).values():
                if isinstance(value, PersonState):
                    value.clear()
            g._reset()
            g._step = g._fire_step = -1
            g._fires = []
            g._last_fire_any = -math.inf
            g._all_prev = False

    def prime(self, m: Motion) -> None:
        """Start afresh at ``m`` (a section begins): timers restart, and whatever is held now
        counts as already held, so the movement that ended the last section does not fire here."""
        for g in self.walk():
            g._reset()
            g._dwell.clear()
            g._step = -1
        for g in self.walk():
            g._evaluate(m)
        for g in self.walk():
            if not g.pulse:
                g._rise = np.zeros_like(g._rise)
            g._all_prev = bool(len(m) and g._held.all())
        self._fire_step = m.step
        self._fires = []

    # -- edges to firings: who, and the refractory time -----------------------------------------

    def fires(self, m: Motion) -> list[Fire]:
        """The firings at ``m``, after ``who`` and the refractory time (computed once per frame)."""
        if self._fire_step == m.step:
            return self._fires
        self._fire_step = m.step
        self._fires = self._compute_fires(m)
        return self._fires

    def _compute_fires(self, m: Motion) -> list[Fire]:
        rise = self.rise(m)
        held = self.held(m)
        t = m.t
        if self.who == "all":
            now_all = bool(len(m) and held.all())
            was, self._all_prev = self._all_prev, now_all
            if now_all and (not was or self.pulse) and t - self._last_fire_any >= self.refractory_s:
                self._last_fire_any = t
                pts = self._focus_points(m)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    centre = np.nanmean(pts, axis=0)
                    speed = float(np.nanmax(m.speed[:, self.focus]))
                return [Fire(self, t, None, point(centre), 0.0 if math.isnan(speed) else speed)]
            return []
        rows = np.flatnonzero(rise)
        if isinstance(self.who, int):
            rows = rows[m.order[rows] == self.who]
        if not len(rows):
            return []
        if self.who == "each":
            last = self._last_fire.get(m.user_ids[rows])
            rows = rows[t - last >= self.refractory_s]
            self._last_fire.set(m.user_ids[rows], np.full(len(rows), t))
        else:
            if t - self._last_fire_any < self.refractory_s:
                return []
            # One firing for "any": the person with the lowest id, so that runs are repeatable.
            rows = rows[np.argsort(m.user_ids[rows], kind="stable")[:1]]
            self._last_fire_any = t
        pts = self._focus_points(m)
        out = []
        for r in rows.tolist():
            part = self._part_at(m, r)
            if part is None:
                speed = float(m.speed[r, self.focus])
                out.append(Fire(self, t, int(m.user_ids[r]), point(pts[r]), 0.0 if math.isnan(speed) else speed))
                continue
            # A gesture of parts reports the part that fired: its place and its speed.
            speed = float(m.speed[r, part.focus])
            where_r = point(part._focus_points(m)[r])
            out.append(Fire(self, t, int(m.user_ids[r]), where_r, 0.0 if math.isnan(speed) else speed, part=part.name))
        return out

    def _part_at(self, m: Motion, row: int) -> Gesture | None:
        """For a gesture made of parts: the part that made it fire for person ``row`` (its
        position and speed are the firing's); None for the gesture itself."""
        return None

    # -- composition ----------------------------------------------------------------------------

    def named(self, name: str) -> Gesture:
        """Give this gesture its name in the events (``"left-hand-rises"``); returns it."""
        self.name = name
        return self

    def _compose(self, operator: str, *parts: Gesture) -> Gesture:
        g = Gesture._operators[operator](*parts, where=caller())
        g.operator = operator
        return g

    def __and__(self, other: Gesture) -> Gesture:
        """Held while both are held (``all_of``)."""
        return self._compose("&", self, other)

    def __or__(self, other: Gesture) -> Gesture:
        """Held while either is held (``any_of``)."""
        return self._compose("|", self, other)

    def __invert__(self) -> Gesture:
        """Held while this one is not (``not_``): fires when it is released."""
        return self._compose("~", self)

    def __rshift__(self, other: Gesture) -> Gesture:
        """This one, then ``other`` (``sequence``); ``a >> b >> c`` is one sequence of three."""
        return self._compose(">>", self, other)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} at {self.where}>"
