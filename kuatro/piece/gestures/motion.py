"""Kinematics shared by every gesture of a frame: ``MotionTracker`` turns successive
``SceneFrame``s into ``Motion``s (positions, smoothed velocities, body centres, who came and
who left), which is what a gesture's ``level`` reads."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from kuatro.piece.gestures.joints import lookup_joint, resolve_joint
from kuatro.piece.where import caller
from kuatro.scene import SceneFrame
from kuatro.skeleton import JOINTS, TRUNK


@dataclass(frozen=True, eq=False)
class Motion:
    """One frame's people with their smoothed velocities; what gestures evaluate.

    Arrays are row-aligned with ``user_ids`` (one row per person in the frame). Positions are
    metres in the stage frame (y = height above the floor), NaN where a joint is not seen;
    velocities are m/s. ``order[i]`` is the ordinal of appearance of person ``user_ids[i]`` in
    the performance (0 for the first person seen). ``lost`` holds ``(user_id, last centre)`` of
    the people who left in this frame.
    """

    step: int
    t: float
    dt: float
    user_ids: np.ndarray  # (n,)
    positions: np.ndarray  # (n, 25, 3) m
    confidence: np.ndarray  # (n, 25)
    velocity: np.ndarray  # (n, 25, 3) m/s
    speed: np.ndarray  # (n, 25) m/s
    hands: np.ndarray  # (n, 2) HandState of the left and right hand
    centres: np.ndarray  # (n, 3) m
    order: np.ndarray  # (n,)
    new_users: frozenset[int] = frozenset()
    lost: tuple[tuple[int, tuple[float, float, float]], ...] = ()

    def __len__(self) -> int:
        return len(self.user_ids)

    def joint(self, name: str) -> np.ndarray:
        """Every person's ``name`` joint ``(n, 3)`` in metres (``"HandLeft"``, ``"left hand"``…);
        ``PieceError`` at the script's line for an unknown name."""
        return self.positions[:, _index(name)]

    def joint_speed(self, name: str) -> np.ndarray:
        """Every person's speed of the ``name`` joint ``(n,)`` in m/s (smoothed)."""
        return self.speed[:, _index(name)]


def _index(name: str) -> int:
    index = lookup_joint(name)
    # Only a mistake pays for finding the script's line.
    return resolve_joint(name, caller()) if index is None else index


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
        self._parts = 0
        self._last_t: float | None = None
        self._step = 0

    def cast(self, parts: int) -> None:
        """User ids ``0..parts-1`` are the parts of the choreography (the identity's ``cast``):
        person ``k`` is part ``k`` whenever she enters; everyone else is numbered after them in
        order of entry."""
        self._parts = max(0, int(parts))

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
                cast = 0 <= k < self._parts
                self._order[k] = k if cast else self._parts + sum(1 for o in self._order.values() if o >= self._parts)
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
            step=self._step,
            t=float(frame.t),
            dt=dt,
            user_ids=ids,
            positions=pos,
            confidence=conf,
            velocity=vel,
            speed=np.linalg.norm(vel, axis=-1),
            hands=np.asarray(frame.hands).reshape(n, 2),
            centres=centres,
            order=np.array([self._order[k] for k in keys], dtype=np.int64),
            new_users=frozenset(int(u) for u in frame.new_users),
            lost=tuple(lost),
        )
        self._step += 1
        return motion
