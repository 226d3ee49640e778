"""The views' rough edges an artist hit (issue 21): each is now one clear line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kuatro.cli import main
from kuatro.errors import ConfigError
from kuatro.plugins.views.osc.presets import Osceleton
from kuatro.support.options import parse_argument_options
from kuatro.testing import FrameBuilder, check_view
from kuatro.view import View
from kuatro.wire.udp import UdpSender

BROKEN = """
import kuatro

class Broken(kuatro.View):
    name = "broken"
    description = "fails at its fifth frame"

    def open(self):
        self.n = 0

    def _update(self, frame):
        self.n += 1
        if self.n == 5:
            raise ValueError("the desk said no")

@kuatro.hookimpl
def register_views(register):
    register(Broken)
"""


def test_an_unresolvable_target_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "server",
        "--listen",
        "127.0.0.1:0",
        "--duration",
        "0.1",
        "--view",
        "spatial:target=nosuchhost.invalid:9500",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot resolve host 'nosuchhost.invalid'" in err[0] and "Traceback" not in err[0]


def test_udp_sender_raises_a_kuatro_error() -> None:
    with pytest.raises(ConfigError, match="cannot resolve host 'nosuchhost.invalid'"):
        UdpSender(("nosuchhost.invalid", 9500))


def test_a_failed_view_is_in_the_summary_and_strict_makes_it_the_exit_status(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "broken.py").write_text(BROKEN)
    argv = [
        "--plugins-dir",
        str(tmp_path),
        "perform",
        "liminal",
        "--fast",
        "--duration",
        "2",
        "--view",
        "broken",
        "--midi-file",
        str(tmp_path / "m.mid"),
    ]
    assert main(argv) == 0
    assert "view disabled during the show: broken in update: ValueError: the desk said no" in capsys.readouterr().out
    assert main([*argv, "--strict"]) == 1


def test_did_you_mean_for_view_names_and_speaker_presets(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["server", "--listen", "127.0.0.1:0", "--duration", "0.1", "--view", "spatail"]) == 2
    assert "no view named 'spatail' (did you mean 'spatial'?)" in capsys.readouterr().err
    assert main(["server", "--listen", "127.0.0.1:0", "--duration", "0.1", "--view", "spatial:speakers=quadd"]) == 2
    assert "(did you mean 'quad'?)" in capsys.readouterr().err


def test_an_address_given_to_a_key_value_view_says_so() -> None:
    with pytest.raises(
        ConfigError,
        match=r"'127.0.0.1:9500' is not an option: this takes key=value options \(e.g. target=127.0.0.1:9500\)",
    ):
        parse_argument_options("127.0.0.1:9500")


def test_a_template_error_points_at_the_templates_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    room = tmp_path / "room.yaml"
    room.write_text(
        'views:\n  - osc:\n      port: 9000\n      templates:\n        - "/{user}/{joint} {x:f}"\n        - '
        '"/{user}/{joitn} {x:f}"\n'
    )
    assert main(["server", "--config", str(room), "--listen", "127.0.0.1:0", "--duration", "0.1"]) == 2
    assert f"{room}:6: views.osc: templates[1]" in capsys.readouterr().err


def test_templates_on_the_command_line() -> None:
    from kuatro.plugins.views.osc.view import OscView

    view = OscView("127.0.0.1:9000,templates=/{user}/{joint} {x:f};/b/{user} {y:f}")
    assert view.options.templates == ["/{user}/{joint} {x:f}", "/b/{user} {y:f}"]


def test_osceleton_keeps_its_ranges_in_a_stage_frame() -> None:
    fb = FrameBuilder()
    frame = fb.frame(0.0, {0: (-1.0, 1.5), 1: (1.0, -1.5)})  # stage frame: feet on the floor
    scaled = Osceleton(stage=True).scale(frame.positions)
    assert (scaled[..., :2] >= 0).all() and (scaled[..., :2] <= 1).all()
    unscaled = Osceleton(stage=False).scale(frame.positions)
    assert (unscaled[..., 1] < 0).any()  # what it was: y −0.34…0.50 in a stage frame


def test_check_view_names_a_view_that_writes_into_frames() -> None:
    class Scribbler(View):
        name = "scribbler"
        description = "writes into the frame"

        def _update(self, frame):  # noqa: ANN001, ANN202
            frame.positions[..., 1] = np.maximum(frame.positions[..., 1], 0)

    with pytest.raises(AssertionError, match="wrote into the frame.*frames are shared by every view"):
        check_view(Scribbler)


def test_check_view_names_a_close_that_needs_open() -> None:
    class NeedsOpen(View):
        name = "needs-open"
        description = "close() assumes open()"

        def close(self) -> None:
            self.sock.close()  # type: ignore[attr-defined]

    with pytest.raises(AssertionError, match="close\\(\\) raised on a view that never opened"):
        check_view(NeedsOpen)
