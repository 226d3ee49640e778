"""Gestures: conditions on the fused, identified skeletons that make sound when a dancer means it.

Every gesture is evaluated once per ``SceneFrame``, vectorised over the people in it, and keeps
per-person state (keyed by server user id):

- a *held* level with **hysteresis** (separate on and off thresholds, so a hand hovering at the
  threshold does not chatter), optionally a dwell time ``hold_s`` before it counts;
- a **rising edge** (held now, not held before) — that is what fires;
- a **refractory time** after each firing during which it cannot fire again.

Together they keep the paper's "Midas touch" away: the dancer can dance without every movement
making sound. Gestures compose with ``&``, ``|``, ``~`` and ``>>`` (a sequence), and say whose
movement counts with ``who``: ``"any"`` person (one firing at a time), ``"each"`` person
(independently), ``"all"`` people together, or the ``k``-th person to appear (``who=0``).

All positions are in the output frame (stage coordinates, y = height above the floor, when the
calibration has a ``stage`` frame). Velocities are finite differences, exponentially smoothed.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..scene import SceneFrame
from ..skeleton import HANDS, JOINT_INDEX, JOINTS, TRUNK, HandState
from .where import Where, caller, did_you_mean
from .zones import Zone

Who = str | int

# ---------------------------------------------------------------------------------------------
# Joint names


def _normalise(name: str) -> str:
    return "".join(ch for ch in name.lower() if ch.isalnum())


# "HandLeft", "hand_left", "left-hand" and "left hand" all name JOINTS' "HandLeft".
_ALIASES: dict[str, str] = {}
for _joint in JOINTS:
    _ALIASES[_normalise(_joint)] = _joint
    for _side in ("Left", "Right"):
        if _joint.endswith(_side):
            _ALIASES[_normalise(_side + _joint[: -len(_side)])] = _joint


def resolve_joint(name: str, where: Where) -> int:
    """The index in ``JOINTS`` of a joint name; ``PieceError`` at ``where`` for an unknown one."""
    if not isinstance(name, str):
        raise where.error(f"a joint is named by text like 'HandLeft', got {name!r}")
    canonical = _ALIASES.get(_normalise(name))
    if canonical is None:
        hint = did_you_mean(name, JOINTS) or f" (joints are {', '.join(JOINTS)})"
        raise where.error(f"unknown joint {name!r}{hint}")
    return JOINT_INDEX[canonical]


# ---------------------------------------------------------------------------------------------
# Kinematics shared by every gesture of a frame


@dataclass(frozen=True, eq=False)
class Motion:
    """One frame's people with their smoothed velocities; what gestures evaluate.

    Arrays are row-aligned with ``user_ids``. ``order[i]`` is the ordinal of appearance of
    person ``user_ids[i]`` in the performance (0 for the first person seen). ``lost`` holds
    ``(user_id, last centre)`` of the people who left in this frame.
    """

    step: int
    t: float
    dt: float
    user_ids: np.ndarray  # (n,)
    positions: np.ndarray  # (n, 25, 3)
    confidence: np.ndarray  # (n, 25)
    velocity: np.ndarray  # (n, 25, 3) m/s
    speed: np.ndarray  # (n, 25) m/s
    hands: np.ndarray  # (n, 2)
    centres: np.ndarray  # (n, 3)
    order: np.ndarray  # (n,)
    new_users: frozenset[int] = frozenset()
    lost: tuple[tuple[int, tuple[float, float, float]], ...] = ()

    def __len__(self) -> int:
        return len(self.user_ids)


def _centres(positions: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Body centres ``(n, 3)``: mean of the reported trunk joints, else of all reported joints."""
    pts = np.where((confidence > 0)[..., None], positions, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        trunk = np.nanmean(pts[:, TRUNK], axis=1)
        every = np.nanmean(pts, axis=1)
    return np.where(np.isnan(trunk), every, trunk)


class MotionTracker:
    """Turns successive ``SceneFrame``s into ``Motion``s: velocities by finite differences,
    smoothed with time constant ``smoothing_s`` (a first-order low-pass, so that sensor noise
    does not read as movement)."""

    def __init__(self, smoothing_s: float = 0.08) -> None:
        self.smoothing_s = smoothing_s
        self._pos: dict[int, np.ndarray] = {}
        self._vel: dict[int, np.ndarray] = {}
        self._centre: dict[int, np.ndarray] = {}
        self._order: dict[int, int] = {}
        self._last_t: float | None = None
        self._step = 0

    def update(self, frame: SceneFrame) -> Motion:
        ids = np.asarray(frame.user_ids, dtype=np.int64)
        n = len(ids)
        pos = np.asarray(frame.positions, dtype=np.float64).reshape(n, len(JOINTS), 3)
        conf = np.asarray(frame.confidence, dtype=np.float64).reshape(n, len(JOINTS))
        pos = np.where((conf > 0)[..., None], pos, np.nan)
        dt = 0.0 if self._last_t is None else float(frame.t - self._last_t)
        self._last_t = float(frame.t)
        keys = ids.tolist()
        nan = np.full((len(JOINTS), 3), np.nan)
        zero = np.zeros((len(JOINTS), 3))
        prev_pos = np.stack([self._pos.get(k, nan) for k in keys]) if n else np.zeros((0, len(JOINTS), 3))
        prev_vel = np.stack([self._vel.get(k, zero) for k in keys]) if n else np.zeros((0, len(JOINTS), 3))
        if dt > 0:
            raw = (pos - prev_pos) / dt
            alpha = 1.0 - math.exp(-dt / self.smoothing_s) if self.smoothing_s > 0 else 1.0
            # A joint missing now or before has no difference: its velocity decays to rest.
            vel = np.where(np.isnan(raw), prev_vel * (1.0 - alpha), prev_vel + alpha * (raw - prev_vel))
        else:
            vel = prev_vel
        for i, k in enumerate(keys):
            self._pos[k], self._vel[k] = pos[i], vel[i]
            if k not in self._order:
                self._order[k] = len(self._order)
        centres = _centres(pos, conf) if n else np.zeros((0, 3))
        for i, k in enumerate(keys):
            if not np.isnan(centres[i]).any():
                self._centre[k] = centres[i]
        lost = []
        for k in frame.lost_users:
            c = self._centre.pop(int(k), None)
            self._pos.pop(int(k), None)
            self._vel.pop(int(k), None)
            lost.append((int(k), tuple(float(v) for v in c) if c is not None else (math.nan,) * 3))
        motion = Motion(
            step=self._step, t=float(frame.t), dt=dt, user_ids=ids, positions=pos, confidence=conf,
            velocity=vel, speed=np.linalg.norm(vel, axis=-1), hands=np.asarray(frame.hands).reshape(n, 2),
            centres=centres, order=np.array([self._order[k] for k in keys], dtype=np.int64),
            new_users=frozenset(int(u) for u in frame.new_users), lost=tuple(lost),
        )  # fmt: skip
        self._step += 1
        return motion


# ---------------------------------------------------------------------------------------------
# Per-person state


class PersonState:
    """A value per person (server user id), with a default for people not seen yet."""

    def __init__(self, fill: float | bool) -> None:
        self.fill = fill
        self._values: dict[int, float | bool] = {}

    def get(self, ids: np.ndarray, default: np.ndarray | None = None) -> np.ndarray:
        if default is None:
            return np.array([self._values.get(k, self.fill) for k in ids.tolist()], dtype=type(self.fill))
        return np.array([self._values.get(k, d) for k, d in zip(ids.tolist(), default.tolist())], dtype=type(self.fill))

    def set(self, ids: np.ndarray, values: np.ndarray) -> None:
        self._values.update(zip(ids.tolist(), values.tolist()))

    def clear(self) -> None:
        self._values.clear()


@dataclass(frozen=True, slots=True)
class Fire:
    """A gesture firing: who did it, where (the gesture's focus joint), how fast it moved."""

    gesture: Gesture
    t: float
    user_id: int | None  # None when ``who="all"``
    position: tuple[float, float, float] | None
    speed_m_s: float

    @property
    def name(self) -> str:
        return self.gesture.name


# ---------------------------------------------------------------------------------------------
# The base class


def _check_nonnegative(value: float, what: str, where: Where) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise where.error(f"{what} must be a number of seconds or metres, got {value!r}") from None
    if not math.isfinite(v) or v < 0:
        raise where.error(f"{what} must be zero or more, got {value!r}")
    return v

def _distance_thresholds(
    what: str, below: float | None, above: float | None, hysteresis: float, where: Where
) -> tuple[bool, float, float]:
    """``(closer, on, off)`` for a distance gesture given exactly one of ``below``/``above``.
    Closer: the signal is minus the distance, so "on" is still "signal >= on"."""
    if (below is None) == (above is None):
        raise where.error(f"{what} needs exactly one of below= or above= (metres)")
    h = _check_nonnegative(hysteresis, "hysteresis", where)
    closer = below is not None
    limit = _check_nonnegative(below if below is not None else above, "distance", where)  # type: ignore[arg-type]
    return (closer, -limit, -limit - h) if closer else (closer, limit, limit - h)



class Gesture:
    """Base of gestures. Subclasses override ``_level`` (per-person held state, hysteresis
    included) and say which joint is their focus (where the sound is placed)."""

    #: A pulse fires whenever it is held (events like entering), not only on a rising edge.
    pulse: ClassVar[bool] = False
    focus: int = JOINT_INDEX["SpineMid"]

    def __init__(
        self,
        *,
        name: str | None = None,
        who: Who = "any",
        refractory_s: float = 0.5,
        hold_s: float = 0.0,
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        if not (who in ("any", "each", "all") or (isinstance(who, int) and not isinstance(who, bool) and who >= 0)):
            raise self.where.error(f"who must be 'any', 'each', 'all' or a person's number (0, 1, ...), got {who!r}")
        self.who: Who = who
        self.refractory_s = _check_nonnegative(refractory_s, "refractory_s", self.where)
        self.hold_s = _check_nonnegative(hold_s, "hold_s", self.where)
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

    # -- what subclasses provide --------------------------------------------------------------

    def _default_name(self) -> str:
        return type(self).__name__.lower()

    def _level(self, m: Motion) -> np.ndarray:
        """Held state per person ``(n,)`` bool, hysteresis applied."""
        raise NotImplementedError

    def children(self) -> tuple[Gesture, ...]:
        return ()

    def _reset(self) -> None:
        """Forget timers (called when a section begins)."""

    # -- the shared machinery ------------------------------------------------------------------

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
        level = np.asarray(self._level(m), dtype=bool)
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
                return [Fire(self, t, None, _tuple(centre), 0.0 if math.isnan(speed) else speed)]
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
            speed = float(m.speed[r, self.focus])
            out.append(Fire(self, t, int(m.user_ids[r]), _tuple(pts[r]), 0.0 if math.isnan(speed) else speed))
        return out

    def _focus_points(self, m: Motion) -> np.ndarray:
        pts = m.positions[:, self.focus]
        return np.where(np.isnan(pts), m.centres, pts)

    # -- composition ---------------------------------------------------------------------------

    def named(self, name: str) -> Gesture:
        """Give this gesture its name in the events (``"left-hand-rises"``); returns it."""
        self.name = name
        return self

    def __and__(self, other: Gesture) -> Gesture:
        return AllOf(self, other, where=caller())

    def __or__(self, other: Gesture) -> Gesture:
        return AnyOf(self, other, where=caller())

    def __invert__(self) -> Gesture:
        return Not(self, where=caller())

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} at {self.where}>"


def _tuple(p: np.ndarray) -> tuple[float, float, float] | None:
    if np.isnan(p).any():
        return None
    return (float(p[0]), float(p[1]), float(p[2]))


# ---------------------------------------------------------------------------------------------
# Threshold gestures: a signal per person, on above ``on``, off below ``off``


class Threshold(Gesture):
    """Held when ``signal >= on``, released when ``signal <= off`` (``off < on``); a NaN
    signal (joint not seen) keeps the state."""

    on: float = 0.0
    off: float = 0.0

    def __init__(self, **kw: object) -> None:
        super().__init__(**kw)  # type: ignore[arg-type]
        self._state = PersonState(False)

    def _signal(self, m: Motion) -> np.ndarray:
        raise NotImplementedError

    def _level(self, m: Motion) -> np.ndarray:
        s = self._signal(m)
        old = self._state.get(m.user_ids)
        with np.errstate(invalid="ignore"):
            held = np.where(s >= self.on, True, np.where(s <= self.off, False, old))
        self._state.set(m.user_ids, held)
        return held


def _height(ref: str | float, where: Where) -> tuple[int | None, float]:
    if isinstance(ref, str):
        return resolve_joint(ref, where), 0.0
    try:
        h = float(ref)
    except (TypeError, ValueError):
        raise where.error(f"expected a joint name or a height in metres, got {ref!r}") from None
    if not math.isfinite(h):
        raise where.error(f"a height must be finite, got {ref!r}")
    return None, h


def _ref_name(ref: str | float) -> str:
    return ref if isinstance(ref, str) else f"{float(ref):g}m"


class Above(Threshold):
    """``joint`` higher than ``ref`` (another joint or a height, metres) by ``by``; released
    when it is ``hysteresis`` lower again."""

    def __init__(self, joint: str, ref: str | float, *, by: float = 0.0, hysteresis: float = 0.05, **kw: object) -> None:
        where = kw.pop("where", None) or caller()
        self.joint_name, self.ref_name = joint, _ref_name(ref)
        self.focus = resolve_joint(joint, where)  # type: ignore[arg-type]
        self.ref_joint, self.ref_height = _height(ref, where)  # type: ignore[arg-type]
        h = _check_nonnegative(hysteresis, "hysteresis", where)  # type: ignore[arg-type]
        self.on, self.off = float(by), float(by) - h
        super().__init__(where=where, **kw)

    def _default_name(self) -> str:
        return f"{self.joint_name}-above-{self.ref_name}"

    def _ref(self, m: Motion) -> np.ndarray:
        if self.ref_joint is None:
            return np.full(len(m), self.ref_height)
        return m.positions[:, self.ref_joint, 1]

    def _signal(self, m: Motion) -> np.ndarray:
        return m.positions[:, self.focus, 1] - self._ref(m)


class Below(Above):
    """``joint`` lower than ``ref`` by ``by``; released when it is ``hysteresis`` higher."""

    def _default_name(self) -> str:
        return f"{self.joint_name}-below-{self.ref_name}"

    def _signal(self, m: Motion) -> np.ndarray:
        return self._ref(m) - m.positions[:, self.focus, 1]


class Inside(Threshold):
    """``joint`` inside ``zone``; released when it is ``hysteresis`` metres outside."""

    def __init__(self, joint: str, zone: Zone, *, hysteresis: float = 0.05, **kw: object) -> None:
        where = kw.pop("where", None) or caller()
        if not isinstance(zone, Zone):
            raise where.error(f"bad zone: expected a Box or a Cylinder, got {zone!r}")  # type: ignore[union-attr]
        self.joint_name, self.zone = joint, zone
        self.focus = resolve_joint(joint, where)  # type: ignore[arg-type]
        self.on, self.off = 0.0, -_check_nonnegative(hysteresis, "hysteresis", where)  # type: ignore[arg-type]
        super().__init__(where=where, **kw)

    def _default_name(self) -> str:
        return f"{self.joint_name}-inside-zone"

    def _signal(self, m: Motion) -> np.ndarray:
        return -self.zone.signed_distance(m.positions[:, self.focus])


_DIRECTIONS = {
    "up": (0.0, 1.0, 0.0), "down": (0.0, -1.0, 0.0),
    "+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0),
}  # fmt: skip


class Moves(Threshold):
    """``joint`` faster than ``faster_than`` m/s — in ``direction`` when given (``"up"``,
    ``"down"``, ``"+x"``, …, ``"horizontal"`` or a vector); released below
    ``(1 - hysteresis)`` of it."""

    def __init__(
        self, joint: str, faster_than: float, *, direction: str | Sequence[float] | None = None,
        hysteresis: float = 0.4, **kw: object,
    ) -> None:  # fmt: skip
        where: Where = kw.pop("where", None) or caller()  # type: ignore[assignment]
        self.joint_name = joint
        self.focus = resolve_joint(joint, where)
        v = _check_nonnegative(faster_than, "faster_than", where)
        if v <= 0:
            raise where.error("faster_than must be a positive speed in m/s")
        h = _check_nonnegative(hysteresis, "hysteresis", where)
        if h >= 1:
            raise where.error(f"hysteresis for a speed is a fraction below 1, got {hysteresis!r}")
        self.on, self.off = v, v * (1.0 - h)
        self.horizontal = direction == "horizontal"
        self.direction: np.ndarray | None = None
        if isinstance(direction, str) and not self.horizontal:
            if direction not in _DIRECTIONS:
                raise where.error(f"unknown direction {direction!r} (use one of {', '.join(_DIRECTIONS)}, horizontal, or a vector)")
            self.direction = np.array(_DIRECTIONS[direction])
        elif direction is not None and not self.horizontal:
            d = np.asarray(direction, dtype=np.float64)
            if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) == 0:
                raise where.error(f"a direction vector has 3 finite numbers, not all zero, got {direction!r}")
            self.direction = d / np.linalg.norm(d)
        self.direction_name = direction if isinstance(direction, str) else ("vector" if direction is not None else "")
        super().__init__(where=where, **kw)

    def _default_name(self) -> str:
        d = f"-{self.direction_name}" if self.direction_name else ""
        return f"{self.joint_name}-moves{d}"

    def _signal(self, m: Motion) -> np.ndarray:
        v = m.velocity[:, self.focus]
        if self.horizontal:
            return np.hypot(v[:, 0], v[:, 2])
        if self.direction is not None:
            return v @ self.direction
        return m.speed[:, self.focus]


