"""Choreography: a score of moves that a simulated dancer performs.

```python
from kuatro.sim.choreography import *

score = Choreography([
    raise_hand("left", at=5.0, hold=2.0),      # left hand well above the head, 5.5–7.5 s
    kick("right", at=12.0),                    # right foot fast (> 2 m/s) and high (0.7 m)
    turn_head(at=20.0, yaw_deg=60),            # + looks to the dancer's left
    walk_to((1.0, 2.5), at=25.0, speed=0.8),   # world (x, z) on the floor, metres
    keep_still(at=40.0, duration=3.0),
    hand_state("right", "closed", at=50.0, hold=1.0),
    squat(at=55.0), spin(at=60.0, turns=1),
    leave(at=70.0),                            # out of every sensor's view
    enter(at=80.0),                            # back to where the dancer left from
])
scene = SimScene.around(3, dancers=[score])
```

Timing: a move *begins* at ``at`` (seconds of scene time). Pose moves (``raise_hand``,
``turn_head``, ``squat``, ``hand_state``) blend in over ``ramp`` seconds, hold their pose for
``hold`` seconds and blend out over ``ramp``; ``kick`` lasts 0.9 s. Path moves (``walk_to``,
``face``, ``spin``, ``leave``, ``enter``, ``wander``) happen one after another: one asked to
start while the dancer is still walking or turning starts when that ends. A walk first turns
the dancer towards its target. Between moves the dancer dances gently in place (arms, torso
sway, weight shifts, knee bounce); ``keep_still`` stops that, ``free_dance`` livens it up.
When the first path move is ``enter``, the dancer starts outside every sensor's view.

Head turns: the Kinect reports the head as one point, so ``turn_head`` turns the head *and*
tilts it towards the turn (roll = −0.4 × yaw); the Head joint then moves sideways off the
Neck's vertical by about 0.15 m × sin(0.4 × yaw) plus ~2 cm: 7–8 cm for 60°. Detect it as the
Head − Neck offset projected on the shoulder axis (ShoulderLeft − ShoulderRight): positive when
the dancer looks left.

Hand states: every hand is ``open`` unless a ``hand_state`` move says otherwise; a closed hand
curls its fingers (HandTip moves towards the palm). ``SimScene.hand_states(t)`` gives the truth.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from kuatro.sim.body import Body
from kuatro.sim.motion import CH, EnergySpan, HandSpan, Idle, PathPlan, Performer, envelope, smoothstep
from kuatro.skeleton import HAND_STATE_NAMES, HandState

HANDS_ARG = ("left", "right", "both")


class Stage(Protocol):
    """What a choreography needs to know about the room (a ``SimScene`` provides it)."""

    def exit_point(self, position: np.ndarray) -> np.ndarray:
        """The nearest floor point (x, z) from which no sensor sees the dancer."""
        ...

    def sample_point(self, rng: np.random.Generator) -> np.ndarray:
        """A random floor point in the dancing area."""
        ...

    def audience_heading(self, position: np.ndarray) -> float:
        """The heading (rad) that faces the main sensor from ``position``."""
        ...


@dataclass(frozen=True)
class InSection:
    """A time counted from the start of a section of the piece: ``in_section("III", at=2.0)``
    is two seconds after section III begins. The piece plans it against its planned section
    starts (``kuatro.piece.rehearsal.plan_sections``), so that changing one section's length
    re-times every later move; under ``kuatro perform`` the simulated dancers then follow the
    performance: the move begins that long after the section *really* begins
    (``SimScene.begin_section``)."""

    section: str
    at: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.section, str) or not self.section:
            raise ValueError(f"in_section() names a section of the piece, got {self.section!r}")
        _check_positive("in_section(at=...)", self.at)

    def __repr__(self) -> str:
        return f"in_section({self.section!r}, at={self.at:g})"


def in_section(section: str, at: float = 0.0) -> InSection:
    """A move's time counted from the start of ``section`` (seconds): ``at=in_section("III", 2.0)``."""
    return InSection(section, at)


def _number(name: str, value: object) -> float:
    # "4" is not four seconds: a composer who wrote text meant something else (SPEC: types are
    # checked when the piece is loaded).
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} is a number of seconds, got {value!r}")
    return float(value)


