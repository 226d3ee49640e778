"""A view plugin written outside Kuatro, loaded with --plugins-dir, works with --view and with
the ``views:`` of --config under both ``kuatro perform`` and ``kuatro server``; it gets the same
calls in the same order either way, and the lifecycle hooks fire whichever command runs."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from kuatro.cli import main

ROOT = Path(__file__).resolve().parents[2]
MINIMAL = ROOT / "examples" / "minimal_piece.py"

PLUGIN = '''
"""A view that writes down every call its host makes, and hooks that note the server's life."""
import json
from dataclasses import dataclass

import kuatro
from kuatro.view import View


@dataclass(frozen=True)
class CallsOptions:
    path: str = "calls.json"


class CallsView(View):
    name = "calls"
    description = "writes down every call"
    Options = CallsOptions
    accepts_sound = True

    def open(self):
        self.calls = ["open:" + ("show" if self.show is not None else "no-show")]

    def _update(self, frame):
        self.calls.append("update")

    def _play(self, event):
        self.calls.append("play")

    def _tick(self, t):
        self.calls.append("tick")

    def close(self):
        self.calls.append("close")
        with open(self.options.path, "a") as f:
            f.write(json.dumps(self.calls) + "\\n")


@kuatro.hookimpl
def register_views(register):
    register(CallsView)


@kuatro.hookimpl
def server_started(server):
    with open(HOOKS, "a") as f:
        f.write("started\\n")


@kuatro.hookimpl
def server_stopped(server):
    with open(HOOKS, "a") as f:
        f.write("stopped\\n")
'''


@pytest.fixture()
def plugin_dir(tmp_path: Path) -> Path:
    d = tmp_path / "plugins"
    d.mkdir()
    hooks = tmp_path / "hooks.txt"
    (d / "calls_view.py").write_text(f"HOOKS = {str(hooks)!r}\n" + textwrap.dedent(PLUGIN))
    return d


def calls_of(path: Path) -> list[list[str]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def check_order(calls: list[str], *, sound: bool) -> None:
    assert calls[0] == "open:show" and calls[-1] == "close"
    body = calls[1:-1]
    assert "open:show" not in body and "close" not in body
    assert body.count("update") > 10 and body.count("tick") >= body.count("update")
    assert ("play" in body) is sound


def test_perform_hosts_an_outside_view_from_view_option_and_config(tmp_path, plugin_dir):
    from_option, from_config = tmp_path / "option.json", tmp_path / "config.json"
    config = tmp_path / "room.yaml"
    config.write_text(f"views:\n  - calls: {{path: {str(from_config)!r}}}\n")
    argv = [
        "--no-entry-points",
        "--plugins-dir",
        str(plugin_dir),
        "perform",
        str(MINIMAL),
        "--fast",
        "--duration",
        "4",
        "--view",
        f"calls:path={from_option}",
        "--config",
        str(config),
        "--midi-file",
        str(tmp_path / "m.mid"),
    ]
    assert main(argv) == 0
    for path in (from_option, from_config):
        (calls,) = calls_of(path)
        check_order(calls, sound=True)  # the minimal piece's chord sounds at 2 s


def test_server_hosts_an_outside_view_and_fires_the_lifecycle_hooks(tmp_path, plugin_dir):
    out = tmp_path / "server.json"
    argv = [
        "--no-entry-points",
        "--plugins-dir",
        str(plugin_dir),
        "server",
        "--listen",
        "127.0.0.1:0",
        "--duration",
        "0.6",
        "--view",
        f"calls:path={out}",
    ]
    assert main(argv) == 0
    (calls,) = calls_of(out)
    check_order(calls, sound=False)  # idle steps still reach the view; no piece, no sound
    assert (tmp_path / "hooks.txt").read_text().split() == ["started", "stopped"]


def test_perform_listening_on_the_network_fires_the_lifecycle_hooks(tmp_path, plugin_dir):
    argv = [
        "--no-entry-points",
        "--plugins-dir",
        str(plugin_dir),
        "perform",
        str(MINIMAL),
        "--listen",
        "127.0.0.1:0",
        "--duration",
        "0.3",
        "--midi-file",
        str(tmp_path / "m.mid"),
    ]
    assert main(argv) == 0
    assert (tmp_path / "hooks.txt").read_text().split() == ["started", "stopped"]


def test_view_option_errors_are_one_line(capsys, plugin_dir):
    assert main(["--no-entry-points", "server", "--view", "nosuchview:x=1", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("kuatro: error: --view 'nosuchview:x=1': expected NAME[:ARGUMENT]") and "\n" not in err
    argv = [
        "--no-entry-points",
        "--plugins-dir",
        str(plugin_dir),
        "server",
        "--view",
        "calls:colour=red",
        "--duration",
        "0.1",
    ]
    assert main(argv) == 2
    assert "unknown option 'colour'" in capsys.readouterr().err


def test_live_recalibration_reaches_the_calibration_changed_hook(tmp_path):
    """Both commands build their core with kuatro.commands.hosting.build_core: a re-calibration
    the drift monitor makes is logged and handed to every plugin's calibration_changed."""
    from types import SimpleNamespace

    import kuatro
    from kuatro.calibration.file import CalibrationSet, SensorCalibration
    from kuatro.commands.hosting import build_core
    from kuatro.registry import load_plugins

    heard = []

    class Listener:
        @kuatro.hookimpl
        def calibration_changed(self, client_id, before_rms_m, after_rms_m, path):
            heard.append((client_id, before_rms_m, after_rms_m, path))

    plugins = load_plugins(entry_points=False, extra=(Listener(),))
    calibration = CalibrationSet("k1", {k: SensorCalibration(np.eye(4)) for k in ("k1", "k2")})
    path = tmp_path / "room.yaml"
    core = build_core(calibration, plugins, calibration_path=path)
    assert core.monitor is not None  # a file of two sensors: live re-calibration is on
    core.on_recalibration(SimpleNamespace(client_id="k2", before_rms_m=0.2, after_rms_m=0.01))
    assert heard == [("k2", 0.2, 0.01, path)]
    assert build_core(calibration, plugins, calibration_path=path, recalibrate="off").monitor is None


def test_live_recalibration_switched_on_later_writes_the_file_in_use(tmp_path):
    """Off at the start (``--no-recalibrate``, ``kuatro perform``), the drift monitor is there for
    the monitor page's switch, and writes the calibration file in use, as the hook reports."""
    from kuatro.calibration.file import CalibrationSet, SensorCalibration
    from kuatro.commands.hosting import build_core
    from kuatro.registry import load_plugins

    calibration = CalibrationSet("k1", {k: SensorCalibration(np.eye(4)) for k in ("k1", "k2")})
    path = tmp_path / "room.yaml"
    core = build_core(calibration, load_plugins(entry_points=False), calibration_path=path, recalibrate="off")
    assert not core.live_recalibration and core.monitor is None
    core.live_recalibration = True
    assert core.live_recalibration and core.monitor.save_path == path
    core.live_recalibration = False
    assert core.monitor is None
    core.live_recalibration = True  # the same monitor, not a new one
    assert core.monitor.save_path == path