class Distance(Threshold):
    """The distance between two joints of one person ``below`` (or ``above``) metres;
    released ``hysteresis`` metres beyond."""

    def __init__(
        self, a: str, b: str, *, below: float | None = None, above: float | None = None,
        hysteresis: float = 0.05, **kw: object,
    ) -> None:  # fmt: skip
        where: Where = kw.pop("where", None) or caller()  # type: ignore[assignment]
        self.a, self.b = resolve_joint(a, where), resolve_joint(b, where)
        self.focus = self.a
        self.names = (a, b)
        self.closer, self.on, self.off = _distance_thresholds("distance", below, above, hysteresis, where)
        super().__init__(where=where, **kw)

    def _default_name(self) -> str:
        return f"{self.names[0]}-{'near' if self.closer else 'far-from'}-{self.names[1]}"

    def _signal(self, m: Motion) -> np.ndarray:
        d = np.linalg.norm(m.positions[:, self.a] - m.positions[:, self.b], axis=-1)
        return -d if self.closer else d


class Offset(Threshold):
    """How far ``joint`` is from ``ref`` along an axis — a body axis from one joint to another
    (``along=("ShoulderRight", "ShoulderLeft")``, the dancer's left) or a fixed direction — is
    beyond ``beyond`` metres (either way when ``either_way``); released ``hysteresis`` short
    of it. A head turn is the Head's offset from the Neck along the shoulders (the Kinect
    reports the head as one point, which moves sideways as the head turns and tilts)."""

    def __init__(
        self, joint: str, ref: str, *, along: tuple[str, str] | str | Sequence[float], beyond: float,
        either_way: bool = False, hysteresis: float = 0.02, **kw: object,
    ) -> None:  # fmt: skip
        where: Where = kw.pop("where", None) or caller()  # type: ignore[assignment]
        self.joint_name, self.ref_name = joint, ref
        self.focus, self.ref = resolve_joint(joint, where), resolve_joint(ref, where)
        self.axis_joints: tuple[int, int] | None = None
        self.axis: np.ndarray | None = None
        if isinstance(along, tuple) and len(along) == 2 and all(isinstance(a, str) for a in along):
            self.axis_joints = (resolve_joint(along[0], where), resolve_joint(along[1], where))
        elif isinstance(along, str):
            if along not in _DIRECTIONS:
                raise where.error(f"unknown direction {along!r} (use one of {', '.join(_DIRECTIONS)}, two joints, or a vector)")
            self.axis = np.array(_DIRECTIONS[along])
        else:
            d = np.asarray(along, dtype=np.float64)
            if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) == 0:
                raise where.error(f"along= takes two joints, a direction or a 3-vector, got {along!r}")
            self.axis = d / np.linalg.norm(d)
        limit = _check_nonnegative(beyond, "beyond", where)
        h = _check_nonnegative(hysteresis, "hysteresis", where)
        self.either_way = bool(either_way)
        self.on, self.off = limit, limit - h
        super().__init__(where=where, **kw)

    def _default_name(self) -> str:
        return f"{self.joint_name}-offset-from-{self.ref_name}"

    def _signal(self, m: Motion) -> np.ndarray:
        d = m.positions[:, self.focus] - m.positions[:, self.ref]
        if self.axis_joints is not None:
            a = m.positions[:, self.axis_joints[1]] - m.positions[:, self.axis_joints[0]]
            with np.errstate(invalid="ignore", divide="ignore"):
                a = a / np.linalg.norm(a, axis=-1, keepdims=True)
            s = np.einsum("ij,ij->i", d, a)
        else:
            s = d @ self.axis
        return np.abs(s) if self.either_way else s


