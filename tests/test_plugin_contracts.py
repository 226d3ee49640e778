"""Every registered sensor, calibration and view keeps the contract that kuatro.testing checks,
the same checks a third-party plugin's own tests call."""

from __future__ import annotations

import importlib.util
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from kuatro.clock import VirtualClock
from kuatro.registry import load_plugins
from kuatro.testing import check_calibration, check_sensor, check_view
from kuatro.wire.take import TakeWriter

PLUGINS = load_plugins(entry_points=False)

# Options that keep each check quick; a plugin not named here is checked with its defaults.
CALIBRATION_OPTIONS: dict[str, dict[str, Any]] = {"ga": {"population": 80, "epochs": 80}}


@pytest.fixture()
def udp_sink() -> Iterator[int]:
    """A port on loopback that takes whatever a view sends."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        yield s.getsockname()[1]


def small_take(path: Path) -> Path:
    """Two seconds of one simulated sensor, as a take."""
    sensor = PLUGINS.sensor("simulated")(options={"sensors": 1, "index": 0}, seed=5)
    with TakeWriter(path, {"source": "test"}) as writer:
        for capture in sensor.captures(VirtualClock(0.0)):
            if capture.t > 2.0:
                break
            for address, args in capture.messages:
                writer.write(capture.t, address, args)
    sensor.close()
    return path


def view_arguments(name: str, tmp_path: Path, port: int) -> tuple[str | None, dict[str, Any]]:
    return {
        "osc": (f"127.0.0.1:{port}", {}),
        "midi": (None, {"file": str(tmp_path / "contract.mid")}),
        "monitor": ("127.0.0.1:0", {"save": str(tmp_path / "calibration.yaml")}),  # any free port
    }.get(name, (None, {}))


@pytest.mark.parametrize("name", sorted(PLUGINS.views))
def test_every_view_keeps_the_view_contract(name, tmp_path, udp_sink):
    argument, options = view_arguments(name, tmp_path, udp_sink)
    check_view(PLUGINS.view(name), argument, options)


@pytest.mark.parametrize("name", sorted(PLUGINS.sensors))
def test_every_sensor_keeps_the_sensor_contract(name, tmp_path):
    argument = str(small_take(tmp_path / "small.take.jsonl")) if name == "replay" else None
    if name == "video":  # a still image: an empty room at fps
        import matplotlib.pyplot as plt

        argument = str(tmp_path / "room.png")
        plt.imsave(argument, np.full((48, 64, 3), 0.4))
        argument += ",fps=5"
    captures = check_sensor(PLUGINS.sensor(name), argument)
    # Real hardware (a Kinect, a camera) or the webcam extra missing: SensorUnavailable here,
    # checked by check_sensor.
    needs_extra = name == "video" and importlib.util.find_spec("mediapipe") is None
    if name not in ("kinect2", "webcam") and not needs_extra:
        assert captures


@pytest.mark.parametrize("name", sorted(PLUGINS.calibrations))
def test_every_calibration_keeps_the_calibration_contract(name):
    check_calibration(PLUGINS.calibration(name), CALIBRATION_OPTIONS.get(name))


def test_the_checks_catch_a_broken_view():
    from kuatro.view import View

    class Scribbler(View):
        name = "scribbler"
        description = "writes into the frames it is given"

        def _update(self, frame):
            frame.positions[:] = 0.0

    with pytest.raises(ValueError, match="read-only"):
        check_view(Scribbler)


def test_the_checks_catch_a_calibration_that_misses():
    import numpy as np

    from kuatro.calibration.base import Calibration, CalibrationResult

    class Identity(Calibration):
        name = "identity"
        description = "assumes every sensor is the reference"

        def _fit(self, pairs):
            return CalibrationResult(np.eye(4), self.name, 1.0, 0.5, len(pairs))

    with pytest.raises(AssertionError, match="from the truth"):
        check_calibration(Identity)
