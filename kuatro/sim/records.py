"""Take-like records from a simulated scene: every sensor run under a virtual clock, each
message stamped with its capture's timetag (the sensor's own clock), as a take recorded from
those sensors would hold. For tests, benchmarks and ``kuatro perform`` rehearsals.

It lives with the simulator, which sits above calibration (a scene knows its true calibration),
so that ``kuatro.calibration`` never imports ``kuatro.sim``."""

from __future__ import annotations

from typing import Any

from kuatro.calibration.pairing import Observations, Record, observations_from_records
from kuatro.clock import VirtualClock
from kuatro.sim.scene import SimScene
from kuatro.sim.sensor import SimulatedSensor


def scene_records(scene: SimScene, seconds: float, *, start: float = 0.0, **sensor_kwargs: Any) -> list[Record]:
    """``(timetag, address, args)`` of every message every sensor of ``scene`` sends in
    ``seconds``, in time order."""
    records: list[Record] = []
    for pose in scene.poses:
        sensor = SimulatedSensor.from_scene(scene, pose.client_id, start=start, duration_s=seconds, **sensor_kwargs)
        clock = VirtualClock(start)
        for capture in sensor.captures(clock):
            clock.sleep_until(capture.t)
            stamp = capture.timetag
            records.extend((stamp, address, tuple(args)) for address, args in capture.messages)
    records.sort(key=lambda r: r[0])
    return records


def scene_observations(scene: SimScene, seconds: float, **kwargs: Any) -> Observations:
    """The tracks of ``scene_records``."""
    return observations_from_records(scene_records(scene, seconds, **kwargs))
