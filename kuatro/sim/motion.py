"""How a dancer moves: pose channels, the idle/free dance, paths with a footstep gait, and the
``Performer`` that evaluates one dancer's pose at any time ``t`` (a pure function of ``t``).

A pose is a vector of named channels (``CHANNELS``): pelvis drop and sway, spine, head, each arm
(swing, elevation, azimuth, twist, elbow, wrist, finger curl), foot offsets and an idle heading
offset. The idle dance is a sum of seeded sines per channel scaled by an energy; choreography
moves (``kuatro.sim.choreography``) blend channels towards their targets with smooth envelopes.
Where the dancer is on the floor comes from a ``PathPlan``: stands, turns and straight walks, the
walks with planned footsteps so that the stance foot stays put on the floor.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from kuatro.sim.body import Body
from kuatro.skeleton import HandState

CHANNELS: tuple[str, ...] = (
    "drop",
    "shift",
    "tilt_fwd",
    "tilt_side",
    "bend",
    "side",
    "twist",
    "head_yaw",
    "head_pitch",
    "head_roll",
    "l_swing",
    "l_elev",
    "l_az",
    "l_twist",
    "l_elbow",
    "l_wrist",
    "l_curl",
    "r_swing",
    "r_elev",
    "r_az",
    "r_twist",
    "r_elbow",
    "r_wrist",
    "r_curl",
    "l_foot_x",
    "l_foot_y",
    "l_foot_z",
    "l_toe",
    "r_foot_x",
    "r_foot_y",
    "r_foot_z",
    "r_toe",
    "turn",
)
CH: dict[str, int] = {name: i for i, name in enumerate(CHANNELS)}
N_CHANNELS = len(CHANNELS)

# Standing at rest: arms hanging slightly away from the body, elbows soft, fingers relaxed.
NEUTRAL = np.zeros(N_CHANNELS)
for _s in "lr":
    NEUTRAL[CH[f"{_s}_elev"]] = 0.14
    NEUTRAL[CH[f"{_s}_az"]] = 1.4
    NEUTRAL[CH[f"{_s}_elbow"]] = 0.2
    NEUTRAL[CH[f"{_s}_curl"]] = 0.25

# Idle dance at energy 1: (offset, amplitude, lowest Hz, highest Hz) per channel.
_IDLE: dict[str, tuple[float, float, float, float]] = {
    "drop": (0.03, 0.025, 0.7, 1.1),
    "shift": (0.0, 0.04, 0.12, 0.3),
    "tilt_fwd": (0.0, 0.04, 0.1, 0.3),
    "tilt_side": (0.0, 0.05, 0.12, 0.3),
    "bend": (0.05, 0.1, 0.1, 0.3),
    "side": (0.0, 0.12, 0.1, 0.3),
    "twist": (0.0, 0.25, 0.08, 0.25),
    "head_yaw": (0.0, 0.3, 0.05, 0.2),
    "head_pitch": (0.0, 0.12, 0.1, 0.3),
    "head_roll": (0.0, 0.1, 0.1, 0.3),
    "swing": (0.2, 0.45, 0.2, 0.5),
    "elev": (0.5, 0.5, 0.15, 0.45),
    "az": (-0.3, 0.35, 0.1, 0.3),
    "arm_twist": (0.0, 0.3, 0.1, 0.3),
    "elbow": (0.5, 0.45, 0.2, 0.5),
    "wrist": (0.1, 0.3, 0.2, 0.5),
    "curl": (0.0, 0.1, 0.2, 0.5),
    "turn": (0.0, 0.35, 0.02, 0.06),
}
_IDLE_CHANNEL = {
    "swing": "swing",
    "elev": "elev",
    "az": "az",
    "twist": "arm_twist",
    "elbow": "elbow",
    "wrist": "wrist",
    "curl": "curl",
}
# How much of each channel's idle motion stops while walking (1: all of it).
WALK_FADE = np.full(N_CHANNELS, 0.75)
for _name in ("drop", "shift", "tilt_side", "turn", "l_swing", "r_swing"):
    WALK_FADE[CH[_name]] = 1.0
_LIMITS_LOW = np.full(N_CHANNELS, -np.inf)
_LIMITS_HIGH = np.full(N_CHANNELS, np.inf)
for _s in "lr":
    _LIMITS_LOW[CH[f"{_s}_elev"]], _LIMITS_HIGH[CH[f"{_s}_elev"]] = 0.02, 3.05
    _LIMITS_LOW[CH[f"{_s}_elbow"]], _LIMITS_HIGH[CH[f"{_s}_elbow"]] = 0.03, 2.4
    _LIMITS_LOW[CH[f"{_s}_curl"]], _LIMITS_HIGH[CH[f"{_s}_curl"]] = 0.0, 2.0
_LIMITS_LOW[CH["drop"]] = 0.0

WALK_DROP_M = 0.025  # the pelvis rides a little lower when walking
SWING_LIFT_M = 0.08  # peak ankle lift of a swinging foot (sin²: it leaves and meets the floor at rest)
STEP_LEAD = 0.35  # a foot lands this fraction of a step ahead of the body
RAMP_S = 0.5  # speeding up and slowing down at the ends of a walk


def smoothstep(u: float) -> float:
    """0 → 1 with zero slope at both ends (C1); clamps outside [0, 1]."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * (3.0 - 2.0 * u)


