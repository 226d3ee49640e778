"""The complete sensor of docs/writing-a-sensor.md works as the page says: it keeps the sensor
contract, `kuatro record --sensor` records it, and `kuatro perform --sensor` performs with it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from conftest import import_file, write_doc_example
from kuatro.cli import main
from kuatro.testing import check_sensor, standing_at
from kuatro.wire.take import read_take


def write_example(folder: Path) -> Path:
    return write_doc_example("writing-a-sensor.md", folder / "posefile.py")


def write_poses(path: Path, seconds: float = 3.0) -> Path:
    """A dancer walking across, 2.5 m in front of the camera (its own space: +z out of the lens),
    raising the left hand half-way; a second body for the last second."""
    lines = []
    for k in range(int(seconds * 30)):
        t = k / 30
        body = standing_at(-1.0 + t / 2, 2.5)
        body[:, 1] -= 1.0  # the camera is a metre above the floor
        if t > seconds / 2:
            body[7] = body[3] + (0.0, 0.3, 0.0)  # HandLeft above the head
        bodies = [{"id": 0, "joints": np.c_[body, np.ones(25)].round(4).tolist()}]
        if t > seconds - 1:
            bodies.append({"id": 1, "joints": np.c_[standing_at(1.0, 3.0) - (0, 1, 0), np.ones(25)].round(4).tolist()})
        lines.append(json.dumps({"t": round(t, 4), "bodies": bodies}))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_documented_sensor_keeps_the_contract(tmp_path):
    module = import_file(write_example(tmp_path))
    poses = write_poses(tmp_path / "poses.jsonl")
    check_sensor(module.PoseFile, options={"path": str(poses)})


def test_a_missing_file_is_sensor_unavailable(tmp_path):
    module = import_file(write_example(tmp_path))
    assert check_sensor(module.PoseFile, options={"path": str(tmp_path / "absent.jsonl")}) == []


def test_the_documented_commands_run(tmp_path):
    write_example(tmp_path)
    poses = write_poses(tmp_path / "poses.jsonl")
    take = tmp_path / "poses.take.jsonl"
    base = ["--no-entry-points", "--plugins-dir", str(tmp_path)]
    assert (
        main([*base, "record", "--sensor", f"posefile:path={poses}", "--fast", "--duration", "5", "--out", str(take)])
        == 0
    )
    addresses = [line.address for line in read_take(take)]
    assert addresses.count("/newUser") == 2  # the file ends with both still in view: nobody is lost
    skeletons = sum(len(json.loads(line)["bodies"]) for line in poses.read_text().splitlines())
    assert addresses.count("/jointCoordinates") == skeletons
    argv = [
        *base,
        "perform",
        "liminal",
        "--sensor",
        f"posefile:path={poses}",
        "--calibration",
        "none",
        "--fast",
        "--duration",
        "2.5",
        "--midi-file",
        str(tmp_path / "m.mid"),
    ]
    assert main(argv) == 0
