"""Kuatro's YAML files are read safely and within bounds (issue 11)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.calibration.file import load_calibration
from kuatro.errors import CalibrationError, ConfigError
from kuatro.server.installation import load_installation
from kuatro.support.yamlfile import MAX_YAML_BYTES, load_yaml


def alias_bomb() -> str:
    """The 'billion laughs' file: nine levels of nine aliases, a few hundred bytes."""
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    previous = "a"
    for name in "bcdefghi":
        lines.append(f"{name}: &{name} [" + ",".join([f"*{previous}"] * 9) + "]")
        previous = name
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(("loader", "error"), [(load_calibration, CalibrationError), (load_installation, ConfigError)])
def test_an_alias_bomb_is_refused_at_its_first_alias(tmp_path: Path, loader, error) -> None:
    path = tmp_path / "bomb.yaml"
    path.write_text(alias_bomb())
    assert path.stat().st_size < 500
    with pytest.raises(error, match=rf"^{path}:2: not valid YAML: YAML aliases \(\*a\) are not accepted"):
        loader(path)


def test_a_merge_key_is_an_alias_too(tmp_path: Path) -> None:
    path = tmp_path / "room.yaml"
    path.write_text("base: &b {grace_s: 1}\nother:\n  <<: *b\n")
    with pytest.raises(ConfigError, match=r":3: not valid YAML: YAML aliases"):
        load_installation(path)


@pytest.mark.parametrize(
    ("loader", "what"), [(load_calibration, "calibration file"), (load_installation, "installation file")]
)
def test_a_non_utf8_file_names_its_line(tmp_path: Path, loader, what: str) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes("reference: k1\n# café\n".encode("latin-1"))
    with pytest.raises((CalibrationError, ConfigError), match=rf"^{path}:2: {what} is not UTF-8 text \(byte 0xe9\)"):
        loader(path)


def test_a_huge_file_is_refused_before_parsing(tmp_path: Path) -> None:
    path = tmp_path / "huge.yaml"
    path.write_text("# " + "x" * MAX_YAML_BYTES + "\n")
    with pytest.raises(ConfigError, match=r"larger than 1024 KiB"):
        load_installation(path)


def test_deep_nesting_is_an_error_not_a_crash(tmp_path: Path) -> None:
    path = tmp_path / "deep.yaml"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ConfigError, match=r"nested too deeply|not valid YAML"):
        load_yaml(path, "installation file", ConfigError)


def test_python_tags_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "evil.yaml"
    path.write_text("grace_s: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ConfigError, match=r"^.*evil.yaml:1: not valid YAML"):
        load_installation(path)


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=200))
def test_any_bytes_give_data_or_one_config_error(tmp_path_factory: pytest.TempPathFactory, data: bytes) -> None:
    path = tmp_path_factory.mktemp("y") / "any.yaml"
    path.write_bytes(data)
    try:
        load_installation(path)
    except ConfigError as e:
        assert "\n" not in str(e).strip()
