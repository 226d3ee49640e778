"""From takes to a calibration file: pairing, one fit per overlapping sensor pair, the graph of
chains to the reference, optional joint refinement, and the stage frame. The CLI
(``kuatro calibrate``) and the tests use ``calibrate_takes`` / ``calibrate_observations``.

The session takes the method as an object (a ``Calibration`` or its class); finding a method
by name is the plugin registry's job, done by the caller, so the maths never loads plugins::

    method = load_plugins().calibration("kabsch")         # the caller: kuatro.commands.calibrate
    cal, report = calibrate_takes(["a.take.jsonl"], method, options={"model": "rigid"})
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from kuatro.calibration.base import Calibration, CalibrationResult, PointPairs
from kuatro.calibration.file import CalibrationSet, SensorCalibration
from kuatro.calibration.graph import Edge, choose_reference, compose, prune_inconsistent, refine_jointly, shortest_paths
from kuatro.calibration.metrics import residual_summary
from kuatro.calibration.pairing import Observations, SensorPairing, pair_sensors, read_observations
from kuatro.calibration.rigid import apply
from kuatro.calibration.stage import estimate_stage
from kuatro.errors import CalibrationError

log = logging.getLogger("kuatro.calibration")

MIN_PAIRS = 200  # joint pairs for an edge: about ten skeletons' worth


@dataclass
class SensorReport:
    """What ``kuatro calibrate`` prints per sensor."""

    client_id: str
    method: str
    rms_m: float
    fitness: float
    pairs: int
    time_s: float
    via: list[str]
    median_m: float = float("nan")
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class CalibrationReport:
    reference: str
    sensors: list[SensorReport]
    edges: list[Edge]
    pairings: dict[tuple[str, str], SensorPairing]
    dropped: list[Edge]
    stage: bool
    total_s: float


def _method(method: Calibration | type[Calibration], seed: int, options: dict[str, Any] | None) -> Calibration:
    """The fitter: ``method`` itself, or an instance of the class made with ``options`` and ``seed``."""
    if isinstance(method, Calibration):
        if options:
            raise TypeError("options go to a Calibration class, not to an instance already made with its own")
        return method
    if isinstance(method, type) and issubclass(method, Calibration):
        return method(options, seed=seed)
    raise TypeError(
        f"method must be a Calibration or a Calibration class, got {method!r} "
        "(look a method up by name with the plugin registry: load_plugins().calibration(name))"
    )


def calibrate_takes(
    paths: Iterable[str | Path],
    method: Calibration | type[Calibration],
    reference: str | None = None,
    seed: int = 0,
    *,
    options: dict[str, Any] | None = None,
    refine: bool = False,
    stage: bool = True,
) -> tuple[CalibrationSet, CalibrationReport]:
    """Calibrate every sensor of the takes into one frame with ``method`` (a ``Calibration``, or
    a class made with ``options`` and ``seed``). Raises ``TakeError`` for an unreadable take and
    ``CalibrationError`` when a sensor cannot be reached."""
    paths = [Path(p) for p in paths]
    obs = read_observations(paths)
    return calibrate_observations(
        obs, method, reference, seed, options=options, refine=refine, stage=stage, source=", ".join(map(str, paths))
    )


def calibrate_observations(
    obs: Observations,
    method: Calibration | type[Calibration],
    reference: str | None = None,
    seed: int = 0,
    *,
    options: dict[str, Any] | None = None,
    refine: bool = False,
    stage: bool = True,
    source: str = "the observations",
    progress: Callable[[str], None] | None = None,
) -> tuple[CalibrationSet, CalibrationReport]:
    """As ``calibrate_takes``, from tracks already read."""
    start = time.perf_counter()
    fitter = _method(method, seed, options)
    sensors = [s for s in obs.sensors if obs.frames(s) > 0]
    if len(sensors) < 1:
        raise CalibrationError(f"{source}: no skeletons in the take")
    blind = [s for s in obs.sensors if obs.frames(s) == 0]
    if blind:
        raise CalibrationError(
            f"{source}: sensor(s) {', '.join(blind)} saw nobody, so they cannot be calibrated; "
            "record a take where someone walks through every sensor's view"
        )
    if reference is not None and reference not in sensors:
        known = ", ".join(sensors) or "none"
        raise CalibrationError(f"{source}: reference {reference!r} is not a sensor of the take (sensors: {known})")
    edges: list[Edge] = []
    pairings: dict[tuple[str, str], SensorPairing] = {}
    times: dict[tuple[str, str], float] = {}
    for a, b in combinations(sensors, 2):
        t0 = time.perf_counter()
        pairing = pair_sensors(obs, a, b, seed=seed)
        if pairing is None or len(pairing.pairs) < MIN_PAIRS:
            continue
        pairings[(a, b)] = pairing
        result = fitter.fit(pairing.pairs)
        times[(a, b)] = time.perf_counter() - t0
        edges.append(Edge(a, b, result, pairing.pairs))
        if progress:
            progress(f"{a} → {b}: {result.rms_m * 100:.2f} cm over {len(pairing.pairs)} pairs")
    edges, dropped = prune_inconsistent(edges)
    for e in dropped:
        log.info(
            "%s: pairs %s–%s contradict the other sensors' chains; left out (two dancers mistaken for one?)",
            source,
            e.source,
            e.target,
        )
    if reference is None:
        reference = choose_reference(sensors, edges)
    paths = shortest_paths(reference, edges)
    missing = [s for s in sensors if s not in paths]
    if missing:
        raise CalibrationError(
            f"{source}: sensor(s) {', '.join(missing)} never saw a person at the same time as a sensor "
            f"connected to the reference {reference!r}; record a take where their views overlap"
        )
    matrices = {s: compose(paths[s][1], edges) for s in sensors}
    rigid_like = all(e.result.extra.get("model", "rigid") in ("rigid", "yaw") for e in edges)
    if refine and len(sensors) > 2 and rigid_like:
        matrices = refine_jointly(matrices, reference, edges)
    cal = CalibrationSet(reference=reference)
    reports = []
    for s in sensors:
        path = paths[s][1]
        if s == reference:
            cal.sensors[s] = SensorCalibration(matrix=np.eye(4))
            continue
        near = path[-2]
        edge = next(e for e in edges if {e.source, e.target} == {s, near})
        pairs = edge.pairs
        # The residual of the final matrix against the reference, on this sensor's own edge.
        if edge.source == s:
            summary = _summary(matrices[s], matrices[near], pairs.source, pairs.target, pairs)
        else:
            summary = _summary(matrices[s], matrices[near], pairs.target, pairs.source, pairs)
        via = path[1:-1]
        res: CalibrationResult = edge.result
        cal.sensors[s] = SensorCalibration(
            matrix=matrices[s],
            method=res.method,
            rms_m=summary["rms_m"],
            pairs=len(pairs),
            via=via,
            extra=_file_extra(res, summary),
        )
        reports.append(
            SensorReport(
                client_id=s,
                method=res.method,
                rms_m=summary["rms_m"],
                fitness=1.0 / (1.0 + summary["mse_m2"]),
                pairs=len(pairs),
                time_s=times[(edge.source, edge.target)],
                via=via,
                median_m=summary["median_tracked_m"],
                extra=dict(res.extra, rms_tracked_m=summary["rms_tracked_m"]),
            )
        )
    has_stage = False
    if stage:
        try:
            cal.stage = stage_from_observations(obs, cal)
            has_stage = True
        except ValueError as e:
            log.warning("%s: no stage frame: %s", source, e)
    report = CalibrationReport(reference, reports, edges, pairings, dropped, has_stage, time.perf_counter() - start)
    return cal, report


def _summary(
    m_s: np.ndarray, m_other: np.ndarray, p_s: np.ndarray, p_other: np.ndarray, pairs: PointPairs
) -> dict[str, float]:
    """Residual summary in the reference frame: ``M_s·p_s`` against ``M_other·p_other``."""
    mapped = PointPairs(
        source=p_s, target=apply(m_other, p_other), weight=pairs.weight, t=pairs.t, joint=pairs.joint, body=pairs.body
    )
    return residual_summary(m_s, mapped)


def _file_extra(res: CalibrationResult, summary: dict[str, float]) -> dict[str, Any]:
    """The per-sensor keys beyond SPEC §4's: the fitness, and for a model chosen by validation,
    the choice with its held-out residuals (metres) beside the rigid fit's residual."""
    out: dict[str, Any] = {"fitness": round(1.0 / (1.0 + summary["mse_m2"]), 6)}
    if "model" in res.extra:
        out["model"] = res.extra["model"]
    if "rigid_rms_m" in res.extra and res.extra.get("model") != "rigid":
        out["rigid_rms_m"] = round(float(res.extra["rigid_rms_m"]), 6)
    held = res.extra.get("held_out")
    if held:
        out["held_out_rms_m"] = {name: h["held_out_rms_m"] for name, h in held.items()}
    return out


def stage_from_observations(obs: Observations, cal: CalibrationSet) -> np.ndarray:
    """The stage frame from every sensor's skeletons, brought into the reference frame."""
    pos, conf = [], []
    for cid, tracks in obs.tracks.items():
        m = cal.matrix(cid)
        for tr in tracks:
            pos.append(apply(m, tr.positions))
            conf.append(tr.confidence)
    if not pos:
        raise ValueError("no skeletons")
    return estimate_stage(np.concatenate(pos), np.concatenate(conf))
