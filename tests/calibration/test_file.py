"""Calibration files: matrices must be finite, unmirrored and rigid (or near-rigid) unless their
method fits affine maps; errors name the file and the line (issue 11, SPEC.md §4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kuatro.calibration.file import CalibrationSet, SensorCalibration, load_calibration
from kuatro.errors import CalibrationError

IDENTITY = "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]"


def write(tmp_path: Path, matrix: str, extra: str = "") -> Path:
    path = tmp_path / "room.calibration.yaml"
    path.write_text(f"reference: k1\nsensors:\n  k1: {{matrix: {IDENTITY}}}\n  k2:\n{extra}    matrix: {matrix}\n")
    return path


@pytest.mark.parametrize(
    ("matrix", "extra", "message"),
    [
        ("[[2,0,0,0],[0,2,0,0],[0,0,2,0],[0,0,0,1]]", "", "not a rotation: it scales space by 2 to 2"),
        ("[[3,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "    method: kabsch\n", "not a rotation"),
        ("[[-1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "", "mirrors space"),
        ("[[-1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "    method: regression\n", "mirrors space"),
        ("[[1e300,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "", "rotation part holds 1e\\+300"),
        ("[[1,0,0,1e300],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "", "moves points by 1e\\+300 m"),
        ("[[1,0,0,.nan],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "", "NaN or infinite"),
        ("[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,2]]", "", "last row"),
        (
            "[[5,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]",
            "    method: regression\n",
            "affine matrix scales space by 1 to 5",
        ),
    ],
)
def test_a_broken_matrix_is_one_error_with_file_and_line(tmp_path: Path, matrix: str, extra: str, message: str) -> None:
    path = write(tmp_path, matrix, extra)
    line = 5 + extra.count("\n")
    with pytest.raises(CalibrationError, match=rf"^{path}:{line}: sensors.k2: .*{message}"):
        load_calibration(path)


@pytest.mark.parametrize(
    ("matrix", "extra"),
    [
        ("[[0,0,1,0.5],[0,1,0,0],[-1,0,0,3],[0,0,0,1]]", "    method: kabsch\n"),  # a quarter turn
        ("[[1.05,0,0,0],[0,1.05,0,0],[0,0,1.05,0],[0,0,0,1]]", "    method: kabsch\n    model: similarity\n"),
        ("[[1.3,0.1,0,0],[0,0.9,0,0],[0,0,1,0],[0,0,0,1]]", "    method: regression\n"),
        ("[[1.3,0.1,0,0],[0,0.9,0,0],[0,0,1,0],[0,0,0,1]]", "    method: kabsch\n    model: affine\n"),
    ],
)
def test_rigid_near_rigid_and_declared_affine_matrices_load(tmp_path: Path, matrix: str, extra: str) -> None:
    cal = load_calibration(write(tmp_path, matrix, extra))
    assert set(cal.sensors) == {"k1", "k2"}


def test_a_mirrored_stage_is_refused_on_its_line(tmp_path: Path) -> None:
    path = write(tmp_path, IDENTITY)
    path.write_text(path.read_text() + "stage:\n  matrix: [[1,0,0,0],[0,-1,0,0],[0,0,1,0],[0,0,0,1]]\n")
    with pytest.raises(CalibrationError, match=rf"^{path}:7: stage: the matrix mirrors space"):
        load_calibration(path)


def test_what_kuatro_writes_it_reads(tmp_path: Path) -> None:
    angle = 0.7
    rot = np.array(
        [[np.cos(angle), 0, np.sin(angle), 1.5], [0, 1, 0, 0.2], [-np.sin(angle), 0, np.cos(angle), 2.0], [0, 0, 0, 1]]
    )
    cal = CalibrationSet(
        "k1", {"k1": SensorCalibration(np.eye(4)), "k2": SensorCalibration(rot, method="kabsch", rms_m=0.02, pairs=10)}
    )
    cal.save(tmp_path / "c.yaml")
    np.testing.assert_allclose(load_calibration(tmp_path / "c.yaml").matrix("k2"), rot, atol=1e-8)
