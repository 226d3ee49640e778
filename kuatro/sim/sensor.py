"""``SimulatedSensor``: one virtual sensor of a ``SimScene`` as a Kuatro sensor plugin.

From the command line each ``kuatro client --sensor simulated:sensors=3,index=1,seed=7`` builds
the same scene from its options (same seed → same dancers) and speaks for the pose ``index``;
in-process, ``SimulatedSensor.from_scene(scene, "sim1")``, or ``scene_sensors(scene)`` for all.

Timing: scene time is ``clock.now() − start`` (``start``: when the captures begin, unless the
``start`` option gives a clock time, which lets separately started processes perform in
lockstep). Frames are periodic on the sensor's own clock (30 fps, ``stamp``), which runs a few
milliseconds off and a few ppm fast or slow; ``BodyFrame.t`` is when a frame happens on the run's
clock. Frames are yielded without sleeping: the caller's scheduler sleeps until ``t``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.clock import Clock
from kuatro.sensor import Sensor
from kuatro.sim.camera import SensorFaults, VirtualSensor, observation_frame
from kuatro.sim.scene import SimScene

READ_AHEAD = 15  # frames of ground truth computed at once


@dataclass(frozen=True)
class Options:
    """``--sensor simulated:key=value,...``."""

    sensors: int = 1  # virtual sensors in the scene
    index: int = 0  # which of them this client is (0-based); its client id is sim<index>
    dancers: int = 1
    seed: int | None = None  # default: the run's --seed
    layout: str = "around"  # or "corridor"
    radius_m: float = 3.0  # around: the circle of sensors
    spacing_m: float = 3.2  # corridor: between neighbours
    noise_m: float = 0.01
    outlier_rate: float = 0.02
    duration_s: float | None = None  # stop after this many seconds (default: never)
    start: float | None = None  # clock time of scene time 0 (default: when captures begin)

    def __post_init__(self) -> None:
        if self.layout not in ("around", "corridor"):
            raise ValueError(f"layout must be 'around' or 'corridor', got {self.layout!r}")
        if not 1 <= self.sensors <= 16:
            raise ValueError(f"sensors must be within 1..16, got {self.sensors}")
        if not 0 <= self.index < self.sensors:
            raise ValueError(f"index {self.index} is not one of the {self.sensors} sensors (0..{self.sensors - 1})")
        if not 0 <= self.dancers <= 6:
            raise ValueError(f"dancers must be within 0..6, got {self.dancers}")
        if self.noise_m < 0 or not 0 <= self.outlier_rate <= 1:
            raise ValueError("noise_m must be ≥ 0 and outlier_rate within 0..1")
        if self.duration_s is not None and self.duration_s <= 0:
            raise ValueError(f"duration_s must be positive, got {self.duration_s}")


class SimulatedSensor(Sensor):
    """A virtual depth sensor watching simulated dancers, with ground truth and seeded faults."""

    name = "simulated"
    description = "virtual Kinect-like sensors watching simulated dancers (seeded faults, ground truth)"
    sensor_type = "simulated"
    Options = Options

    def __init__(
        self,
        argument: str | None = None,
        options: Mapping[str, Any] | None = None,
        *,
        client_id: str | None = None,
        seed: int = 0,
        scene: SimScene | None = None,
        start: float | None = None,
        duration_s: float | None = None,
    ) -> None:
        super().__init__(argument, options, client_id=client_id, seed=seed)
        opts: Options = self.options  # type: ignore[assignment]
        if scene is None:
            scene_seed = opts.seed if opts.seed is not None else seed
            faults = SensorFaults(noise_m=opts.noise_m, outlier_rate=opts.outlier_rate)
            if opts.layout == "corridor":
                scene = SimScene.corridor(max(opts.sensors, 2), opts.spacing_m, opts.dancers, scene_seed, faults=faults)
            else:
                scene = SimScene.around(opts.sensors, opts.radius_m, opts.dancers, scene_seed, faults=faults)
            if opts.index >= len(scene.poses):
                raise ValueError(f"index {opts.index} out of range")
            self.pose = scene.poses[opts.index]
        else:
            self.pose = scene.pose(client_id or scene.poses[0].client_id)
        self.scene = scene
        self.client_id = client_id or self.pose.client_id
        self.index = scene.index(self.pose.client_id)
        self.start = start if start is not None else opts.start
        self.duration_s = duration_s if duration_s is not None else opts.duration_s
        clock_rng = np.random.default_rng([scene.seed, 11, self.index])
        f = scene.faults
        self.clock_offset_s = float(clock_rng.uniform(-1, 1) * f.clock_offset_s)
        self.clock_drift = float(clock_rng.uniform(-1, 1) * f.clock_drift)
        self.phase_s = float(clock_rng.uniform(0, 1 / f.fps))
        self.view: VirtualSensor | None = None  # the running fault model (for evaluation)
        self.started_at: float | None = None  # the clock time of scene time 0, once frames begin

    @classmethod
    def from_scene(
        cls, scene: SimScene, client_id: str, *, start: float | None = None, duration_s: float | None = None
    ) -> SimulatedSensor:
        """The sensor at ``scene``'s pose ``client_id`` (in-process use)."""
        return cls(client_id=client_id, seed=scene.seed, scene=scene, start=start, duration_s=duration_s)

    def sensor_clock(self, t: float, start: float) -> float:
        """What this sensor's clock reads at run-clock time ``t``."""
        return t + self.clock_offset_s + self.clock_drift * (t - start)

    def _frames(self, clock: Clock) -> Iterator[BodyFrame]:
        now = clock.now()
        start = now if self.start is None else float(self.start)
        f = self.scene.faults
        period = 1.0 / f.fps / (1.0 + self.clock_drift)  # frames are periodic on the sensor's clock
        first = max(0, math.ceil((now - start - self.phase_s) / period - 1e-9))
        rng = np.random.default_rng([self.scene.seed, 13, self.index])
        self.view = view = VirtualSensor(self.pose, f, rng, self.scene.n_dancers)
        self.started_at = start
        stamp0 = self.sensor_clock(start + self.phase_s, start)
        k = first
        block: np.ndarray = np.zeros((0, self.scene.n_dancers, 25, 3))
        block_start, revision = first, self.scene.revision
        while True:
            scene_t = self.phase_s + k * period  # not t − start: the same bits under any clock
            t = start + scene_t
            if k - block_start >= len(block) or revision != self.scene.revision:
                # Read the truth ahead in blocks (it is a pure function of time): the kinematics
                # of many frames cost little more than one. A scene compiled again since (a
                # section began) is read afresh from this frame on.
                block_start, revision = k, self.scene.revision
                block = self.scene.truth_many(self.phase_s + np.arange(k, k + READ_AHEAD) * period)
            stamp = stamp0 + k / f.fps
            # Read each frame: a scene that follows a performance may lengthen the run.
            if self.duration_s is not None and t > start + self.duration_s:
                if view.drop_all():  # say goodbye to whoever is still tracked
                    yield BodyFrame.empty(t, stamp=stamp)
                return
            obs = view.observe(scene_t, block[k - block_start], self.scene.hand_states(scene_t))
            # This frame is made: what the scene changes from now on begins after it.
            self.scene.produced_s = max(self.scene.produced_s, scene_t)
            yield observation_frame(obs, t, stamp)
            k += 1


def scene_sensors(scene: SimScene, **kwargs: Any) -> list[SimulatedSensor]:
    """One sensor per pose of ``scene``, in pose order (``start=``, ``duration_s=`` allowed)."""
    return [SimulatedSensor.from_scene(scene, p.client_id, **kwargs) for p in scene.poses]