def envelope(t: float, start: float, ramp_s: float, hold_s: float) -> float:
    """0 before ``start``, rising over ``ramp_s`` to 1, 1 for ``hold_s``, falling over ``ramp_s``."""
    if ramp_s <= 0:
        return 1.0 if start <= t <= start + hold_s else 0.0
    return smoothstep((t - start) / ramp_s) * (1.0 - smoothstep((t - start - ramp_s - hold_s) / ramp_s))


def wrap_angle(a: float) -> float:
    """Into (−π, π]."""
    return math.pi - (math.pi - a) % (2 * math.pi)


@dataclass(frozen=True)
class Idle:
    """Seeded oscillators for every channel: ``offset (C,)``, ``amp``, ``freq_hz``, ``phase``
    ``(C, K)``. ``channels(t, energy, walking)`` is the idle pose."""

    offset: np.ndarray
    amp: np.ndarray
    freq_hz: np.ndarray
    phase: np.ndarray

    @classmethod
    def seeded(cls, rng: np.random.Generator) -> Idle:
        k = 2
        offset = np.zeros(N_CHANNELS)
        amp = np.zeros((N_CHANNELS, k))
        lo = np.zeros(N_CHANNELS)
        hi = np.zeros(N_CHANNELS)
        for i, name in enumerate(CHANNELS):
            key = name
            if name[:2] in ("l_", "r_") and name[2:] in _IDLE_CHANNEL:
                key = _IDLE_CHANNEL[name[2:]]
            if key not in _IDLE:
                continue
            off, a, lo[i], hi[i] = _IDLE[key]
            offset[i] = off * rng.uniform(0.6, 1.4)
            amp[i] = a * np.array([0.65, 0.35]) * rng.uniform(0.7, 1.3)
        freq = rng.uniform(lo[:, None], hi[:, None], size=(N_CHANNELS, k)) * np.array([1.0, 2.3])
        phase = rng.uniform(0.0, 2 * np.pi, size=(N_CHANNELS, k))
        return cls(offset, amp, freq, phase)

    @classmethod
    def stack(cls, idles: Sequence[Idle]) -> Idle:
        """Several dancers' oscillators as one batch."""
        if not idles:
            return cls(np.zeros((0, N_CHANNELS)), *(np.zeros((0, N_CHANNELS, 2)) for _ in range(3)))
        return cls(*(np.stack([getattr(i, k) for i in idles]) for k in ("offset", "amp", "freq_hz", "phase")))


def idle_channels(idle: Idle, t: float, energy: np.ndarray, walking: np.ndarray) -> np.ndarray:
    """Idle poses ``(n, C)`` of ``n`` dancers at ``t``, from their oscillators stacked into one
    ``Idle`` with ``(n, C)`` / ``(n, C, K)`` arrays (``Idle.stack``): one array expression."""
    osc = (idle.amp * np.sin(2 * np.pi * idle.freq_hz * t + idle.phase)).sum(axis=-1)
    scale = energy[:, None] * (1.0 - walking[:, None] * WALK_FADE)
    return NEUTRAL + scale * (idle.offset + osc)


def clamp_channels(q: np.ndarray) -> np.ndarray:
    return np.clip(q, _LIMITS_LOW, _LIMITS_HIGH)


# --------------------------------------------------------------------------------- paths