class PeopleDistance(Threshold):
    """A person within ``below`` (or beyond ``above``) metres of the nearest other person,
    measured between their ``joint``s (the body centre by default)."""

    def __init__(
        self, *, below: float | None = None, above: float | None = None, joint: str | None = None,
        hysteresis: float = 0.1, **kw: object,
    ) -> None:  # fmt: skip
        where: Where = kw.pop("where", None) or caller()  # type: ignore[assignment]
        self.joint = resolve_joint(joint, where) if joint is not None else None
        if self.joint is not None:
            self.focus = self.joint
        self.closer, self.on, self.off = _distance_thresholds("people distance", below, above, hysteresis, where)
        super().__init__(where=where, **kw)

    def _default_name(self) -> str:
        return "people-near" if self.closer else "people-apart"

    def _signal(self, m: Motion) -> np.ndarray:
        p = m.centres if self.joint is None else m.positions[:, self.joint]
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
        np.fill_diagonal(d, np.inf)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            nearest = np.nanmin(d, axis=1) if len(m) else np.zeros(0)
        return -nearest if self.closer else nearest


# ---------------------------------------------------------------------------------------------
# Timed gestures


class Still(Gesture):
    """A joint (or the whole body, ``joint=None``) staying within ``within_m`` metres of where
    it was, for ``for_s`` seconds. Moving farther restarts the count from the new place (the
    hysteresis).

    Fused skeletons jitter by a few centimetres, and now and then a joint or a whole limb
    jumps for a moment (an outlier, a left/right swap, a sensor that loses the legs), so
    positions are first filtered — the median of the last ``median_s`` — and the whole body
    counts as still while all but its ``ignore`` most restless joints are: a glitching limb does
    not break stillness, while walking, turning or dancing moves far more joints than that.
    """

    def __init__(
        self, joint: str | None = None, *, for_s: float = 2.0, within_m: float = 0.08, median_s: float = 0.25,
        ignore: int = 6, **kw: object,
    ) -> None:  # fmt: skip
        where: Where = kw.pop("where", None) or caller()  # type: ignore[assignment]
        self.joint_name = joint
        self.joint = resolve_joint(joint, where) if joint is not None else None
        if self.joint is not None:
            self.focus = self.joint
        self.for_s = _check_nonnegative(for_s, "for_s", where)
        self.within_m = _check_nonnegative(within_m, "within_m", where)
        if self.within_m <= 0:
            raise where.error("within_m must be a positive distance in metres")
        self.median_s = _check_nonnegative(median_s, "median_s", where)
        if not (isinstance(ignore, int) and 0 <= ignore < len(JOINTS)):
            raise where.error(f"ignore is a number of joints 0..{len(JOINTS) - 1}, got {ignore!r}")
        self.ignore = ignore if joint is None else 0
        self._recent: dict[int, list[tuple[float, np.ndarray]]] = {}
        self._anchor: dict[int, np.ndarray] = {}
        self._since = PersonState(0.0)
        super().__init__(where=where, **kw)

    def _default_name(self) -> str:
        return f"{self.joint_name}-still" if self.joint_name else "body-still"

    def _reset(self) -> None:
        self._recent.clear()
        self._anchor.clear()
        self._since.clear()

    def _level(self, m: Motion) -> np.ndarray:
        n = len(m)
        if not n:
            return np.zeros(0, dtype=bool)
        pts = m.positions if self.joint is None else m.positions[:, self.joint : self.joint + 1]
        since = self._since.get(m.user_ids, default=np.full(n, m.t))
        held = np.zeros(n, dtype=bool)
        for i, k in enumerate(m.user_ids.tolist()):  # people, not joints: a handful at most
            recent = self._recent.setdefault(k, [])
            recent.append((m.t, pts[i]))
            while recent[0][0] < m.t - self.median_s:
                recent.pop(0)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                filtered = np.nanmedian(np.stack([p for _, p in recent]), axis=0)
                anchor = self._anchor.get(k, filtered)
                moved = np.sort(np.nan_to_num(np.linalg.norm(filtered - anchor, axis=-1), nan=0.0))
            restless = moved[len(moved) - 1 - self.ignore]
            if restless > self.within_m or k not in self._anchor:
                since[i] = m.t
                # The new anchor keeps the old place for joints not seen now.
                self._anchor[k] = np.where(np.isnan(filtered), anchor, filtered)
            held[i] = m.t - since[i] >= self.for_s - 1e-9
        self._since.set(m.user_ids, since)
        return held


