"""The checks of user-given values (issue 11): one ConfigError line, or the value."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from kuatro.errors import ConfigError
from kuatro.support.validate import host_port, output_file, port, positive_number, seed


@given(st.text(max_size=40))
def test_host_port_gives_an_address_in_range_or_one_line(text: str) -> None:
    try:
        host, number = host_port(text, "--view")
    except ConfigError as e:
        assert str(e).startswith("--view ") and "\n" not in str(e)
    else:
        assert 1 <= number <= 65535 and host


@pytest.mark.parametrize("value", [0, -5, 65536, 99999, "x", True, 1.5])
def test_bad_ports(value: object) -> None:
    with pytest.raises(ConfigError, match="expected a port from 1 to 65535"):
        port(value)


def test_port_zero_only_where_listening() -> None:
    assert host_port("127.0.0.1:0", "--listen", listen=True) == ("127.0.0.1", 0)
    assert host_port("[::1]:7000", "--listen") == ("::1", 7000)


@pytest.mark.parametrize("value", [-1, 0, math.nan, math.inf, "nan", "-5", "x", True])
def test_positive_numbers(value: object) -> None:
    with pytest.raises(ConfigError, match="expected a number"):
        positive_number(value, "--grace")


@pytest.mark.parametrize("value", [-1, 2**32, "x", 1.5, True])
def test_seeds(value: object) -> None:
    with pytest.raises(ConfigError, match="expected a whole number from 0 to 4294967295"):
        seed(value)
    assert seed("7") == 7


def test_output_file_checks_without_writing(tmp_path: Path) -> None:
    (tmp_path / "old.mid").write_text("keep")
    assert output_file(tmp_path / "old.mid", "--midi-file") == tmp_path / "old.mid"
    assert (tmp_path / "old.mid").read_text() == "keep"
    with pytest.raises(ConfigError, match=r"^--midi-file .*: cannot write: is a folder, not a file$"):
        output_file(tmp_path, "--midi-file")
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match=r"cannot write: .*file is not a folder"):
        output_file(tmp_path / "file" / "x.mid", "--midi-file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "old.mid"]