@dataclass(frozen=True)
class Ground:
    """Where a dancer stands at one instant: floor position ``(x, z)``, ``heading`` (rad),
    ``walking`` weight 0..1, distance ``travel_m`` into the current walk, and when walking the
    world ankle targets ``feet (2, 3)`` with ``planted (2,)``: how much each foot stands on the
    floor, 0..1 (a foot is let go of and taken back gradually: a body does not jump)."""

    position: np.ndarray
    heading: float
    walking: float
    travel_m: float
    feet: np.ndarray | None
    planted: np.ndarray


@dataclass
class _Stand:
    t0: float
    t1: float
    position: np.ndarray
    h_from: float
    h_to: float  # not wrapped: a spin turns through whole turns
    approach: bool = False  # a turn before a walk: locomotion weight rises over it

    def at(self, t: float, lateral_m: float, ankle_m: float) -> Ground:
        u = smoothstep((t - self.t0) / (self.t1 - self.t0)) if self.t1 > self.t0 else 1.0
        walking = u if self.approach else 0.0
        return Ground(self.position, self.h_from + (self.h_to - self.h_from) * u, walking, 0.0, None, _PLANTED)


_PLANTED = np.ones(2)


@dataclass
class _Walk:
    t0: float
    t1: float
    start: np.ndarray
    end: np.ndarray
    heading: float
    distance: float
    speed: float
    ramp: float
    step_m: float
    lift: list[np.ndarray] = field(default_factory=list)  # per foot: lift-off times
    land: list[np.ndarray] = field(default_factory=list)
    s_from: list[np.ndarray] = field(default_factory=list)
    s_to: list[np.ndarray] = field(default_factory=list)

    def s(self, t: float) -> float:
        """Distance walked: a trapezoid speed profile (C1)."""
        u, v, r, T = t - self.t0, self.speed, self.ramp, self.t1 - self.t0
        if u <= 0:
            return 0.0
        if u >= T:
            return self.distance
        if u < r:
            return v * u * u / (2 * r)
        if u < T - r:
            return v * (u - r / 2)
        return self.distance - v * (T - u) ** 2 / (2 * r)

    def time_at(self, s: float) -> float:
        """Inverse of ``s``."""
        v, r, T, d = self.speed, self.ramp, self.t1 - self.t0, self.distance
        s = min(max(s, 0.0), d)
        if s < v * r / 2:
            u = math.sqrt(2 * r * s / v)
        elif s < d - v * r / 2:
            u = s / v + r / 2
        else:
            u = T - math.sqrt(max(2 * r * (d - s) / v, 0.0))
        return self.t0 + u

    def plan_steps(self) -> None:
        """Alternate feet, right first: a half step, whole strides, a closing half step, so the
        walk starts and ends with the feet side by side."""
        n = max(1, math.ceil(self.distance / self.step_m - 1e-9))
        step = self.distance / n
        lands = [self.time_at(k * step - STEP_LEAD * step) for k in range(1, n + 1)] + [self.t1]
        targets = [min(k * step, self.distance) for k in range(1, n + 1)] + [self.distance]
        pos = [0.0, 0.0]  # left, right
        prev_land = self.t0
        steps: list[list[tuple[float, float, float, float]]] = [[], []]
        for k, (land, target) in enumerate(zip(lands, targets)):
            foot = 1 if k % 2 == 0 else 0
            lift = self.t0 if k == 0 else prev_land + 0.08 * (land - prev_land)
            if target > pos[foot] + 1e-9:
                steps[foot].append((lift, land, pos[foot], target))
                pos[foot] = target
            prev_land = land
        for foot in (0, 1):
            arr = np.array(steps[foot]).reshape(-1, 4)
            self.lift.append(arr[:, 0])
            self.land.append(arr[:, 1])
            self.s_from.append(arr[:, 2])
            self.s_to.append(arr[:, 3])

    def _heel_off(self, s_body: float, s_foot: float) -> float:
        """A stance foot's ankle lift: a trailing foot rises on its toes before it swings."""
        behind = (s_body - s_foot) / self.step_m
        return 0.06 * smoothstep((behind - 0.2) / 0.5)

    def at(self, t: float, lateral_m: float, ankle_m: float) -> Ground:
        s_body = self.s(t)
        direction = np.array([math.sin(self.heading), math.cos(self.heading)])
        left = np.array([math.cos(self.heading), -math.sin(self.heading)])
        feet = np.empty((2, 3))
        planted = np.ones(2)
        for foot, side in ((0, 1.0), (1, -1.0)):
            i = int(np.searchsorted(self.lift[foot], t, side="right")) - 1
            if i < 0:
                s_f = 0.0
                lift_m = self._heel_off(s_body, s_f)
            elif t < self.land[foot][i]:
                lift_t, land_t = self.lift[foot][i], self.land[foot][i]
                u = (t - lift_t) / (land_t - lift_t)
                s_f = self.s_from[foot][i] + (self.s_to[foot][i] - self.s_from[foot][i]) * smoothstep(u)
                # The swing rises from where the heel-off had taken the foot, and the floor lets
                # go of it (and takes it back) over the first (last) quarter of the swing.
                heel = self._heel_off(self.s(lift_t), self.s_from[foot][i])
                lift_m = SWING_LIFT_M * math.sin(math.pi * u) ** 2 + heel * (1.0 - smoothstep(u))
                planted[foot] = max(1.0 - smoothstep(4.0 * u), smoothstep(4.0 * u - 3.0))
            else:
                s_f = self.s_to[foot][i]
                lift_m = self._heel_off(s_body, s_f)
            xz = self.start + direction * s_f + left * (side * lateral_m)
            feet[foot] = (xz[0], ankle_m + lift_m, xz[1])
        return Ground(self.start + direction * s_body, self.heading, 1.0, s_body, feet, planted)