class Hand(Gesture):
    """A hand (``"left"``/``"right"``) in ``state`` (``"open"``, ``"closed"``, ``"lasso"``) for
    ``settle_s``; released when in another state for ``settle_s`` (Kinect hand states flicker)."""

    def __init__(self, side: str, state: str, *, settle_s: float = 0.15, **kw: object) -> None:
        where: Where = kw.pop("where", None) or caller()  # type: ignore[assignment]
        if side not in HANDS:
            raise where.error(f"a hand is 'left' or 'right', got {side!r}")
        try:
            self.state = HandState.parse(state)
        except (ValueError, AttributeError) as e:
            raise where.error(str(e)) from None
        self.side, self.state_name = HANDS.index(side), state
        self.focus = JOINT_INDEX["HandLeft" if side == "left" else "HandRight"]
        self.settle_s = _check_nonnegative(settle_s, "settle_s", where)
        self._timer = PersonState(0.0)  # time in (positive) or out of (negative) the state
        self._state = PersonState(False)
        super().__init__(where=where, **kw)

    def _default_name(self) -> str:
        return f"{HANDS[self.side]}-hand-{self.state_name}"

    def _reset(self) -> None:
        self._timer.clear()

    def _level(self, m: Motion) -> np.ndarray:
        match = m.hands[:, self.side] == int(self.state)
        timer = self._timer.get(m.user_ids)
        timer = np.where(match, np.maximum(timer, 0.0) + m.dt, np.minimum(timer, 0.0) - m.dt)
        self._timer.set(m.user_ids, timer)
        old = self._state.get(m.user_ids)
        eps = 1e-9
        held = np.where(timer >= self.settle_s - eps, True, np.where(timer <= -self.settle_s + eps, False, old))
        if self.settle_s == 0:
            held = match
        self._state.set(m.user_ids, held)
        return held


