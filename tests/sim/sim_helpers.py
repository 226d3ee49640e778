"""Scenes for the simulator's tests."""

from __future__ import annotations

import numpy as np

from kuatro.sim import Dancer, SensorFaults, SimScene
from kuatro.sim.choreography import Choreography
from kuatro.skeleton import JOINT_INDEX

J = JOINT_INDEX
FPS = 30.0


def solo(moves: list, *, faults: SensorFaults | None = None, n_sensors: int = 3, energy: float = 0.35) -> SimScene:
    """One 1.75 m dancer at the centre facing the first sensor, performing ``moves``."""
    dancer = Dancer(Choreography(moves, energy=energy), height_m=1.75, start=(0.0, 0.0), heading_deg=180.0)
    return SimScene.around(n_sensors, radius_m=3.0, dancers=[dancer], seed=5, faults=faults)


def trajectory(scene: SimScene, t0: float, t1: float, fps: float = FPS) -> tuple[np.ndarray, np.ndarray]:
    """Times and world joints ``(frames, n_dancers, 25, 3)``."""
    ts = np.arange(t0, t1, 1.0 / fps)
    return ts, np.stack([scene.truth(float(t)) for t in ts])
