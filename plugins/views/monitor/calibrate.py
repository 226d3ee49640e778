"""Calibrating from live data in the background: the loop hands over a copy of the recent tracks
and of the calibration in use; a worker thread runs the calibration session on them and
proposes a new calibration with each sensor's residual before (the calibration in use) and
after (the new one), measured on the same joint pairs. Nothing here touches the fusion core."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kuatro.calibration.base import Calibration, PointPairs
from kuatro.calibration.file import CalibrationSet
from kuatro.calibration.metrics import residual_summary
from kuatro.calibration.pairing import Observations
from kuatro.calibration.rigid import apply
from kuatro.errors import KuatroError

log = logging.getLogger("kuatro.plugins.views.monitor")


@dataclass
class Proposal:
    """A new calibration waiting for Accept or Discard."""

    calibration: CalibrationSet
    seconds: float
    reference: str
    sensors: list[dict[str, Any]]  # {"id", "method", "before_rms_m", "after_rms_m", "pairs", "via"}
    took_s: float

    def to_json(self) -> dict[str, Any]:
        return {
            "seconds": self.seconds,
            "reference": self.reference,
            "sensors": self.sensors,
            "stage": self.calibration.stage is not None,
            "took_s": round(self.took_s, 3),
        }


def _rms(m_s: np.ndarray, m_other: np.ndarray, p_s: np.ndarray, p_other: np.ndarray, pairs: PointPairs) -> float:
    """RMS residual (metres) of ``M_s·p_s`` against ``M_other·p_other``: frame-independent."""
    mapped = PointPairs(
        source=p_s, target=apply(m_other, p_other), weight=pairs.weight, t=pairs.t, joint=pairs.joint, body=pairs.body
    )
    return residual_summary(m_s, mapped)["rms_m"]


def _finite_or_none(x: float) -> float | None:
    return round(float(x), 6) if np.isfinite(x) else None


def propose(
    obs: Observations, current: CalibrationSet, seconds: float, method: type[Calibration], seed: int = 0
) -> Proposal:
    """Run the calibration session on ``obs`` (keeping the current reference sensor when it
    took part) and compare with ``current``. Raises ``KuatroError`` when it cannot calibrate."""
    from kuatro.calibration.session import calibrate_observations  # late: scipy.optimize

    start = time.perf_counter()
    reference = current.reference if current.reference in obs.sensors else None
    source = f"the last {seconds:g} s of live data"
    if len(obs.sensors) < 2:
        raise KuatroError(
            f"{source}: {len(obs.sensors)} sensor(s) saw anybody; calibration needs two that see the same person"
        )
    cal, report = calibrate_observations(obs, method, reference, seed, source=source)
    sensors: list[dict[str, Any]] = [
        {
            "id": report.reference,
            "method": None,
            "before_rms_m": None,
            "after_rms_m": None,
            "pairs": None,
            "via": [],
            "reference": True,
        }
    ]
    for s in report.sensors:
        near = s.via[-1] if s.via else report.reference
        edge = next(e for e in report.edges if {e.source, e.target} == {s.client_id, near})
        p_s, p_near = (
            (edge.pairs.source, edge.pairs.target)
            if edge.source == s.client_id
            else (edge.pairs.target, edge.pairs.source)
        )
        before = _rms(current.matrix(s.client_id), current.matrix(near), p_s, p_near, edge.pairs)
        sensors.append(
            {
                "id": s.client_id,
                "method": s.method,
                "before_rms_m": _finite_or_none(before),
                "after_rms_m": _finite_or_none(s.rms_m),
                "pairs": s.pairs,
                "via": s.via,
                "reference": False,
            }
        )
    return Proposal(cal, seconds, report.reference, sensors, time.perf_counter() - start)


@dataclass
class CalibrationJob:
    """One background calibration. ``done`` is set when ``proposal`` or ``error`` is."""

    seconds: float
    started: float = field(default_factory=time.time)
    proposal: Proposal | None = None
    error: str | None = None
    done: threading.Event = field(default_factory=threading.Event)

    def start(self, obs: Observations, current: CalibrationSet, method: type[Calibration], seed: int = 0) -> None:
        def work() -> None:
            try:
                self.proposal = propose(obs, current, self.seconds, method, seed)
            except KuatroError as e:
                self.error = str(e)
            except Exception as e:  # a calibration bug must not take the show down
                log.exception("calibration from live data failed")
                self.error = f"calibration failed: {e}"
            finally:
                self.done.set()

        threading.Thread(target=work, name="kuatro-monitor-calibrate", daemon=True).start()

    @property
    def state(self) -> str:
        if not self.done.is_set():
            return "running"
        return "failed" if self.error else "done"

    def to_json(self) -> dict[str, Any]:
        return {"state": self.state, "seconds": self.seconds, "started": self.started, "error": self.error}
