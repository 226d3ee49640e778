"""Clocks. The whole pipeline reads time from a clock that is passed in, so the same code runs in
real time on stage and as fast as possible, deterministically, in tests and under ``--fast``."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """Seconds on one time base (Unix time for the real clock)."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None:
        """Return once ``now() >= t`` (at once when ``t`` is past)."""
        ...


class RealClock:
    """Wall-clock time, for the stage."""

    def now(self) -> float:
        return time.time()

    def sleep_until(self, t: float) -> None:
        delay = t - time.time()
        if delay > 0:
            time.sleep(delay)


class VirtualClock:
    """Time that moves only when someone sleeps: as fast as the machine allows, repeatable."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        if t > self._t:
            self._t = float(t)

    def advance(self, seconds: float) -> None:
        self._t += seconds
