"""A simulated room: dancers, virtual sensors and ground truth.

```python
scene = SimScene.around(3, radius_m=3.0, dancers=[my_choreography], seed=1)
scene.truth(t)                  # (n_dancers, 25, 3) world joints: floor y = 0, +y up, metres
scene.hand_states(t)            # (n_dancers, 2) HandState values, left and right
scene.true_calibration("sim0")  # CalibrationSet: camera_k → camera_sim0, stage = sim0 → world
```

``truth(t)`` is a pure function of scene time ``t`` (any ``t``, any order). Moves timed
``in_section`` are placed at ``sections`` (each section's planned start); a scene that follows a
performance (``begun=``: the sections begun so far) places a section's moves when
``begin_section(name, at_s)`` says it really began, compiling the dancers again: ``truth`` stays a
pure function of time, the same as before up to the last frame produced (``produced_s``). Sensors are
stateful (tracking, fault episodes) but replay identically from the same seed; they live in
``kuatro.sim.sensor`` (``scene_sensors(scene)``), which imports this module and not the reverse.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from kuatro.calibration.file import CalibrationSet, SensorCalibration
from kuatro.errors import ConfigError
from kuatro.sim.body import ANGLES, FOOT_PITCH0, Body, PoseBatch, pose_joints
from kuatro.sim.camera import SensorFaults, SensorPose, in_view
from kuatro.sim.choreography import Choreography
from kuatro.sim.motion import CH, N_CHANNELS, NEUTRAL, WALK_DROP_M, WALK_FADE, Idle, Performer, clamp_channels


@dataclass(frozen=True)
class Area:
    """Where dancers wander: a disc (``radius_m``) or, with ``half_size_m``, a rectangle."""

    centre: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 1.0
    half_size_m: tuple[float, float] | None = None

    @property
    def extent_m(self) -> float:
        """Radius of a disc that holds the area."""
        return self.radius_m if self.half_size_m is None else math.hypot(*self.half_size_m)

    def sample(self, rng: np.random.Generator, part: int = 0, parts: int = 1) -> np.ndarray:
        """A random point of the area, or of its ``part``-th of ``parts`` shares (sectors of a
        disc, strips of a rectangle along its longer side): dancers wandering in their own
        shares never walk through each other."""
        c = np.asarray(self.centre, dtype=float)
        if self.half_size_m is None:
            r = self.radius_m * math.sqrt(rng.uniform(0.2 if parts > 1 else 0.0, 1.0))
            a = 2 * math.pi * (part + rng.uniform(0.08, 0.92) if parts > 1 else rng.random()) / max(parts, 1)
            return c + r * np.array([math.cos(a), math.sin(a)])
        u = rng.uniform(-1, 1, size=2)
        if parts > 1:  # strips along the longer side
            long_axis = 0 if self.half_size_m[0] >= self.half_size_m[1] else 1
            u[long_axis] = -1 + (2 * part + rng.uniform(0.1, 0.9)) / parts
        return c + u * np.asarray(self.half_size_m)


@dataclass(frozen=True)
class Dancer:
    """A dancer of a scene. ``None`` fields are drawn from the scene's seed: ``height_m``
    within 1.60–1.90 m, ``start`` in the area, ``heading_deg`` facing the first sensor.
    ``choreography=None`` dances freely, wandering the area."""

    choreography: Choreography | None = None
    height_m: float | None = None
    start: tuple[float, float] | None = None
    heading_deg: float | None = None


# The motion channels that are pose angles, in the order of body.ANGLES after the heading.
_POSE_CHANNELS = np.array([CH[name] for name in ANGLES[1:]])
_EXIT_RING_M = np.arange(0.5, 10.01, 0.5)
_EXIT_ANGLES = np.linspace(0, 2 * np.pi, 72, endpoint=False)


class SimScene:
    """Dancers, sensor poses, a seed and fault parameters; the ground truth of all of them."""

    def __init__(
        self,
        poses: Sequence[SensorPose],
        dancers: int | Sequence[Dancer | Choreography] = 1,
        *,
        seed: int = 0,
        faults: SensorFaults | None = None,
        area: Area | None = None,
        sections: Mapping[str, float] | None = None,
        begun: Iterable[str] | None = None,
    ) -> None:
        self.poses: tuple[SensorPose, ...] = tuple(poses)
        if not self.poses:
            raise ConfigError("a simulated scene needs at least one sensor pose")
        ids = [p.client_id for p in self.poses]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"sensor client ids must be distinct, got {ids}")
        self.seed = int(seed)
        self.faults = faults or SensorFaults()
        self.area = area or Area()
        if isinstance(dancers, int):
            if not 0 <= dancers <= 6:
                raise ConfigError(f"a simulated scene holds 0 to 6 dancers, got {dancers}")
            specs: list[Dancer] = [Dancer() for _ in range(dancers)]
        else:
            specs = [d if isinstance(d, Dancer) else Dancer(choreography=d) for d in dancers]
        self._exit_cache: tuple[np.ndarray, np.ndarray] | None = None
        self.dancers: tuple[Dancer, ...] = tuple(self._resolve(specs))
        self.bodies = tuple(Body(float(d.height_m)) for d in self.dancers)  # type: ignore[arg-type]
        #: The planned start of every section (scene seconds): where ``in_section`` moves go.
        self.planned: dict[str, float] = dict(sections or {})
        #: Where each begun section's moves are placed (scene seconds); every planned section
        #: unless ``begun`` names the ones begun so far (``begin_section`` adds the others).
        begun = None if begun is None else list(begun)
        unplanned = [name for name in begun or () if name not in self.planned]
        if unplanned:
            raise ConfigError(f"begun: no planned start for section {unplanned[0]!r} (planned: {list(self.planned)})")
        self.section_starts: dict[str, float] = (
            dict(self.planned) if begun is None else {name: self.planned[name] for name in begun}
        )
        #: Bumped whenever a dancer's performer is compiled again: sensors drop the truth they
        #: read ahead. ``produced_s``: the scene time of the last frame a sensor has produced.
        self.revision = 0
        self.produced_s = -math.inf
        #: True when the scene follows a performance (``begun`` given): the sections not begun
        #: yet wait, and ``begin_section`` places them.
        self.following = begun is not None
        #: Per section begun during the performance: the last frame produced then; none of its
        #: moves shows before it (the frames made already stay as they were).
        self.floors: dict[str, float] = {}
        self.performers = [self._compile(i) for i in range(len(self.dancers))]
        self._lengths = np.stack([b.lengths for b in self.bodies]) if self.bodies else np.zeros((0, 24))
        self._pelvis_h = np.array([b.pelvis_height_m for b in self.bodies])
        self._lateral = np.array([b.foot_lateral_m for b in self.bodies])
        self._ankle_h = np.array([b.ankle_height_m for b in self.bodies])
        self._idle = Idle.stack([p.idle for p in self.performers])

    def _compile(self, i: int) -> Performer:
        """Dancer ``i``'s performer, from her choreography with the sections begun so far.
        Pure in the scene's seed, the dancer and ``section_starts``: the rng is seeded afresh
        each time, so a performer compiled again is the same up to the moves added since."""
        d, body = self.dancers[i], self.bodies[i]
        rng = np.random.default_rng([self.seed, 1, i])
        choreo = d.choreography or Choreography.free(seed=int(rng.integers(2**31)))
        opening = None
        if choreo.pending:
            try:
                opening = choreo.resolved(self.planned, waiting=True)
                choreo = choreo.resolved(self.section_starts, waiting=self.following, floors=self.floors)
            except ValueError as e:
                raise ConfigError(f"dancer {i}: {e}") from None
        start = d.start if d.start is not None else (0.0, 0.0)
        stage = _DancerStage(self, i, len(self.dancers))
        heading = math.radians(d.heading_deg or 0.0)
        return choreo.compile(body, start, heading, stage, rng, opening=opening)

    def begin_section(self, name: str, at_s: float) -> float | None:
        """Section ``name`` of the piece really begins at scene time ``at_s``: the dancers whose
        parts have moves timed in it are compiled again with those moves placed from there,
        each ``at`` seconds after ``at_s`` but none showing before the last frame a sensor has
        produced (so that no body jumps: such a move begins just after it). Returns the
        section's start as placed, or None when nothing changed (no such moves, or the section
        began before: its moves are danced once, at its first start, as the plan has them)."""
        if name in self.section_starts:
            return None
        placed = max(float(at_s), self.produced_s)
        self.section_starts[name] = float(at_s)
        self.floors[name] = self.produced_s + 1e-6  # strictly after the frame made last
        changed = [
            i for i, d in enumerate(self.dancers) if d.choreography is not None and name in d.choreography.sections
        ]
        if not changed:
            return None
        self._recompile(changed)
        return placed

    def take_edit(self, parts: Sequence[Choreography], planned: Mapping[str, float]) -> float | None:
        """An edited piece (``--watch``): its ``parts`` (one per dancer, in order) take over from
        the last frame a sensor has produced, and ``planned`` (its sections' planned starts) for
        the sections not begun yet: each dancer keeps the moves she has begun and dances the
        edit's later ones (``Choreography.continued_by``), so a renamed or re-timed section that
        has not begun is danced as edited. Nothing produced changes. Returns the scene time the
        edit takes over from, or None when no dancer's part changed. ``ConfigError`` when the
        edit has another number of parts than the scene has dancers."""
        if len(parts) != len(self.dancers):
            raise ConfigError(f"the edit has {len(parts)} parts, the scene {len(self.dancers)} dancers")
        since = self.produced_s
        begun = {k: v for k, v in self.planned.items() if k in self.section_starts}
        self.planned = {**dict(planned), **begun}
        changed = False
        dancers = list(self.dancers)
        for i, (d, part) in enumerate(zip(self.dancers, parts)):
            if d.choreography is None:
                continue  # a free dancer dances on
            edited = d.choreography.continued_by(part, since, self.section_starts, self.floors)
            if (edited.moves, edited.pending) != (d.choreography.moves, d.choreography.pending):
                dancers[i] = replace(d, choreography=edited)
                changed = True
        if not changed:
            return None
        self.dancers = tuple(dancers)
        self._recompile(range(len(self.dancers)))  # (all: the plan, which places each one's opening, changed)
        return since

    def _recompile(self, dancers: Iterable[int]) -> None:
        """These dancers' performers compiled again; the sensors told (``revision``) to read afresh."""
        for i in dancers:
            self.performers[i] = self._compile(i)
        self._idle = Idle.stack([p.idle for p in self.performers])
        self.revision += 1

    @property
    def end_s(self) -> float:
        """When the last move placed so far ends (scene seconds, walks counted as instant)."""
        ends = [
            d.choreography.resolved(self.section_starts, waiting=True, floors=self.floors).end_s
            for d in self.dancers
            if d.choreography is not None
        ]
        return max(ends, default=0.0)

    # ------------------------------------------------------------------------ presets

    @classmethod
    def around(
        cls,
        n_sensors: int = 3,
        radius_m: float = 3.0,
        dancers: int | Sequence[Dancer | Choreography] = 1,
        seed: int = 0,
        *,
        faults: SensorFaults | None = None,
        sections: Mapping[str, float] | None = None,
        begun: Iterable[str] | None = None,
        **fault_changes: Any,
    ) -> SimScene:
        """Sensors ``sim0``… on a circle of ``radius_m`` round the centre, looking at it from
        1.0–1.5 m high with a slight downward tilt; dancers within 0.35 × radius of the centre.
        ``sim0`` stands at (0, −radius) looking along +z."""
        if not 1 <= n_sensors <= 16 or not 1.0 <= radius_m <= 6.0:
            raise ConfigError(f"around: 1–16 sensors on a 1–6 m circle, got {n_sensors} on {radius_m} m")
        rng = np.random.default_rng([seed, 2])
        poses = []
        for k in range(n_sensors):
            a = 2 * math.pi * k / n_sensors
            pos = (-radius_m * math.sin(a), -radius_m * math.cos(a))
            height = float(rng.uniform(1.0, 1.5))
            aim = (float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1)))
            poses.append(SensorPose.looking_at(f"sim{k}", pos, aim, height_m=height, target_height_m=0.9))
        faults = replace(faults or SensorFaults(), **fault_changes)
        area = Area((0.0, 0.0), 0.35 * radius_m)
        return cls(poses, dancers, seed=seed, faults=faults, area=area, sections=sections, begun=begun)

    @classmethod
    def corridor(
        cls,
        n_sensors: int = 3,
        spacing_m: float = 3.2,
        dancers: int | Sequence[Dancer | Choreography] = 1,
        seed: int = 0,
        *,
        faults: SensorFaults | None = None,
        sections: Mapping[str, float] | None = None,
        begun: Iterable[str] | None = None,
        **fault_changes: Any,
    ) -> SimScene:
        """Sensors ``sim0``… in a line along x (``spacing_m`` apart, on the wall z = 0) looking
        across a corridor (+z); dancers wander its length at depths 2.4–4.0 m. Neighbours share
        part of their views; with the default spacing (> 2 × 4.5 m × tan 35.3° / 2) sensors two
        or more apart never see the same spot, within their whole depth range."""
        if not 2 <= n_sensors <= 16 or spacing_m <= 0:
            raise ConfigError(f"corridor: 2–16 sensors with a positive spacing, got {n_sensors}, {spacing_m}")
        rng = np.random.default_rng([seed, 3])
        poses = [
            SensorPose(f"sim{k}", (k * spacing_m, 0.0), float(rng.uniform(1.1, 1.4)), 0.0, float(rng.uniform(-8, -4)))
            for k in range(n_sensors)
        ]
        length = (n_sensors - 1) * spacing_m
        area = Area((length / 2, 3.2), half_size_m=(length / 2 + 0.5, 0.8))
        faults = replace(faults or SensorFaults(), **fault_changes)
        return cls(poses, dancers, seed=seed, faults=faults, area=area, sections=sections, begun=begun)

    # --------------------------------------------------------------------- dancers

    def _resolve(self, specs: list[Dancer]) -> list[Dancer]:
        rng = np.random.default_rng([self.seed, 4])
        out: list[Dancer] = []
        placed: list[np.ndarray] = [np.asarray(d.start, dtype=float) for d in specs if d.start is not None]
        for k, d in enumerate(specs):
            height = d.height_m if d.height_m is not None else float(rng.uniform(1.6, 1.9))
            start = d.start
            if start is None:
                best = self.area.sample(rng, k, len(specs))
                for _ in range(50):  # keep dancers apart
                    if all(np.hypot(*(best - p)) > 0.9 for p in placed):
                        break
                    best = self.area.sample(rng, k, len(specs))
                placed.append(best)
                start = (float(best[0]), float(best[1]))
            heading = d.heading_deg
            if heading is None:
                heading = math.degrees(self.audience_heading(np.asarray(start, dtype=float)))
            out.append(Dancer(d.choreography, height, start, heading))
        return out

    def audience_heading(self, position: np.ndarray) -> float:
        """The heading that faces the first sensor from ``position``."""
        d = np.asarray(self.poses[0].position) - np.asarray(position, dtype=float)
        return math.atan2(d[0], d[1])

    def exit_point(self, position: np.ndarray) -> np.ndarray:
        """The nearest floor point from which no sensor sees any part of a standing dancer
        (with arms out: a 0.8 m cylinder, 0–2.2 m high)."""
        if self._exit_cache is None:
            c = np.asarray(self.area.centre, dtype=float)
            r = self.area.extent_m + _EXIT_RING_M
            pts = c + np.stack([np.outer(r, np.sin(_EXIT_ANGLES)), np.outer(r, np.cos(_EXIT_ANGLES))], -1).reshape(
                -1, 2
            )
            a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
            ring = np.concatenate([[[0.0, 0.0]], 0.8 * np.stack([np.sin(a), np.cos(a)], -1)])
            heights = np.array([0.0, 0.6, 1.2, 1.7, 2.2])
            cloud = np.zeros((len(pts), len(ring), len(heights), 3))
            cloud[..., 0] = (pts[:, None, 0] + ring[None, :, 0])[..., None]
            cloud[..., 2] = (pts[:, None, 1] + ring[None, :, 1])[..., None]
            cloud[..., 1] = heights
            seen = np.zeros(len(pts), dtype=bool)
            for pose in self.poses:
                seen |= in_view(pose, self.faults, cloud).any(axis=(1, 2))
            self._exit_cache = (pts, ~seen)
        pts, free = self._exit_cache
        if not free.any():
            raise ConfigError("leave: no spot within 10 m of the area is outside every sensor's view")
        candidates = pts[free]
        return candidates[np.argmin(np.hypot(*(candidates - np.asarray(position)).T))].copy()

    @property
    def n_dancers(self) -> int:
        return len(self.dancers)

    # ------------------------------------------------------------------ ground truth

    def truth(self, t: float) -> np.ndarray:
        """World joints ``(n_dancers, 25, 3)`` at scene time ``t`` seconds."""
        return self.truth_many(np.array([float(t)]))[0]

    def truth_many(self, ts: np.ndarray) -> np.ndarray:
        """World joints ``(len(ts), n_dancers, 25, 3)``: ``truth`` at many times, with the
        kinematics of all of them in one batch (how sensors read ahead)."""
        ts = np.asarray(ts, dtype=float).reshape(-1)
        k, n = len(ts), len(self.performers)
        if n == 0 or k == 0:
            return np.zeros((k, n, 25, 3))
        grounds = [p.plan.at(t) for t in ts.tolist() for p in self.performers]  # time-major
        energy = np.array([p.energy(t) for t in ts.tolist() for p in self.performers])
        walking = np.array([g.walking for g in grounds])
        idle = self._idle
        osc = (idle.amp * np.sin(2 * np.pi * idle.freq_hz * ts[:, None, None, None] + idle.phase)).sum(-1)
        scale = energy[:, None] * (1.0 - walking[:, None] * WALK_FADE)
        q = NEUTRAL + scale * (np.broadcast_to(idle.offset, (k, n, N_CHANNELS)) + osc).reshape(k * n, N_CHANNELS)
        for i, g in enumerate(grounds):
            self.performers[i % n].shape(float(ts[i // n]), q[i], g)
        q = clamp_channels(q)
        lengths = np.tile(self._lengths, (k, 1))
        joints = pose_joints(lengths, self._pose(q, grounds, walking, k))
        return joints.reshape(k, n, 25, 3)

    def _pose(self, q: np.ndarray, grounds: list, walking: np.ndarray, k: int) -> PoseBatch:  # type: ignore[type-arg]
        pelvis_h, lateral, ankle_h = (np.tile(a, k) for a in (self._pelvis_h, self._lateral, self._ankle_h))
        n = len(grounds)
        path_heading = np.array([g.heading for g in grounds])
        heading = path_heading + q[:, CH["turn"]]
        xz = np.array([g.position for g in grounds])
        ch, sh = np.cos(heading), np.sin(heading)
        left = np.stack([ch, -sh], -1)
        pelvis_xz = xz + left * q[:, CH["shift"], None]
        pelvis_y = pelvis_h - q[:, CH["drop"]] - WALK_DROP_M * walking
        pelvis = np.stack([pelvis_xz[:, 0], pelvis_y, pelvis_xz[:, 1]], -1)
        side = np.array([1.0, -1.0])
        foot = q[:, CH["l_foot_x"] : CH["r_toe"] + 1].reshape(n, 2, 4)  # x out, y up, z forward, toe
        # Feet stand on the path's heading: the idle turn twists the body above planted feet.
        pc, ps = np.cos(path_heading)[:, None], np.sin(path_heading)[:, None]

        def to_world(lateral: np.ndarray, up: np.ndarray, forward: np.ndarray) -> np.ndarray:
            lx = side * lateral
            return np.stack([lx * pc + forward * ps, up, -lx * ps + forward * pc], axis=-1)

        offsets = to_world(foot[..., 0], foot[..., 1], foot[..., 2])
        zeros = np.zeros((n, 2))
        base = to_world(lateral[:, None] + zeros, ankle_h[:, None] + zeros, zeros)
        base[..., 0] += xz[:, None, 0]
        base[..., 2] += xz[:, None, 1]
        # a foot the idle lifts leaves the floor between 1 and 3 cm up (gradually: no jump)
        planted = np.clip((0.03 - foot[..., 1]) / 0.02, 0.0, 1.0)
        for i, g in enumerate(grounds):
            if g.feet is not None:  # walking: the planned footsteps
                base[i] = g.feet
                planted[i] *= g.planted
        ankles = base + offsets
        angles = np.empty((n, len(ANGLES)))
        angles[:, 0] = heading
        angles[:, 1:] = q[:, _POSE_CHANNELS]
        return PoseBatch(
            pelvis=pelvis,
            angles=angles,
            ankles=ankles,
            foot_pitch=FOOT_PITCH0 + foot[..., 3],
            foot_yaw=path_heading[:, None] + side * 0.12,
            planted=planted,
        )

    def hand_states(self, t: float) -> np.ndarray:
        """True hand states ``(n_dancers, 2)`` (``HandState`` values, left and right)."""
        return np.array([[int(s) for s in p.hand_states(t)] for p in self.performers], dtype=int).reshape(-1, 2)

    def headings(self, t: float) -> np.ndarray:
        """Where each dancer faces (rad; 0 faces world +z, π/2 faces +x), ``(n_dancers,)``."""
        return np.array([p.plan.at(t).heading for p in self.performers])

    # ----------------------------------------------------------------------- sensors

    def pose(self, client_id: str) -> SensorPose:
        for p in self.poses:
            if p.client_id == client_id:
                return p
        known = ", ".join(p.client_id for p in self.poses)
        raise ConfigError(f"no simulated sensor {client_id!r} in this scene (sensors: {known})")

    def index(self, client_id: str) -> int:
        return self.poses.index(self.pose(client_id))

    def true_calibration(self, reference_id: str | None = None) -> CalibrationSet:
        """The exact calibration: every camera → the reference camera, and ``stage`` = the
        reference camera → world (floor-aligned, y = height above the floor)."""
        ref = self.pose(reference_id or self.poses[0].client_id)
        to_ref = ref.world_to_camera()
        sensors = {ref.client_id: SensorCalibration(np.eye(4))}
        for p in self.poses:
            if p.client_id != ref.client_id:
                sensors[p.client_id] = SensorCalibration(to_ref @ p.camera_to_world(), method="truth", rms_m=0.0)
        return CalibrationSet(reference=ref.client_id, sensors=sensors, stage=ref.camera_to_world())

    def visible(self, client_id: str, points_world: np.ndarray) -> np.ndarray:
        """Which world points lie in the sensor's field of view and depth range."""
        return in_view(self.pose(client_id), self.faults, points_world)

    def __repr__(self) -> str:
        return f"SimScene({len(self.poses)} sensors, {len(self.dancers)} dancers, seed={self.seed})"


class _DancerStage:
    """The scene as one dancer's choreography sees it: its own share of the area to wander."""

    def __init__(self, scene: SimScene, index: int, count: int) -> None:
        self.scene, self.index, self.count = scene, index, count

    def exit_point(self, position: np.ndarray) -> np.ndarray:
        return self.scene.exit_point(position)

    def sample_point(self, rng: np.random.Generator) -> np.ndarray:
        return self.scene.area.sample(rng, self.index, self.count)

    def audience_heading(self, position: np.ndarray) -> float:
        return self.scene.audience_heading(position)


__all__ = ["Area", "Dancer", "SimScene"]
