"""``kuatro calibrate TAKE... --method NAME --out FILE [--reference ID] [--plot PNG]``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import shared_data
from kuatro.calibration.file import load_calibration
from kuatro.calibration.rigid import apply, rotation_y, to_matrix, transform_error
from kuatro.cli import main
from kuatro.wire.protocol import client_joint_message
from kuatro.wire.take import TakeWriter, read_take

POSES = {
    "left": to_matrix(rotation_y(np.radians(150)), np.array([-1.5, 0.9, 2.6])),
    "right": to_matrix(rotation_y(np.radians(210)), np.array([1.5, 0.9, 2.6])),
    "back": to_matrix(rotation_y(np.radians(0)), np.array([0.2, 1.0, -2.8])),
}


def _write_take(path: Path, seconds: float = 12.0) -> None:
    """A person walking a loop, seen by three sensors with 1.5 cm noise."""
    rng = np.random.default_rng(0)
    times = np.arange(0, seconds, 1 / 30)
    base = rng.normal(0, 0.25, (25, 3)) + [0, 1.0, 0]
    base[[15, 19], 1] = 0.02  # feet on the floor
    s = 2 * np.pi * times / seconds
    world = base + np.stack([np.sin(s), 0 * s, 0.6 * np.cos(s)], axis=1)[:, None]
    world[:, [6, 7, 10, 11], 1] += 0.3 * np.sin(4 * s)[:, None]
    with TakeWriter(path, {"source": "test"}) as take:
        for cid in POSES:
            take.write(0.0, "/registerDevice", [cid, "simulated"])
        for i, t in enumerate(times):
            for cid, pose in POSES.items():
                seen = apply(np.linalg.inv(pose), world[i]) + rng.normal(0, 0.015, (25, 3))
                take.write(float(t), *client_joint_message(cid, 0, seen, np.ones(25)))


def test_calibrates_a_take_and_writes_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    take = tmp_path / "three.take.jsonl"
    _write_take(take)
    out = tmp_path / "cal.yaml"
    png = tmp_path / "fitness.png"
    args = ["calibrate", str(take), "--method", "kabsch", "--out", str(out), "--reference", "left", "--plot", str(png)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "reference left" in text
    for cid in ("right", "back"):
        line = next(row for row in text.splitlines() if row.startswith(cid))
        assert "residual" in line and " cm" in line and "fitness" in line and "pairs" in line and "time" in line
    cal = load_calibration(out)
    assert cal.reference == "left" and set(cal.sensors) == set(POSES)
    for cid in ("right", "back"):
        truth = np.linalg.inv(POSES["left"]) @ POSES[cid]
        rot, trans = transform_error(cal.matrix(cid), truth, at=np.array([0.0, 0.0, 2.5]))
        assert rot < 0.5 and trans < 0.01
        entry = yaml.safe_load(out.read_text())["sensors"][cid]
        assert entry["method"] == "kabsch" and 0.005 < entry["rms_m"] < 0.05 and entry["pairs"] > 1000
    assert cal.stage is not None
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("method", ["regression", "ga"])
def test_the_papers_methods_run_from_the_command_line(
    tmp_path: Path, method: str, capsys: pytest.CaptureFixture[str]
) -> None:
    take = tmp_path / "three.take.jsonl"
    _write_take(take, seconds=6.0)
    out = tmp_path / "cal.yaml"
    assert (
        main(["calibrate", str(take), "--method", method, "--out", str(out), "--no-stage", "--reference", "left"]) == 0
    )
    assert yaml.safe_load(out.read_text())["sensors"]["back"]["method"] == method


def test_user_errors_are_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    take = tmp_path / "three.take.jsonl"
    _write_take(take, seconds=3.0)
    out = tmp_path / "cal.yaml"
    assert main(["calibrate", str(take), "--method", "nope", "--out", str(out)]) == 2
    assert "unknown calibration 'nope'" in capsys.readouterr().err
    assert main(["calibrate", str(take), "--out", str(out), "--reference", "k9"]) == 2
    assert "reference 'k9' is not a sensor" in capsys.readouterr().err
    assert main(["calibrate", str(tmp_path / "missing.take.jsonl"), "--out", str(out)]) == 2
    blind = tmp_path / "blind.take.jsonl"
    with TakeWriter(blind) as w:
        w.write(0.0, "/registerDevice", ["k9", "simulated"])
        for line in list(read_take(take))[3:]:
            w.write(line.t, line.address, list(line.args))
    assert main(["calibrate", str(blind), "--out", str(out)]) == 2
    assert "k9 saw nobody" in capsys.readouterr().err
    assert not out.exists()


def test_compare_fits_every_method_on_the_same_pairs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    take = tmp_path / "three.take.jsonl"
    _write_take(take, seconds=6.0)
    out = tmp_path / "cal.yaml"
    assert (
        main(["calibrate", str(take), "--method", "kabsch", "--out", str(out), "--reference", "left", "--compare"]) == 0
    )
    text = capsys.readouterr().out
    assert "held-out RMS cm" in text and "compare" in text
    compared = [line for line in text.splitlines() if line.startswith("compare ")]
    assert {line.split()[4] for line in compared} >= {"kabsch", "ga", "regression"}
    entry = load_calibration(out).sensors["right"]
    assert entry.rms_m is not None and entry.rms_m < 0.05  # 1.5 cm noise per axis in each view


def test_the_real_take(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    take = shared_data("takes/azure-dual-squats.take.jsonl")
    out = tmp_path / "cal.yaml"
    assert (
        main(["calibrate", str(take), "--method", "kabsch", "--out", str(out), "--reference", "master", "--compare"])
        == 0
    )
    text = capsys.readouterr().out
    assert "held-out RMS cm" in text and "compare" in text
    entry = load_calibration(out).sensors["sub"]
    assert entry.rms_m is not None and entry.rms_m < 0.035


def test_ga_plot_has_the_convergence_panel(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    take = tmp_path / "three.take.jsonl"
    _write_take(take, seconds=4.0)
    png = tmp_path / "ga.png"
    args = [
        "calibrate",
        str(take),
        "--method",
        "ga",
        "--option",
        "epochs=40",
        "--out",
        str(tmp_path / "c.yaml"),
        "--reference",
        "left",
        "--plot",
        str(png),
        "--no-stage",
    ]
    assert main(args) == 0
    import matplotlib.image

    image = matplotlib.image.imread(png)
    assert image.shape[1] > 1.5 * image.shape[0]  # two panels side by side: Fig. 5 and Fig. 4
