"""Offsets: how far a joint is from another along an axis — a body axis or a stage direction
(a head turn is the Head's offset from the Neck along the shoulders)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from kuatro.piece.gestures.base import origin
from kuatro.piece.gestures.checks import nonnegative
from kuatro.piece.gestures.directions import DIRECTIONS
from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.thresholds import Threshold


class Offset(Threshold):
    """How far ``joint`` is from ``ref`` along an axis — a body axis from one joint to another
    (``along=("ShoulderRight", "ShoulderLeft")``, the dancer's left) or a fixed direction — is
    beyond ``beyond`` metres (either way when ``either_way``); released ``hysteresis`` short
    of it. A head turn is the Head's offset from the Neck along the shoulders (the Kinect
    reports the head as one point, which moves sideways as the head turns and tilts)."""

    def __init__(
        self,
        joint: str,
        ref: str,
        *,
        along: tuple[str, str] | str | Sequence[float],
        beyond: float,
        either_way: bool = False,
        hysteresis: float = 0.02,
        **common: Any,
    ) -> None:
        where = origin(common)
        self.joint_name, self.ref_name = joint, ref
        self.focus, self.ref = resolve_joint(joint, where), resolve_joint(ref, where)
        self.axis_joints: tuple[int, int] | None = None
        self.axis: np.ndarray | None = None
        if isinstance(along, tuple) and len(along) == 2 and all(isinstance(a, str) for a in along):
            self.axis_joints = (resolve_joint(along[0], where), resolve_joint(along[1], where))
        elif isinstance(along, str):
            if along not in DIRECTIONS:
                raise where.error(
                    f"unknown direction {along!r} (use one of {', '.join(DIRECTIONS)}, two joints, or a vector)"
                )
            self.axis = np.array(DIRECTIONS[along])
        else:
            d = np.asarray(along, dtype=np.float64)
            if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) == 0:
                raise where.error(f"along= takes two joints, a direction or a 3-vector, got {along!r}")
            self.axis = d / np.linalg.norm(d)
        limit = nonnegative(beyond, "beyond", where)
        h = nonnegative(hysteresis, "hysteresis", where)
        self.either_way = bool(either_way)
        self.on, self.off = limit, limit - h
        super().__init__(where=where, **common)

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
