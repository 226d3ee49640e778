"""Installation files."""

from __future__ import annotations

from pathlib import Path

import pytest

from kuatro.errors import ConfigError
from kuatro.server.installation import load_installation


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "room.yaml"
    path.write_text(text)
    return path


def test_a_complete_installation(tmp_path):
    inst = load_installation(
        write(
            tmp_path,
            """
listen: 0.0.0.0:7000
allowed_networks: [127.0.0.0/8, 192.168.1.0/24]
calibration: room.calibration.yaml
grace_s: 1.5
view_targets: ["127.0.0.1:9000"]
sensors:
  - simulated: {dancers: 2}
views:
  - osc: {host: 127.0.0.1, port: 9001}
""",
        )
    )
    assert inst.listen == "0.0.0.0:7000" and inst.grace_s == 1.5
    assert inst.calibration == tmp_path / "room.calibration.yaml"
    assert [(s.name, s.options) for s in inst.sensors] == [("simulated", {"dancers": 2})]
    assert inst.views[0].where.endswith("room.yaml:10")


@pytest.mark.parametrize(
    "text, message",
    [
        ("lisen: 1\n", r"room.yaml:1: unknown key 'lisen' \(did you mean 'listen'\?\)"),
        ("grace_s: soon\n", r"room.yaml:1: grace_s: expected a positive number, got 'soon'"),
        ("\n\nallowed_networks: [10.0.0.300/8]\n", r"room.yaml:3: allowed_networks: '10.0.0.300/8' is not a network"),
        ("views: [[osc]]\n", r"room.yaml:1: views: each item is"),
        ("listen: [\n", r"room.yaml:2: not valid YAML"),
    ],
)
def test_errors_name_the_file_line_and_key(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_installation(write(tmp_path, text))


def test_view_bundles_is_a_switch(tmp_path):
    path = tmp_path / "room.yaml"
    for text, expected in (("listen: 127.0.0.1:7000\n", False), ("view_bundles: true\n", True)):
        path.write_text(text)
        assert load_installation(path).view_bundles is expected
    path.write_text("view_bundles: yes please\n")
    with pytest.raises(ConfigError, match=r"room.yaml:1: view_bundles: expected true or false, got 'yes please'"):
        load_installation(path)


def test_recalibrate_is_off_propose_or_on_and_proposes_by_default(tmp_path):
    assert load_installation(write(tmp_path, "listen: 127.0.0.1:7000\n")).recalibrate == "propose"
    for text in ("off", "propose", "on", '"off"'):
        assert load_installation(write(tmp_path, f"recalibrate: {text}\n")).recalibrate == text.strip('"')
    with pytest.raises(ConfigError, match=r"room\.yaml:1: recalibrate: expected off, propose or on, got 'always'"):
        load_installation(write(tmp_path, "recalibrate: always\n"))


def test_reenter_s_is_seconds_and_zero_turns_it_off(tmp_path):
    assert load_installation(write(tmp_path, "reenter_s: 4\n")).reenter_s == 4.0
    assert load_installation(write(tmp_path, "reenter_s: 0\n")).reenter_s == 0.0
    assert load_installation(write(tmp_path, "listen: 0.0.0.0:7000\n")).reenter_s is None  # the commands' 10 s
    with pytest.raises(ConfigError, match=r"room.yaml:1: reenter_s: expected a number of seconds ≥ 0"):
        load_installation(write(tmp_path, "reenter_s: -1\n"))
