"""Zones: a joint inside a ``Box`` or a ``Cylinder`` of the stage (``kuatro.piece.zones``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from kuatro.piece.gestures.base import origin
from kuatro.piece.gestures.checks import nonnegative
from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.thresholds import Threshold
from kuatro.piece.zones import Zone


class Inside(Threshold):
    """``joint`` inside ``zone``; released when it is ``hysteresis`` metres outside."""

    def __init__(self, joint: str, zone: Zone, *, hysteresis: float = 0.05, **common: Any) -> None:
        where = origin(common)
        if not isinstance(zone, Zone):
            raise where.error(f"bad zone: expected a Box or a Cylinder, got {zone!r}")
        self.joint_name, self.zone = joint, zone
        self.focus = resolve_joint(joint, where)
        self.on, self.off = 0.0, -nonnegative(hysteresis, "hysteresis", where)
        super().__init__(where=where, **common)

    def _default_name(self) -> str:
        return f"{self.joint_name}-inside-zone"

    def _signal(self, m: Motion) -> np.ndarray:
        return -self.zone.signed_distance(m.positions[:, self.focus])