class PathPlan:
    """Where a dancer is over time: built in time order (``face``, ``spin``, ``walk``), then
    evaluated with ``at(t)`` for any ``t``. A move that starts while the previous one still runs
    waits for it to end."""

    def __init__(self, body: Body, start: tuple[float, float], heading: float) -> None:
        self.body = body
        self._segments: list[_Stand | _Walk] = []
        self._t0s: list[float] = []
        self.position = np.array(start, dtype=float)
        self.heading = float(heading)
        self.start_position = self.position.copy()
        self.start_heading = self.heading
        self.cursor_s = -math.inf  # when the last segment ends

    def _add(self, seg: _Stand | _Walk) -> None:
        if self._segments and seg.t0 > self.cursor_s:
            self._add_hold(self.cursor_s, seg.t0)
        self._segments.append(seg)
        self._t0s.append(seg.t0)
        self.cursor_s = seg.t1

    def _add_hold(self, t0: float, t1: float) -> None:
        hold = _Stand(t0, t1, self.position.copy(), self.heading, self.heading)
        self._segments.append(hold)
        self._t0s.append(t0)

    def begin(self, at: float) -> float:
        """When a move asked for at ``at`` can start."""
        return max(at, self.cursor_s)

    def face(self, at: float, heading: float, *, duration_s: float | None = None, approach: bool = False) -> float:
        """Turn on the spot (the short way) to ``heading``; returns the end time."""
        t0 = self.begin(at)
        delta = wrap_angle(heading - self.heading)
        if duration_s is None:
            duration_s = max(0.3, abs(delta) / (math.pi / 1.2))
        return self._turn(t0, delta, duration_s, approach)

    def spin(self, at: float, turns: float, duration_s: float) -> float:
        """Turn through ``turns`` whole turns (+ to the left, seen from above)."""
        return self._turn(self.begin(at), 2 * math.pi * turns, duration_s, False)

    def _turn(self, t0: float, delta: float, duration_s: float, approach: bool) -> float:
        seg = _Stand(t0, t0 + duration_s, self.position.copy(), self.heading, self.heading + delta, approach)
        self._add(seg)
        self.heading += delta
        return seg.t1

    def walk(self, at: float, target: tuple[float, float], speed: float) -> float:
        """Turn towards ``target`` and walk there in a straight line; returns the arrival time."""
        target_xz = np.asarray(target, dtype=float)
        delta = target_xz - self.position
        distance = float(np.hypot(*delta))
        if distance < 0.05:
            return self.begin(at)
        heading = math.atan2(delta[0], delta[1])
        t0 = self.face(at, heading, approach=True)
        ramp = min(RAMP_S, distance / speed)
        seg = _Walk(
            t0,
            t0 + distance / speed + ramp,
            self.position.copy(),
            target_xz,
            self.heading,
            distance,
            speed,
            ramp,
            self.body.step_m,
        )
        seg.plan_steps()
        self._add(seg)
        self.position = target_xz.copy()
        # Slow down out of the walk: the locomotion weight falls over a short stand.
        settle = _Settle(seg.t1, seg.t1 + 0.4, self.position.copy(), self.heading, self.heading, travel_m=distance)
        self._segments.append(settle)
        self._t0s.append(settle.t0)
        self.cursor_s = settle.t1
        return seg.t1

    def at(self, t: float) -> Ground:
        lateral, ankle = self.body.foot_lateral_m, self.body.ankle_height_m
        i = bisect.bisect_right(self._t0s, t) - 1
        if i < 0:
            return Ground(self.start_position, self.start_heading, 0.0, 0.0, None, _PLANTED)
        seg = self._segments[i]
        if t > seg.t1:  # after the end of the plan
            return Ground(self.position, self.heading, 0.0, 0.0, None, _PLANTED)
        return seg.at(t, lateral, ankle)