# ---------------------------------------------------------------------------------------------
# People coming and going


class Enters(Gesture):
    """A person appears (fires once, at their centre)."""

    pulse = True

    def __init__(self, **kw: object) -> None:
        kw.setdefault("refractory_s", 0.0)
        super().__init__(where=kw.pop("where", None) or caller(), **kw)  # type: ignore[arg-type]

    def _default_name(self) -> str:
        return "person-enters"

    def _level(self, m: Motion) -> np.ndarray:
        return np.isin(m.user_ids, list(m.new_users)) if m.new_users else np.zeros(len(m), dtype=bool)

    def _focus_points(self, m: Motion) -> np.ndarray:
        return m.centres


class Leaves(Gesture):
    """A person leaves (no sensor sees them for the grace period); fires at their last centre.
    Only meaningful on its own: inside ``&``/``|`` it is never held (they are gone)."""

    pulse = True

    def __init__(self, **kw: object) -> None:
        kw.setdefault("refractory_s", 0.0)
        super().__init__(where=kw.pop("where", None) or caller(), **kw)  # type: ignore[arg-type]

    def _default_name(self) -> str:
        return "person-leaves"

    def _level(self, m: Motion) -> np.ndarray:
        return np.zeros(len(m), dtype=bool)

    def _compute_fires(self, m: Motion) -> list[Fire]:
        out = []
        for uid, centre in m.lost:
            if self.who == "any" and m.t - self._last_fire_any < self.refractory_s:
                continue
            self._last_fire_any = m.t
            pos = None if any(math.isnan(c) for c in centre) else centre
            out.append(Fire(self, m.t, uid, pos, 0.0))
            if self.who == "any":
                break
        return out


