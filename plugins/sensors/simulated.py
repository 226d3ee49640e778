"""The ``simulated`` sensor: virtual depth sensors watching simulated dancers
(``kuatro.sim``), so that every part of Kuatro runs without hardware."""

from __future__ import annotations

from collections.abc import Callable

import kuatro
from kuatro.sim.sensor import SimulatedSensor


@kuatro.hookimpl
def register_sensors(register: Callable[[type], None]) -> None:
    register(SimulatedSensor)
