"""Distances: between two joints of one person, and between people (metres)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from kuatro.piece.gestures.base import origin
from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.thresholds import Threshold, distance_thresholds


class Distance(Threshold):
    """The distance between two joints of one person ``below`` (or ``above``) metres;
    released ``hysteresis`` metres beyond."""

    def __init__(
        self,
        a: str,
        b: str,
        *,
        below: float | None = None,
        above: float | None = None,
        hysteresis: float = 0.05,
        **common: Any,
    ) -> None:
        where = origin(common)
        self.a, self.b = resolve_joint(a, where), resolve_joint(b, where)
        self.focus = self.a
        self.names = (a, b)
        self.closer, self.on, self.off = distance_thresholds("distance", below, above, hysteresis, where)
        super().__init__(where=where, **common)

    def _default_name(self) -> str:
        return f"{self.names[0]}-{'near' if self.closer else 'far-from'}-{self.names[1]}"

    def _signal(self, m: Motion) -> np.ndarray:
        d = np.linalg.norm(m.positions[:, self.a] - m.positions[:, self.b], axis=-1)
        return -d if self.closer else d


class PeopleDistance(Threshold):
    """A person within ``below`` (or beyond ``above``) metres of the nearest other person,
    measured between their ``joint``s (the body centre by default); released ``hysteresis``
    metres beyond."""

    def __init__(
        self,
        *,
        below: float | None = None,
        above: float | None = None,
        joint: str | None = None,
        hysteresis: float = 0.1,
        **common: Any,
    ) -> None:
        where = origin(common)
        self.joint = resolve_joint(joint, where) if joint is not None else None
        if self.joint is not None:
            self.focus = self.joint
        self.closer, self.on, self.off = distance_thresholds("people distance", below, above, hysteresis, where)
        super().__init__(where=where, **common)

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