# ---------------------------------------------------------------------------------------------
# Composition


class _Composite(Gesture):
    def __init__(self, *parts: Gesture, **kw: object) -> None:
        where: Where = kw.pop("where", None) or caller()  # type: ignore[assignment]
        if not parts:
            raise where.error(f"{type(self).__name__} needs at least one gesture")
        for p in parts:
            if not isinstance(p, Gesture):
                raise where.error(f"expected a gesture, got {p!r}")
        self.parts = tuple(parts)
        self.focus = self.parts[0].focus
        super().__init__(where=where, **kw)

    def children(self) -> tuple[Gesture, ...]:
        return self.parts

    def _focus_points(self, m: Motion) -> np.ndarray:
        return self.parts[0]._focus_points(m)


class AllOf(_Composite):
    """Held while every part is held."""

    def _default_name(self) -> str:
        return "+".join(p.name for p in self.parts)

    def _level(self, m: Motion) -> np.ndarray:
        out = np.ones(len(m), dtype=bool)
        for p in self.parts:
            out &= p.held(m)
        return out


class AnyOf(_Composite):
    """Held while at least one part is held."""

    def _default_name(self) -> str:
        return "|".join(p.name for p in self.parts)

    def _level(self, m: Motion) -> np.ndarray:
        out = np.zeros(len(m), dtype=bool)
        for p in self.parts:
            out |= p.held(m)
        return out


