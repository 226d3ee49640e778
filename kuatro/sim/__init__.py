"""Simulated dancers and sensors with ground truth: ``SimScene``, ``SensorPose``,
``SensorFaults``, ``Dancer`` and the choreography vocabulary (``kuatro.sim.choreography``)."""

from __future__ import annotations

from .camera import SensorFaults, SensorPose
from .choreography import Choreography
from .scene import Area, Dancer, SimScene

__all__ = ["Area", "Choreography", "Dancer", "SensorFaults", "SensorPose", "SimScene"]
