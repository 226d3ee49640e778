"""Gestures made of gestures: ``all_of`` (``a & b``), ``any_of`` (``a | b``), ``not_`` (``~a``)
and ``sequence`` (``a >> b``). Each composite declares the operator that builds it, which
``Gesture`` looks up: the base class does not import this module."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from kuatro.piece.gestures.base import Gesture, origin
from kuatro.piece.gestures.checks import nonnegative
from kuatro.piece.gestures.motion import Motion
from kuatro.piece.gestures.state import PersonState


class Composite(Gesture):
    """A gesture of ``parts``; its focus (where the sound goes) is the first part's."""

    def __init__(self, *parts: Gesture, **common: Any) -> None:
        where = origin(common)
        if not parts:
            raise where.error(f"{type(self).__name__} needs at least one gesture")
        for p in parts:
            if not isinstance(p, Gesture):
                raise where.error(f"expected a gesture, got {p!r}")
        self.parts = tuple(parts)
        self.focus = self.parts[0].focus
        super().__init__(where=where, **common)

    def children(self) -> tuple[Gesture, ...]:
        return self.parts

    def _focus_points(self, m: Motion) -> np.ndarray:
        return self.parts[0]._focus_points(m)


def _fired_part(parts: tuple[Gesture, ...], m: Motion, row: int, *, held_too: bool) -> Gesture | None:
    """The part that rose at ``m`` for person ``row`` (else, with ``held_too``, one that is held),
    the fastest first: the part a firing reports."""
    risen = [p for p in parts if p.rise(m)[row]]
    if not risen and held_too:
        risen = [p for p in parts if p.held(m)[row]]
    if not risen:
        return None
    return _fastest(risen, m, row)


def _fastest(parts: list[Gesture], m: Motion, row: int) -> Gesture:
    """The part whose focus joint moves fastest for person ``row`` (the first of equals)."""

    def speed(p: Gesture) -> float:
        v = float(m.speed[row, p.focus])
        return -1.0 if math.isnan(v) else v

    return max(parts, key=speed)  # the first of equals: max keeps the first


class AllOf(Composite, operator="&"):
    """Held while every part is held. A firing reports the part whose condition completed last
    (the one that made the whole true): its person, position and speed, as ``any_of`` does."""

    def __init__(self, *parts: Gesture, **common: Any) -> None:
        where = origin(common)
        super().__init__(*parts, where=where, **common)
        # Per part, when it last became held, per person: the latest is the part that fired.
        self._rose = [PersonState(-math.inf) for _ in self.parts]

    def _default_name(self) -> str:
        return "+".join(p.name for p in self.parts)

    def _reset(self) -> None:
        for rose in self._rose:
            rose.clear()

    def level(self, m: Motion) -> np.ndarray:
        out = np.ones(len(m), dtype=bool)
        for p, rose in zip(self.parts, self._rose, strict=True):
            out &= p.held(m)
            risen = p.rise(m)
            if risen.any():
                rose.set(m.user_ids[risen], np.full(int(risen.sum()), m.t))
        return out

    def _part_at(self, m: Motion, row: int) -> Gesture | None:
        ids = m.user_ids[row : row + 1]
        times = [float(rose.get(ids)[0]) for rose in self._rose]
        latest = max(times)
        if latest == -math.inf:  # every part was held before the section began: the first's
            return None
        return _fastest([p for p, t in zip(self.parts, times, strict=True) if t == latest], m, row)


class AnyOf(Composite, operator="|"):
    """Held while at least one part is held: a raise of both hands at once fires once. A firing
    reports the part that fired (its person, position and speed), not the first part's."""

    def _part_at(self, m: Motion, row: int) -> Gesture | None:
        return _fired_part(self.parts, m, row, held_too=True)

    def _default_name(self) -> str:
        return "|".join(p.name for p in self.parts)

    def level(self, m: Motion) -> np.ndarray:
        out = np.zeros(len(m), dtype=bool)
        for p in self.parts:
            out |= p.held(m)
        return out


class Not(Composite, operator="~"):
    """Held while its part is not held (fires when the part is released)."""

    def __init__(self, gesture: Gesture, **common: Any) -> None:
        where = origin(common)
        super().__init__(gesture, where=where, **common)

    def _default_name(self) -> str:
        return f"not-{self.parts[0].name}"

    def level(self, m: Motion) -> np.ndarray:
        return ~self.parts[0].held(m)


class InSequence(Composite, operator=">>"):
    """The parts' rising edges in order, each within ``within_s`` of the one before, by the
    same person; fires on the last one (where the last part's focus is)."""

    pulse = True

    def __init__(self, *parts: Gesture, within_s: float = 2.0, **common: Any) -> None:
        where = origin(common)
        # ``a >> b >> c`` reads as one sequence, not a sequence inside a sequence.
        flat: list[Gesture] = []
        for p in parts:
            if isinstance(p, InSequence) and p.operator == ">>":
                flat.extend(p.parts)
            else:
                flat.append(p)
        self.within_s = nonnegative(within_s, "within_s", where)
        self._stage = PersonState(0.0)
        self._since = PersonState(-math.inf)
        super().__init__(*flat, where=where, **common)
        self.focus = self.parts[-1].focus

    def _default_name(self) -> str:
        return ">".join(p.name for p in self.parts)

    def _reset(self) -> None:
        self._stage.clear()
        self._since.clear()

    def _focus_points(self, m: Motion) -> np.ndarray:
        return self.parts[-1]._focus_points(m)

    def level(self, m: Motion) -> np.ndarray:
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