def _check_time(name: str, value: float | InSection) -> float:
    if isinstance(value, InSection):
        return value  # type: ignore[return-value]  # resolved by the piece
    value = _number(name, value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number of seconds, got {value!r}")
    return value


def _check_positive(name: str, value: float) -> float:
    value = _number(name, value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number of seconds, got {value!r}")
    if value < 0:
        raise ValueError(f"{name} must not be negative, got {value}")
    return value


def _sides(hand: str) -> tuple[str, ...]:
    if hand not in HANDS_ARG:
        raise ValueError(f"hand must be one of {', '.join(HANDS_ARG)}, got {hand!r}")
    return ("l", "r") if hand == "both" else (hand[0],)


# ------------------------------------------------------------------------ compiled moves


@dataclass
class _Blend:
    """Channels ``index`` blended towards ``target`` with a ramp-hold-ramp envelope."""

    start: float
    end: float
    ramp: float
    hold: float
    index: np.ndarray
    target: np.ndarray

    def apply(self, t: float, q: np.ndarray) -> None:
        w = envelope(t, self.start, self.ramp, self.hold)
        if w > 0:
            q[self.index] += (self.target - q[self.index]) * w


def _blend(start: float, ramp: float, hold: float, targets: dict[str, float]) -> _Blend:
    index = np.array([CH[k] for k in targets])
    return _Blend(start, start + 2 * ramp + hold, ramp, hold, index, np.array(list(targets.values())))


@dataclass
class _KickTrajectory:
    """The kicking foot's offset: up and forward fast, a short hold, back down."""

    start: float
    end: float
    side: str
    height_m: float
    reach_m: float

    def apply(self, t: float, q: np.ndarray) -> None:
        u = (t - self.start) / (self.end - self.start)
        b = smoothstep(u / 0.3) * (1.0 - smoothstep((u - 0.4) / 0.6))
        q[CH[f"{self.side}_foot_y"]] += self.height_m * b
        q[CH[f"{self.side}_foot_z"]] += self.reach_m * b
        q[CH[f"{self.side}_toe"]] += 0.7 * b


# ---------------------------------------------------------------------------------- moves


class _Compiler:
    """Collects a dancer's compiled moves in time order."""

    def __init__(self, body: Body, plan: PathPlan, stage: Stage, rng: np.random.Generator) -> None:
        self.body = body
        self.plan = plan
        self.stage = stage
        self.rng = rng
        self.moves: list[_Blend | _KickTrajectory] = []
        self.energies: list[EnergySpan] = []
        self.hands: list[HandSpan] = []
        self.left_from: np.ndarray | None = None
        self.home = plan.position.copy()


@dataclass(frozen=True)
class Move:
    """A move of the score, beginning at ``at`` seconds."""

    at: float

    #: True for moves that change where the dancer is or faces (they happen one after another).
    moves_the_body = False

    def length_s(self) -> float:
        """How long the move lasts once begun (0 when it depends on where the dancer is)."""
        return 0.0

    def lead_s(self) -> float:
        """How long before ``at`` the move already shows (a blend that eases in ahead of it)."""
        return 0.0

    def _compile(self, c: _Compiler) -> None:
        raise NotImplementedError


@dataclass(frozen=True)
class RaiseHand(Move):
    hand: str = "left"
    hold: float = 2.0
    ramp: float = 0.5

    def length_s(self) -> float:
        return 2 * self.ramp + self.hold

    def _compile(self, c: _Compiler) -> None:
        targets: dict[str, float] = {}
        for s in _sides(self.hand):
            targets.update(
                {
                    f"{s}_swing": 0.0,
                    f"{s}_elev": 2.95,
                    f"{s}_az": 0.55,
                    f"{s}_twist": 0.0,
                    f"{s}_elbow": 0.2,
                    f"{s}_wrist": 0.15,
                }
            )
        c.moves.append(_blend(self.at, self.ramp, self.hold, targets))


@dataclass(frozen=True)
class Kick(Move):
    leg: str = "right"
    height_m: float = 0.7
    duration_s: float = 0.9

    def length_s(self) -> float:
        return self.duration_s

    def lead_s(self) -> float:
        return min(0.25, self.duration_s / 3) / 2  # the balance blend below

    def _compile(self, c: _Compiler) -> None:
        s = self.leg[0]
        scale = c.body.height_m / 1.75
        rise = self.height_m - c.body.ankle_height_m
        c.moves.append(_KickTrajectory(self.at, self.at + self.duration_s, s, rise, 0.55 * scale))
        standing_side = 1.0 if s == "r" else -1.0  # + shifts the pelvis to the dancer's left
        ramp = min(0.25, self.duration_s / 3)
        balance = {
            "shift": 0.05 * standing_side,
            "bend": -0.15,
            "l_elev": 0.9,
            "l_az": 1.4,
            "r_elev": 0.9,
            "r_az": 1.4,
            "l_swing": 0.0,
            "r_swing": 0.0,
        }
        c.moves.append(_blend(self.at - ramp / 2, ramp, self.duration_s - ramp, balance))


@dataclass(frozen=True)
class TurnHead(Move):
    yaw_deg: float = 60.0
    pitch_deg: float = 0.0
    hold: float = 2.0
    ramp: float = 0.4

    def length_s(self) -> float:
        return 2 * self.ramp + self.hold

    def _compile(self, c: _Compiler) -> None:
        yaw = math.radians(self.yaw_deg)
        targets = {"head_yaw": yaw, "head_roll": -0.4 * yaw, "head_pitch": math.radians(self.pitch_deg)}
        c.moves.append(_blend(self.at, self.ramp, self.hold, targets))


@dataclass(frozen=True)
class Squat(Move):
    depth_m: float = 0.3
    hold: float = 1.0
    ramp: float = 0.8

    def length_s(self) -> float:
        return 2 * self.ramp + self.hold

    def _compile(self, c: _Compiler) -> None:
        targets = {"drop": self.depth_m, "bend": 0.35, "tilt_fwd": 0.25}
        for s in "lr":
            targets.update({f"{s}_swing": 1.3, f"{s}_elev": 0.1, f"{s}_elbow": 0.25})
        c.moves.append(_blend(self.at, self.ramp, self.hold, targets))


@dataclass(frozen=True)
class HandStateMove(Move):
    hand: str = "right"
    state: str = "closed"
    hold: float = 1.0

    def length_s(self) -> float:
        return self.hold

    def lead_s(self) -> float:
        return min(0.12, self.hold / 2)  # the fingers curl ahead of the state

    def _compile(self, c: _Compiler) -> None:
        state = HandState.parse(self.state)
        curl = {HandState.CLOSED: 1.9, HandState.LASSO: 0.9}.get(state, 0.15)
        for s in _sides(self.hand):
            c.hands.append(HandSpan(self.at, self.at + self.hold, 0 if s == "l" else 1, state))
            ramp = min(0.12, self.hold / 2)
            c.moves.append(_blend(self.at - ramp, ramp, self.hold, {f"{s}_curl": curl}))


@dataclass(frozen=True)
class KeepStill(Move):
    duration: float = 3.0

    def length_s(self) -> float:
        return self.duration

    def lead_s(self) -> float:
        return 0.3  # the idle dance fades out ahead of the stillness

    def _compile(self, c: _Compiler) -> None:
        c.energies.append(EnergySpan(self.at - 0.3, self.at + self.duration, 0.0))


@dataclass(frozen=True)
class FreeDance(Move):
    duration: float = 10.0
    energy: float = 1.0

    def length_s(self) -> float:
        return self.duration

    def _compile(self, c: _Compiler) -> None:
        c.energies.append(EnergySpan(self.at, self.at + self.duration, self.energy, ramp_s=1.0))


@dataclass(frozen=True)
class WalkTo(Move):
    point: tuple[float, float] = (0.0, 0.0)
    speed: float = 0.8
    face_deg: float | None = None
    moves_the_body = True

    def _compile(self, c: _Compiler) -> None:
        end = c.plan.walk(self.at, self.point, self.speed)
        if self.face_deg is not None:
            c.plan.face(end, math.radians(self.face_deg))


@dataclass(frozen=True)
class Face(Move):
    heading_deg: float | None = None
    toward: tuple[float, float] | None = None
    moves_the_body = True

    def _compile(self, c: _Compiler) -> None:
        if self.toward is not None:
            d = np.asarray(self.toward, dtype=float) - c.plan.position
            heading = math.atan2(d[0], d[1])
        elif self.heading_deg is not None:
            heading = math.radians(self.heading_deg)
        else:
            heading = c.stage.audience_heading(c.plan.position)
        c.plan.face(self.at, heading)


@dataclass(frozen=True)
class Spin(Move):
    turns: float = 1.0
    duration_s: float = 2.0
    moves_the_body = True

    def length_s(self) -> float:
        return self.duration_s

    def _compile(self, c: _Compiler) -> None:
        start = c.plan.begin(self.at)
        c.plan.spin(start, self.turns, self.duration_s)
        arms = {
            "l_elev": 1.35,
            "l_az": 1.5,
            "l_elbow": 0.2,
            "r_elev": 1.35,
            "r_az": 1.5,
            "r_elbow": 0.2,
            "l_swing": 0.0,
            "r_swing": 0.0,
        }
        ramp = min(0.4, self.duration_s / 3)
        c.moves.append(_blend(start, ramp, self.duration_s - ramp, arms))


@dataclass(frozen=True)
class Leave(Move):
    speed: float = 1.0
    moves_the_body = True

    def _compile(self, c: _Compiler) -> None:
        c.left_from = c.plan.position.copy()
        c.plan.walk(self.at, tuple(c.stage.exit_point(c.plan.position)), self.speed)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Enter(Move):
    to: tuple[float, float] | None = None
    speed: float = 0.8
    moves_the_body = True

    def destination(self, c: _Compiler) -> np.ndarray:
        if self.to is not None:
            return np.asarray(self.to, dtype=float)
        return c.left_from if c.left_from is not None else c.home

    def _compile(self, c: _Compiler) -> None:
        to = self.destination(c)
        end = c.plan.walk(self.at, (float(to[0]), float(to[1])), self.speed)
        c.plan.face(end, c.stage.audience_heading(to))
        c.left_from = None


@dataclass(frozen=True)
class Wander(Move):
    """Free dance wandering the area: walks to random spots, dances and gestures in between."""

    duration: float = 3600.0
    seed: int = 0
    moves_the_body = True

    def length_s(self) -> float:
        return self.duration

    def _compile(self, c: _Compiler) -> None:
        rng = np.random.default_rng([self.seed, 0x5EED])
        end = self.at + self.duration
        t = c.plan.begin(self.at)
        c.energies.append(EnergySpan(self.at, end, 1.0, ramp_s=1.0))
        while t < end:
            pause = float(rng.uniform(2.0, 6.0))
            gesture = self._gesture(rng, t + float(rng.uniform(0.3, 1.0)))
            if gesture is not None and gesture.at + gesture.length_s() < t + pause:
                gesture._compile(c)
            elif gesture is not None and gesture.moves_the_body:
                gesture._compile(c)
            t = max(t + pause, c.plan.cursor_s)
            if t >= end:
                break
            target = c.stage.sample_point(rng)
            WalkTo(t, (float(target[0]), float(target[1])), float(rng.uniform(0.5, 1.0)))._compile(c)
            t = max(t, c.plan.cursor_s)  # a walk to where she already is takes no time

    @staticmethod
    def _gesture(rng: np.random.Generator, at: float) -> Move | None:
        kind = rng.choice(
            ["none", "raise", "both", "head", "spin", "hand", "squat", "kick"],
            p=[0.3, 0.2, 0.1, 0.12, 0.08, 0.1, 0.05, 0.05],
        )
        side = str(rng.choice(["left", "right"]))
        if kind == "raise":
            return RaiseHand(at, side, hold=float(rng.uniform(0.5, 2.0)))
        if kind == "both":
            return RaiseHand(at, "both", hold=float(rng.uniform(0.5, 1.5)))
        if kind == "head":
            return TurnHead(at, float(rng.choice([-1, 1]) * rng.uniform(30, 70)), hold=float(rng.uniform(0.5, 1.5)))
        if kind == "spin":
            return Spin(at, float(rng.choice([-1, 1])), duration_s=float(rng.uniform(1.5, 2.5)))
        if kind == "hand":
            return HandStateMove(at, side, str(rng.choice(["closed", "lasso"])), hold=float(rng.uniform(0.5, 2.0)))
        if kind == "squat":
            return Squat(at, depth_m=float(rng.uniform(0.15, 0.3)), hold=0.5)
        if kind == "kick":
            return Kick(at, side)
        return None


# ------------------------------------------------------------------ the score's vocabulary


def raise_hand(hand: str = "left", at: float = 0.0, hold: float = 2.0, *, ramp: float = 0.5) -> RaiseHand:
    """Raise ``hand`` (``left``, ``right`` or ``both``) straight up, well above the head."""
    _sides(hand)
    return RaiseHand(_check_time("at", at), hand, _check_positive("hold", hold), _check_positive("ramp", ramp))


def kick(leg: str = "right", at: float = 0.0, *, height_m: float = 0.7) -> Kick:
    """A front kick: the ankle rises to ``height_m`` above the floor and ~0.55 m forward in
    0.27 s (peak foot speed ≈ 4 m/s), then comes back down; 0.9 s in all."""
    if leg not in ("left", "right"):
        raise ValueError(f"leg must be 'left' or 'right', got {leg!r}")
    if not 0.2 <= height_m <= 1.0:
        raise ValueError(f"kick height_m must be within 0.2–1.0 m, got {height_m}")
    return Kick(_check_time("at", at), leg, height_m)


def turn_head(at: float = 0.0, yaw_deg: float = 60.0, *, hold: float = 2.0, pitch_deg: float = 0.0) -> TurnHead:
    """Turn the head ``yaw_deg`` (+ to the dancer's left, −90..90) and tilt it ``pitch_deg``
    (+ down); see the module docstring for how a single Head point shows it."""
    if not -90 <= yaw_deg <= 90 or not -60 <= pitch_deg <= 60:
        raise ValueError(f"turn_head: yaw_deg must be within ±90 and pitch_deg within ±60, got {yaw_deg}, {pitch_deg}")
    return TurnHead(_check_time("at", at), float(yaw_deg), float(pitch_deg), _check_positive("hold", hold))


def squat(at: float = 0.0, *, depth_m: float = 0.3, hold: float = 1.0) -> Squat:
    """Bend the knees so the pelvis drops ``depth_m`` (≤ 0.4 m), arms forward for balance."""
    if not 0.05 <= depth_m <= 0.4:
        raise ValueError(f"squat depth_m must be within 0.05–0.4 m, got {depth_m}")
    return Squat(_check_time("at", at), float(depth_m), _check_positive("hold", hold))


def hand_state(hand: str = "right", state: str = "closed", at: float = 0.0, hold: float = 1.0) -> HandStateMove:
    """Hold ``hand`` (``left``, ``right``, ``both``) ``closed``, ``lasso`` or ``open``."""
    _sides(hand)
    if state not in HAND_STATE_NAMES or state == "unknown":
        raise ValueError(f"hand_state: state must be open, closed or lasso, got {state!r}")
    return HandStateMove(_check_time("at", at), hand, state, _check_positive("hold", hold))


def keep_still(at: float = 0.0, duration: float = 3.0) -> KeepStill:
    """Stand still (no idle dance) for ``duration`` seconds; moves given meanwhile still happen."""
    return KeepStill(_check_time("at", at), _check_positive("duration", duration))


def free_dance(at: float = 0.0, duration: float = 10.0, *, energy: float = 1.0) -> FreeDance:
    """Dance in place more (``energy`` > 0.35, the gentle default) or less for ``duration``."""
    if not 0 <= energy <= 2:
        raise ValueError(f"free_dance energy must be within 0–2, got {energy}")
    return FreeDance(_check_time("at", at), _check_positive("duration", duration), float(energy))


def walk_to(
    point: tuple[float, float], at: float = 0.0, speed: float = 0.8, *, face_deg: float | None = None
) -> WalkTo:
    """Walk to the world floor ``point`` (x, z) at ``speed`` m/s (0.2–2), then optionally face
    ``face_deg`` (0 faces world +z, 90 faces +x)."""
    if not 0.2 <= speed <= 2.0:
        raise ValueError(f"walk speed must be within 0.2–2 m/s, got {speed}")
    x, z = (float(v) for v in point)
    return WalkTo(_check_time("at", at), (x, z), float(speed), face_deg)


def face(at: float = 0.0, heading_deg: float | None = None, *, toward: tuple[float, float] | None = None) -> Face:
    """Turn on the spot to ``heading_deg``, or towards the floor point ``toward``; with neither,
    towards the main sensor (the scene's first)."""
    return Face(_check_time("at", at), heading_deg, None if toward is None else (float(toward[0]), float(toward[1])))


def spin(at: float = 0.0, turns: float = 1.0, *, duration_s: float = 2.0) -> Spin:
    """Spin ``turns`` times (+ counter-clockwise seen from above, i.e. to the left), arms out."""
    if duration_s <= 0.3:
        raise ValueError(f"spin duration_s must be more than 0.3 s, got {duration_s}")
    return Spin(_check_time("at", at), float(turns), float(duration_s))


def leave(at: float = 0.0, *, speed: float = 1.0) -> Leave:
    """Walk to the nearest spot that no sensor sees."""
    return Leave(_check_time("at", at), float(speed))


def enter(at: float = 0.0, to: tuple[float, float] | None = None, *, speed: float = 0.8) -> Enter:
    """Walk back in: to ``to``, or to where the dancer left from (or started), then face the
    main sensor."""
    return Enter(_check_time("at", at), None if to is None else (float(to[0]), float(to[1])), float(speed))


def wander(at: float = 0.0, duration: float = 3600.0, *, seed: int = 0) -> Wander:
    """Free dance that wanders the scene's area: walks to random spots and gestures between."""
    return Wander(_check_time("at", at), _check_positive("duration", duration), int(seed))


def _placed(m: Move, starts: Mapping[str, float], floors: Mapping[str, float]) -> float | None:
    """When move ``m``, timed ``in_section``, begins: ``at`` seconds after its section's start in
    ``starts``, but none of it showing (lead-in included) before its section's floor; None when
    ``starts`` does not have its section."""
    ref: InSection = m.at  # type: ignore[assignment]
    if ref.section not in starts:
        return None
    at = starts[ref.section] + ref.at
    if ref.section in floors:
        at = max(at, floors[ref.section] + m.lead_s())
    return at


class Choreography:
    """A score: moves in time order (given in any order), and the idle ``energy`` between them
    (0 still, 0.35 gentle, 1 dancing)."""

    def __init__(self, moves: Iterable[Move] = (), *, energy: float = 0.35) -> None:
        moves = list(moves)
        for m in moves:
            if not isinstance(m, Move):
                if callable(m) and getattr(m, "__name__", "") in __all__:
                    raise TypeError(f"{m.__name__} is a move maker: call it, e.g. {m.__name__}(at=3.0)")
                raise TypeError(f'a choreography holds moves such as raise_hand("left", at=3.0), got {m!r}')
        #: Moves timed from a section's start (``in_section``), until the piece resolves them.
        self.pending: tuple[Move, ...] = tuple(m for m in moves if isinstance(m.at, InSection))
        self.moves: tuple[Move, ...] = tuple(
            sorted((m for m in moves if not isinstance(m.at, InSection)), key=lambda m: m.at)
        )
        self.energy = float(energy)

    def resolved(
        self,
        starts: Mapping[str, float],
        *,
        waiting: bool = False,
        floors: Mapping[str, float] | None = None,
    ) -> Choreography:
        """This choreography with every ``in_section`` time made absolute by ``starts`` (a
        section's start in seconds); ``ValueError`` for a section it does not know, unless
        ``waiting``: then the moves of a section not in ``starts`` are left out (they wait for
        their section to begin). ``floors``: per section, a time before which none of its moves
        may show (lead-in included); a move that would is put off until then."""
        if not self.pending:
            return self
        out = list(self.moves)
        for m in self.pending:
            at = _placed(m, starts, floors or {})
            if at is None:
                if waiting:
                    continue
                ref: InSection = m.at  # type: ignore[assignment]
                known = ", ".join(starts) or "none"
                raise ValueError(f"{ref!r}: no section {ref.section!r} starts at a planned time (planned: {known})")
            out.append(replace(m, at=at))
        return Choreography(out, energy=self.energy)

    def continued_by(
        self,
        edit: Choreography,
        since: float,
        starts: Mapping[str, float],
        floors: Mapping[str, float] | None = None,
    ) -> Choreography:
        """This choreography until scene time ``since``, ``edit`` from then on (``--watch``):
        the moves of this one that have begun showing by ``since`` (lead-in included, sections
        placed by ``starts`` and ``floors`` as in ``resolved``), then those of ``edit`` that
        begin showing later, or whose section has not begun (not in ``starts``). Moves keep
        their timing as written, so ``resolved`` places them as before; the energy stays this
        one's (it shapes the idle dance throughout, the past included)."""
        floors = floors or {}

        def begun(m: Move) -> bool:
            at = _placed(m, starts, floors) if isinstance(m.at, InSection) else m.at
            return at is not None and at - m.lead_s() < since  # (None: its section has not begun)

        kept = [m for m in (*self.moves, *self.pending) if begun(m)]
        return Choreography(kept + [m for m in (*edit.moves, *edit.pending) if not begun(m)], energy=self.energy)

    @property
    def sections(self) -> frozenset[str]:
        """The sections some move is timed in (``in_section``)."""
        return frozenset(m.at.section for m in self.pending)  # type: ignore[union-attr]

    @classmethod
    def free(cls, seed: int = 0, duration_s: float = 3600.0) -> Choreography:
        """The default: a free dance wandering the area with arm movements."""
        return cls([wander(0.0, duration_s, seed=seed)], energy=1.0)

    @property
    def end_s(self) -> float:
        """When the last move ends, counting walks as instant (their length depends on where the
        dancer is)."""
        if self.pending:
            raise ValueError("the choreography has moves timed in_section(...): only a piece can place them")
        return max((m.at + m.length_s() for m in self.moves), default=0.0)

    @property
    def starts_outside(self) -> bool:
        first = next((m for m in self.moves if m.moves_the_body), None)
        return isinstance(first, Enter)

    def __repr__(self) -> str:
        return f"Choreography({len(self.moves)} moves, energy={self.energy})"

    def compile(
        self,
        body: Body,
        start: tuple[float, float],
        heading: float,
        stage: Stage,
        rng: np.random.Generator,
        *,
        opening: Choreography | None = None,
    ) -> Performer:
        """The dancer's ``Performer``: everything precomputed, pure in ``t`` from here on.

        ``opening``: the choreography whose first path move says whether the dancer starts
        outside every view (default: this one). A scene that places a section's moves only once
        the section begins passes the whole planned choreography, so that the dancer starts
        where she always would and the past stays the same when moves are added later."""
        if self.pending:
            raise ValueError("the choreography has moves timed in_section(...): perform it as part of its piece")
        lead = opening if opening is not None else self
        start_xz = np.asarray(start, dtype=float)
        home = start_xz.copy()
        if lead.starts_outside:
            first = next(m for m in lead.moves if m.moves_the_body)
            assert isinstance(first, Enter)
            target = np.asarray(first.to, dtype=float) if first.to is not None else start_xz
            home = target
            start_xz = stage.exit_point(target)
            d = target - start_xz
            heading = math.atan2(d[0], d[1])
        plan = PathPlan(body, (float(start_xz[0]), float(start_xz[1])), heading)
        c = _Compiler(body, plan, stage, rng)
        c.home = home
        for move in self.moves:
            move._compile(c)
        idle = Idle.seeded(rng)
        return Performer(body, plan, c.moves, c.energies, c.hands, idle, self.energy)


__all__ = [
    "Choreography",
    "Move",
    "Stage",
    "enter",
    "in_section",
    "face",
    "free_dance",
    "hand_state",
    "keep_still",
    "kick",
    "leave",
    "raise_hand",
    "spin",
    "squat",
    "turn_head",
    "walk_to",
    "wander",
]
