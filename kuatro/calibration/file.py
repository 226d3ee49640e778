"""Calibration files (SPEC.md §4): read, validate, write atomically."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..atomic import write_atomic
from ..errors import CalibrationError
from ..options import read_yaml_text, yaml_error_message


@dataclass
class SensorCalibration:
    """``p_ref = matrix · [p_sensor, 1]``."""

    matrix: np.ndarray
    method: str | None = None
    rms_m: float | None = None
    pairs: int | None = None
    via: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class CalibrationSet:
    """Every sensor's transform into the reference frame, and the optional stage frame."""

    reference: str | None = None
    sensors: dict[str, SensorCalibration] = field(default_factory=dict)
    stage: np.ndarray | None = None

    def matrix(self, client_id: str) -> np.ndarray:
        """The sensor's matrix; identity for a sensor the file does not name (and with no file)."""
        entry = self.sensors.get(client_id)
        return np.eye(4) if entry is None else entry.matrix

    def output_matrix(self, client_id: str) -> np.ndarray:
        """Sensor space → output space (stage when present, else reference)."""
        m = self.matrix(client_id)
        return m if self.stage is None else self.stage @ m

    def to_dict(self) -> dict[str, Any]:
        sensors: dict[str, Any] = {}
        for cid, s in self.sensors.items():
            entry: dict[str, Any] = {"matrix": _matrix_list(s.matrix)}
            if s.method is not None:
                entry["method"] = s.method
            if s.rms_m is not None:
                entry["rms_m"] = round(float(s.rms_m), 6)
            if s.pairs is not None:
                entry["pairs"] = int(s.pairs)
            if s.method is not None or s.via:
                entry["via"] = list(s.via)
            entry.update(s.extra)
            sensors[cid] = entry
        out: dict[str, Any] = {"reference": self.reference, "sensors": sensors}
        if self.stage is not None:
            out["stage"] = {"matrix": _matrix_list(self.stage)}
        return out

    def save(self, path: str | Path) -> None:
        """Write atomically: a crash leaves the old file or the new one."""
        text = "# Kuatro calibration (SPEC.md §4): p_ref = M · [p_sensor, 1]\n"
        text += yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None, width=120)
        write_atomic(path, text)


def _matrix_list(m: np.ndarray) -> list[list[float]]:
    return [[round(float(v), 9) for v in row] for row in np.asarray(m)]


def _parse_matrix(value: Any, where: str) -> np.ndarray:
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: matrix must be 4 rows of 4 numbers") from None
    if m.shape != (4, 4):
        raise CalibrationError(f"{where}: matrix must be 4 rows of 4 numbers, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise CalibrationError(f"{where}: matrix holds NaN or infinite numbers")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
        raise CalibrationError(f"{where}: the last row of the matrix must be [0, 0, 0, 1]")
    if abs(np.linalg.det(m[:3, :3])) < 1e-9:
        raise CalibrationError(f"{where}: the matrix is singular")
    return m


def parse_calibration(data: Any, source: str = "calibration") -> CalibrationSet:
    """Validate a loaded YAML document. Raises ``CalibrationError`` naming the key."""
    if not isinstance(data, dict):
        raise CalibrationError(f"{source}: expected a mapping with 'reference' and 'sensors'")
    unknown = set(data) - {"reference", "sensors", "stage"}
    if unknown:
        raise CalibrationError(f"{source}: unknown key {sorted(unknown)[0]!r}")
    sensors_raw = data.get("sensors")
    if not isinstance(sensors_raw, dict) or not sensors_raw:
        raise CalibrationError(f"{source}: 'sensors' must map sensor ids to {{matrix: ...}}")
    reference = data.get("reference")
    if reference is not None and not isinstance(reference, str):
        raise CalibrationError(f"{source}: 'reference' must be a sensor id")
    sensors: dict[str, SensorCalibration] = {}
    for cid, entry in sensors_raw.items():
        where = f"{source}: sensors.{cid}"
        if not isinstance(entry, dict) or "matrix" not in entry:
            raise CalibrationError(f"{where}: expected {{matrix: [[...], ...]}}")
        rms = entry.get("rms_m")
        if rms is not None and (not isinstance(rms, (int, float)) or not math.isfinite(rms) or rms < 0):
            raise CalibrationError(f"{where}.rms_m: expected a distance in metres, got {rms!r}")
        via = entry.get("via") or []
        if not isinstance(via, list) or not all(isinstance(v, str) for v in via):
            raise CalibrationError(f"{where}.via: expected a list of sensor ids")
        known = {"matrix", "method", "rms_m", "pairs", "via"}
        sensors[str(cid)] = SensorCalibration(
            matrix=_parse_matrix(entry["matrix"], where),
            method=entry.get("method"),
            rms_m=None if rms is None else float(rms),
            pairs=entry.get("pairs"),
            via=list(via),
            extra={k: v for k, v in entry.items() if k not in known},
        )
    if reference is not None and reference not in sensors:
        raise CalibrationError(f"{source}: reference {reference!r} is not among the sensors")
    stage = None
    if data.get("stage") is not None:
        st = data["stage"]
        if not isinstance(st, dict) or "matrix" not in st:
            raise CalibrationError(f"{source}: stage: expected {{matrix: [[...], ...]}}")
        stage = _parse_matrix(st["matrix"], f"{source}: stage")
    return CalibrationSet(reference=reference, sensors=sensors, stage=stage)


def load_calibration(path: str | Path) -> CalibrationSet:
    """Read a calibration file. Raises ``CalibrationError`` naming the file and what is wrong."""
    path = Path(path)
    text = read_yaml_text(path, "calibration file", CalibrationError)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise CalibrationError(yaml_error_message(path, e)) from e
    return parse_calibration(data, str(path))
