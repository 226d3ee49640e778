"""Calibration files (SPEC.md §4): read, validate, write atomically."""

from __future__ import annotations

import datetime
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from kuatro.errors import CalibrationError
from kuatro.support.atomic import write_atomic
from kuatro.support.yamlfile import compose_yaml, construct, line_of, yaml_error_message

# How far a calibration's linear part may be from a rotation (singular values within 1 ± this).
# Two depth cameras both measure metres: a fitted similarity or strain-limited affine model
# (kuatro.calibration.rigid, max_strain 0.1) stays well inside; a scale of 2 or a mirror is a
# broken or hand-damaged file, and would put every person in the wrong place (issue 11).
RIGID_TOLERANCE = 0.15
# Methods whose matrices are general affine maps (the paper's per-coordinate regression, or a
# model that says so); they are only held to AFFINE_LIMITS on their singular values.
AFFINE_METHODS = frozenset({"regression", "affine"})
AFFINE_LIMITS = (0.5, 2.0)
MAX_TRANSLATION_M = 1000.0  # a room, or a campus; 1e300 m is not a place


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

    def save(self, path: str | Path, *, keep_previous: datetime.datetime | None = None) -> Path | None:
        """Write atomically: a crash leaves the old file or the new one. With ``keep_previous``
        (the time now), the file already at ``path`` is first copied beside it, named for that
        time (``room.yaml`` → ``room.2026-12-24T10-00-00.yaml``), and the copy's path returned:
        what a person wrote is never replaced without a copy."""
        text = "# Kuatro calibration (docs/spec.md §4): p_ref = M · [p_sensor, 1]\n"
        text += yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None, width=120)
        kept = keep_copy(path, keep_previous) if keep_previous is not None else None
        write_atomic(path, text)
        return kept


def keep_copy(path: str | Path, now: datetime.datetime) -> Path | None:
    """Copy the file at ``path`` (if there is one) to ``STEM.YYYY-mm-ddTHH-MM-SS[-N]SUFFIX``
    beside it, atomically, and return the copy's path; ``-N`` only when that name is taken."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    stamp = now.strftime("%Y-%m-%dT%H-%M-%S")
    copy = path.with_name(f"{path.stem}.{stamp}{path.suffix}")
    n = 1
    while copy.exists():
        copy = path.with_name(f"{path.stem}.{stamp}-{n}{path.suffix}")
        n += 1
    write_atomic(copy, data)
    return copy


def _matrix_list(m: np.ndarray) -> list[list[float]]:
    return [[round(float(v), 9) for v in row] for row in np.asarray(m)]


def _parse_matrix(value: Any, where: str, *, affine: bool = False) -> np.ndarray:
    """A 4×4 ``[[R, t], [0, 0, 0, 1]]`` matrix, finite, not mirrored, with ``R`` a rotation
    within ``RIGID_TOLERANCE`` (or, for an ``affine`` method, stretching within ``AFFINE_LIMITS``)
    and ``|t|`` at most ``MAX_TRANSLATION_M``."""
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise CalibrationError(f"{where}: matrix must be 4 rows of 4 numbers") from None
    if m.shape != (4, 4):
        raise CalibrationError(f"{where}: matrix must be 4 rows of 4 numbers, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise CalibrationError(f"{where}: matrix holds NaN or infinite numbers")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
        raise CalibrationError(f"{where}: the last row of the matrix must be [0, 0, 0, 1]")
    linear = m[:3, :3]
    if np.abs(linear).max() > 1e3:  # before any product of them can overflow
        raise CalibrationError(
            f"{where}: the matrix's rotation part holds {np.abs(linear).max():.3g}; a calibration's are about 1"
        )
    det = float(np.linalg.det(linear))
    if abs(det) < 1e-9:
        raise CalibrationError(f"{where}: the matrix is singular")
    if det < 0:
        raise CalibrationError(
            f"{where}: the matrix mirrors space (determinant {det:.3g} < 0); a sensor's view is never a mirror image"
        )
    stretch = np.linalg.svd(linear, compute_uv=False)
    if affine:
        low, high = AFFINE_LIMITS
        if stretch.min() < low or stretch.max() > high:
            raise CalibrationError(
                f"{where}: the affine matrix scales space by {stretch.min():.3g} to {stretch.max():.3g}; "
                f"expected within {low:g} to {high:g}"
            )
    elif np.abs(stretch - 1.0).max() > RIGID_TOLERANCE:
        raise CalibrationError(
            f"{where}: the matrix is not a rotation: it scales space by {stretch.min():.3g} to {stretch.max():.3g} "
            f"(a rigid calibration stays within 1 ± {RIGID_TOLERANCE:g}; a method that fits affine maps says so with "
            f"method: regression or model: affine)"
        )
    shift = float(np.abs(m[:3, 3]).max())  # no squares: 1e300 must not overflow
    if shift > MAX_TRANSLATION_M:
        raise CalibrationError(
            f"{where}: the matrix moves points by {shift:.3g} m; expected at most {MAX_TRANSLATION_M:g} m"
        )
    return m


def parse_calibration(data: Any, source: str = "calibration", lines: dict[str, int] | None = None) -> CalibrationSet:
    """Validate a loaded YAML document. Raises ``CalibrationError`` naming the key (and, with
    ``lines`` mapping ``sensors.ID`` / ``stage`` to line numbers, the line)."""
    lines = lines or {}

    def at(key: str) -> str:
        return f"{source}:{lines[key]}" if key in lines else source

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
        where = f"{at(f'sensors.{cid}')}: sensors.{cid}"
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
            matrix=_parse_matrix(entry["matrix"], where, affine=_is_affine(entry)),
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
        stage = _parse_matrix(st["matrix"], f"{at('stage')}: stage")
    return CalibrationSet(reference=reference, sensors=sensors, stage=stage)


def _is_affine(entry: dict[str, Any]) -> bool:
    return entry.get("method") in AFFINE_METHODS or entry.get("model") == "affine"


def _matrix_lines(root: Any) -> dict[str, int]:
    """``sensors.ID`` and ``stage`` → the line of their matrix (or entry), from the node tree."""
    out: dict[str, int] = {}
    if not isinstance(root, yaml.MappingNode):
        return out

    def matrix_line(node: yaml.Node) -> int:
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                if k.value == "matrix":
                    return line_of(v)
        return line_of(node)

    for key, value in root.value:
        if key.value == "sensors" and isinstance(value, yaml.MappingNode):
            for cid, entry in value.value:
                out[f"sensors.{cid.value}"] = matrix_line(entry)
        elif key.value == "stage":
            out["stage"] = matrix_line(value)
    return out


def load_calibration(path: str | Path) -> CalibrationSet:
    """Read a calibration file. Raises ``CalibrationError`` naming the file (and line) and what
    is wrong."""
    path = Path(path)
    root = compose_yaml(path, "calibration file", CalibrationError)
    try:
        data = construct(root)
    except yaml.YAMLError as e:
        raise CalibrationError(yaml_error_message(path, e)) from e
    return parse_calibration(data, str(path), _matrix_lines(root))
