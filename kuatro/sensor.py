"""The sensor plugin interface. A sensor yields captures: the Client→Server messages of one
captured frame (SPEC.md §2), stamped with the capture time."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from .clock import Clock
from .errors import ConfigError
from .options import NoOptions, build_options, parse_argument_options

Message = tuple[str, tuple[Any, ...]]
"""One OSC message: address and arguments exactly as SPEC.md §2 (client_id first)."""


@dataclass(frozen=True, slots=True)
class Capture:
    """One captured frame of one sensor.

    ``t`` is when it happens on the clock that drives the run (a scheduler sleeps until then);
    ``stamp`` is the capture time as the sensor's own clock reads it (it may be skewed), sent as
    the bundle's timetag. ``messages`` are in the order they should be sent.
    """

    t: float
    messages: tuple[Message, ...]
    stamp: float = field(default=math.nan)

    @property
    def timetag(self) -> float:
        return self.t if math.isnan(self.stamp) else self.stamp


class Sensor:
    """Base of sensor plugins. Override ``_captures``; capabilities are class attributes.

    A sensor instance is one client: it speaks for one ``client_id``.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    sensor_type: ClassVar[str] = ""  # sent with /registerDevice
    Options: ClassVar[type] = NoOptions
    #: True for hardware that only runs in real time (it cannot follow a virtual clock).
    realtime_only: ClassVar[bool] = False

    def __init__(
        self,
        argument: str | None = None,
        options: Mapping[str, Any] | None = None,
        *,
        client_id: str | None = None,
        seed: int = 0,
    ) -> None:
        merged = dict(options or {})
        merged.update(self._parse_argument(argument))
        self.argument = argument
        self.options = build_options(self.Options, merged, f"sensors.{self.name}")
        self.client_id = client_id or self.name
        self.seed = seed

    def _parse_argument(self, argument: str | None) -> dict[str, Any]:
        """The ``ARGUMENT`` of ``--sensor NAME:ARGUMENT`` as options; ``key=value,...`` by
        default. A sensor whose argument is a path (``replay:PATH``) overrides this."""
        return parse_argument_options(argument)

    def captures(self, clock: Clock) -> Iterator[Capture]:
        """Captures in non-decreasing ``t``, starting at ``clock.now()``. The first capture
        carries ``/registerDevice``. Raises ``SensorUnavailable`` when the sensor cannot start."""
        last = -math.inf
        for capture in self._captures(clock):
            if capture.t < last:
                raise ConfigError(f"sensor {self.name}: capture times went backwards")
            last = capture.t
            yield capture

    def _captures(self, clock: Clock) -> Iterator[Capture]:
        raise NotImplementedError

    def register_message(self) -> Message:
        return ("/registerDevice", (self.client_id, self.sensor_type or self.name))

    def close(self) -> None:
        """Release hardware or files. Called once; safe to call when never started."""
