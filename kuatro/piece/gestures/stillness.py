"""Stillness: a joint, or the whole body, staying in one place for a while."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from kuatro.piece.gestures.base import Gesture, origin
from kuatro.piece.gestures.checks import nonnegative
from kuatro.piece.gestures.joints import resolve_joint
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.state import PersonState
from kuatro.skeleton import JOINTS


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
        self,
        joint: str | None = None,
        *,
        for_s: float = 2.0,
        within_m: float = 0.08,
        median_s: float = 0.25,
        ignore: int = 6,
        **common: Any,
    ) -> None:
        where = origin(common)
        self.joint_name = joint
        self.joint = resolve_joint(joint, where) if joint is not None else None
        if self.joint is not None:
            self.focus = self.joint
        self.for_s = nonnegative(for_s, "for_s", where)
        self.within_m = nonnegative(within_m, "within_m", where)
        if self.within_m <= 0:
            raise where.error("within_m must be a positive distance in metres")
        self.median_s = nonnegative(median_s, "median_s", where)
        if not (isinstance(ignore, int) and 0 <= ignore < len(JOINTS)):
            raise where.error(f"ignore is a number of joints 0..{len(JOINTS) - 1}, got {ignore!r}")
        self.ignore = ignore if joint is None else 0
        self._recent: dict[int, list[tuple[float, np.ndarray]]] = {}
        self._anchor: dict[int, np.ndarray] = {}
        self._since = PersonState(0.0)
        super().__init__(where=where, **common)

    def _default_name(self) -> str:
        return f"{self.joint_name}-still" if self.joint_name else "body-still"

    def _reset(self) -> None:
        self._recent.clear()
        self._anchor.clear()
        self._since.clear()

    def level(self, m: Motion) -> np.ndarray:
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