class Not(_Composite):
    """Held while its part is not held (fires when the part is released)."""

    def _default_name(self) -> str:
        return f"not-{self.parts[0].name}"

    def _level(self, m: Motion) -> np.ndarray:
        return ~self.parts[0].held(m)


class Sequence_(_Composite):
    """The parts' rising edges in order, each within ``within_s`` of the one before, by the
    same person; fires on the last one."""

    pulse = True

    def __init__(self, *parts: Gesture, within_s: float = 2.0, **kw: object) -> None:
        where: Where = kw.pop("where", None) or caller()  # type: ignore[assignment]
        # ``a >> b >> c`` reads as one sequence, not a sequence inside a sequence.
        flat: list[Gesture] = []
        for p in parts:
            if isinstance(p, Sequence_) and p._from_operator:
                flat.extend(p.parts)
            else:
                flat.append(p)
        self.within_s = _check_nonnegative(within_s, "within_s", where)
        self._stage = PersonState(0.0)
        self._since = PersonState(-math.inf)
        super().__init__(*flat, where=where, **kw)
        self.focus = self.parts[-1].focus
        self._from_operator = False

    def _default_name(self) -> str:
        return ">".join(p.name for p in self.parts)

    def _reset(self) -> None:
        self._stage.clear()
        self._since.clear()

    def _focus_points(self, m: Motion) -> np.ndarray:
        return self.parts[-1]._focus_points(m)

    def _level(self, m: Motion) -> np.ndarray:
        rises = np.stack([p.rise(m) for p in self.parts]) if len(m) else np.zeros((len(self.parts), 0), bool)
        stage = self._stage.get(m.user_ids).astype(np.int64)
        since = self._since.get(m.user_ids)
        done = np.zeros(len(m), dtype=bool)
        for i in range(len(m)):  # people, not joints: a handful at most
            k = stage[i]
            if k > 0 and m.t - since[i] > self.within_s:
                k = 0
            if rises[k, i]:
                k += 1
                since[i] = m.t
            elif k > 0 and rises[0, i]:
                k, since[i] = 1, m.t
            if k == len(self.parts):
                done[i], k = True, 0
            stage[i] = k
        self._stage.set(m.user_ids, stage.astype(np.float64))
        self._since.set(m.user_ids, since)
        return done


def _sequence_operator(a: Gesture, b: Gesture) -> Gesture:
    s = Sequence_(a, b, where=caller())
    s._from_operator = True
    return s


Gesture.__rshift__ = _sequence_operator  # type: ignore[method-assign,assignment]
