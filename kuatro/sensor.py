"""The sensor plugin interface. A sensor yields body frames (``BodyFrame``: every body it
tracks at one instant, as arrays); ``captures`` gives the same frames as the Client→Server
messages of SPEC.md §2, for ``kuatro client``."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any, ClassVar

from kuatro.bodyframe import BodyFrame
from kuatro.clock import Clock
from kuatro.errors import ConfigError
from kuatro.support.options import NoOptions, build_options, parse_argument_options
from kuatro.wire.client import Capture, ClientEncoder
from kuatro.wire.protocol import Message


class Sensor:
    """Base of sensor plugins. Override ``_frames``; capabilities are class attributes.

    A sensor instance is one client: it speaks for one ``client_id`` (a frame may name another
    when one sensor speaks for several, as a replayed take of many cameras does).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    sensor_type: ClassVar[str] = ""  # sent with /registerDevice
    max_bodies: ClassVar[int] = 6  # bodies it reports at once; the server drops more (SPEC.md §9)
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

    def frames(self, clock: Clock) -> Iterator[BodyFrame]:
        """Body frames in non-decreasing ``t``, starting at ``clock.now()``. Raises
        ``SensorUnavailable`` when the sensor cannot start."""
        return _in_time_order(self, self._frames(clock))

    def _frames(self, clock: Clock) -> Iterator[BodyFrame]:
        """Yield ``BodyFrame``s without sleeping (the caller's scheduler sleeps until each
        ``t``); a frame with no bodies says that everyone seen before is gone."""
        raise NotImplementedError

    def captures(self, clock: Clock) -> Iterator[Capture]:
        """The frames as SPEC.md §2 messages (``kuatro.wire.client``), in non-decreasing ``t``.
        The first capture of each client carries its ``/registerDevice``."""
        return _in_time_order(self, self._captures(clock))

    def _captures(self, clock: Clock) -> Iterator[Capture]:
        """Override only to send recorded messages as they are (a replayed take); such a sensor
        still gives ``_frames`` for the in-process pipeline."""
        encoder = ClientEncoder(self.device_type)
        for frame in self.frames(clock):
            yield encoder.capture(frame, self.client_id)

    def device_type(self, client_id: str) -> str:
        """The ``sensor_type`` that ``client_id`` registers with."""
        return self.sensor_type or self.name

    def register_message(self) -> Message:
        return ("/registerDevice", (self.client_id, self.device_type(self.client_id)))

    def close(self) -> None:
        """Release hardware or files. Called once; safe to call when never started."""


def _in_time_order(sensor: Sensor, items: Iterator[Any]) -> Iterator[Any]:
    last = -math.inf
    for item in items:
        if item.t < last:
            raise ConfigError(f"sensor {sensor.name}: capture times went backwards")
        last = item.t
        yield item


__all__ = ["Sensor"]
