"""Simulated dancers and depth sensors with ground truth, so every part of Kuatro runs (and is
tested) without hardware.

```python
from kuatro.sim import Dancer, SensorFaults, SensorPose, SimScene, scene_sensors
from kuatro.sim.choreography import Choreography, raise_hand, kick, walk_to, leave, enter

score = Choreography([raise_hand("left", at=5.0, hold=2.0), kick("right", at=12.0),
                      walk_to((1.0, 2.5), at=25.0, speed=0.8), leave(at=40.0), enter(at=50.0)])
scene = SimScene.around(3, radius_m=3.0, dancers=[score], seed=1)    # or SimScene.corridor(4)
scene.truth(t)                     # (n_dancers, 25, 3) world joints, floor y = 0, +y up, metres
scene.hand_states(t)               # (n_dancers, 2) HandState values (left, right)
scene.true_calibration("sim0")     # CalibrationSet: camera_k → camera_sim0, stage = sim0 → world
sensors = scene_sensors(scene)     # kuatro.sensor.Sensor, one per pose ("sim0", "sim1", ...)
```

Modules: ``body`` (proportions, forward kinematics), ``motion`` (pose channels, idle dance,
paths and gait), ``choreography`` (the score's vocabulary), ``camera`` (sensor poses, faults,
what a sensor reports), ``scene`` (``SimScene``), ``sensor`` (the ``simulated`` plugin class).
"""

from __future__ import annotations

from kuatro.sim.camera import SensorFaults, SensorPose
from kuatro.sim.choreography import Choreography
from kuatro.sim.scene import Area, Dancer, SimScene
from kuatro.sim.sensor import SimulatedSensor, scene_sensors

__all__ = [
    "Area",
    "Choreography",
    "Dancer",
    "SensorFaults",
    "SensorPose",
    "SimScene",
    "SimulatedSensor",
    "scene_sensors",
]