@dataclass
class _Settle(_Stand):
    """The short stand after a walk, with the locomotion weight falling from 1 to 0; the gait's
    phase stays where the walk ended (``travel_m``), so the arms swing back rather than jump."""

    travel_m: float = 0.0

    def at(self, t: float, lateral_m: float, ankle_m: float) -> Ground:
        u = smoothstep((t - self.t0) / (self.t1 - self.t0))
        return Ground(self.position, self.h_from, 1.0 - u, self.travel_m, None, _PLANTED)


# ----------------------------------------------------------------------------- performer


class ChannelMove(Protocol):
    """A compiled move that shapes pose channels between ``start`` and ``end``."""

    start: float
    end: float

    def apply(self, t: float, q: np.ndarray) -> None:
        """Blend this move into the pose channels ``q`` (C,) in place."""
        ...


@dataclass
class EnergySpan:
    """The idle energy is ``level`` (blended in and out over ``ramp_s``) in ``[start, end]``."""

    start: float
    end: float
    level: float
    ramp_s: float = 0.3

    def weight(self, t: float) -> float:
        return envelope(t, self.start, self.ramp_s, max(self.end - self.start - 2 * self.ramp_s, 0.0))


@dataclass
class HandSpan:
    start: float
    end: float
    hand: int
    state: HandState


class _Timeline:
    """Spans sorted by start, looked up by time in O(log n + active)."""

    def __init__(self, spans: Sequence[ChannelMove | EnergySpan | HandSpan]) -> None:
        self.spans = sorted(spans, key=lambda s: s.start)
        self.starts = [s.start for s in self.spans]
        self.longest = max((s.end - s.start for s in self.spans), default=0.0)

    def active(self, t: float) -> list:  # type: ignore[type-arg]
        hi = bisect.bisect_right(self.starts, t)
        lo = bisect.bisect_left(self.starts, t - self.longest)
        return [s for s in self.spans[lo:hi] if s.end >= t]


class Performer:
    """One dancer, compiled: body, path, moves, energies, hand states and idle oscillators."""

    def __init__(
        self,
        body: Body,
        plan: PathPlan,
        moves: Sequence[ChannelMove],
        energies: Sequence[EnergySpan],
        hands: Sequence[HandSpan],
        idle: Idle,
        base_energy: float,
    ) -> None:
        self.body = body
        self.plan = plan
        self.idle = idle
        self.base_energy = base_energy
        self._moves = _Timeline(moves)
        self._energies = _Timeline(energies)
        self._hands = _Timeline(hands)

    def energy(self, t: float) -> float:
        e = self.base_energy
        for span in self._energies.active(t):
            w = span.weight(t)
            e += (span.level - e) * w
        return e

    def shape(self, t: float, q: np.ndarray, ground: Ground) -> None:
        """Add the gait and the moves at ``t`` to idle channels ``q`` (C,) in place."""
        if ground.walking > 0:
            swing = 0.35 * ground.walking * math.sin(math.pi * ground.travel_m / self.body.step_m)
            q[CH["l_swing"]] += swing
            q[CH["r_swing"]] -= swing
        for move in self._moves.active(t):
            move.apply(t, q)

    def hand_states(self, t: float) -> tuple[HandState, HandState]:
        states = [HandState.OPEN, HandState.OPEN]
        for span in self._hands.active(t):
            if span.start <= t:
                states[span.hand] = span.state
        return states[0], states[1]


__all__ = [
    "CH",
    "CHANNELS",
    "ChannelMove",
    "EnergySpan",
    "Ground",
    "HandSpan",
    "Idle",
    "NEUTRAL",
    "PathPlan",
    "Performer",
    "envelope",
    "idle_channels",
    "smoothstep",
    "wrap_angle",
]
