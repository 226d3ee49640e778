"""Speaker layouts: the documented presets and the speakers file, with file:line errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.errors import ConfigError
from kuatro.spatial import load_layout


def test_the_presets_are_where_the_documentation_says():
    assert load_layout("stereo").names == ("L", "R")
    assert load_layout("stereo").positions.tolist() == [[-3, 1.5, -3], [3, 1.5, -3]]
    quad = load_layout("quad")
    assert quad.names == ("FL", "FR", "RL", "RR")
    assert quad.positions.tolist() == [[-3, 1.5, -3], [3, 1.5, -3], [-3, 1.5, 3], [3, 1.5, 3]]
    ring8 = load_layout("ring8")
    assert len(ring8) == 8
    assert np.linalg.norm(ring8.positions[:, [0, 2]], axis=1) == pytest.approx(np.full(8, 4.0))
    # S1 front left of centre, S2 front right, then clockwise seen from above: S3 on the right.
    assert ring8.positions[0, 0] < 0 > ring8.positions[0, 2]
    assert ring8.positions[1, 0] > 0 > ring8.positions[1, 2]
    assert ring8.positions[2, 0] > 3


def test_a_speakers_file_in_channel_order(tmp_path):
    path = tmp_path / "room.yaml"
    path.write_text("speakers:\n  - {name: A, position: [1, 2, 3]}\n  - name: B\n    position: [-1, 2.5, 3]\n")
    layout = load_layout(str(path))
    assert layout.names == ("A", "B")
    assert layout.positions.tolist() == [[1, 2, 3], [-1, 2.5, 3]]
    assert load_layout("room.yaml", base=tmp_path).names == ("A", "B")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "speakers:\n  - {name: A, position: [1, 2, 3]}\n  - {name: B, position: [1, 2]}\n",
            r"room.yaml:3: position must be three numbers",
        ),
        (
            "speakers:\n  - {name: A, position: [1, 2, 3]}\n  - {name: A, position: [1, 2, 4]}\n",
            r"room.yaml:3: speaker name 'A' is used twice",
        ),
        ("speakers:\n  - {name: A, position: [1, 2, 3]}\n", r"room.yaml:2: a layout needs at least two speakers"),
        ("speaker:\n  - {name: A, position: [1, 2, 3]}\n", r"room.yaml:1: unknown key 'speaker'"),
        ("speakers:\n  - {name: A, postion: [1, 2, 3]}\n", r"room.yaml:2: each speaker is"),
        ("speakers: [\n", r"room.yaml:2: not valid YAML"),
        (
            "speakers:\n  - {name: A, position: [1, .nan, 3]}\n  - {name: B, position: [1, 2, 3]}\n",
            r"room.yaml:2: position must be",
        ),
    ],
)
def test_a_bad_speakers_file_names_the_line(tmp_path, text, message):
    path = tmp_path / "room.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_layout(str(path))


def test_an_unknown_preset_or_missing_file():
    with pytest.raises(ConfigError, match="not a preset"):
        load_layout("quadd")
    with pytest.raises(ConfigError, match="cannot read speakers file"):
        load_layout("/nonexistent/room.yaml")


@settings(max_examples=150, deadline=None)
@given(st.text(max_size=200))
def test_any_text_is_a_layout_or_one_config_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("speakers") / "room.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        layout = load_layout(str(path))
    except ConfigError as e:
        assert str(e).startswith(str(path)) and "\n" not in str(e)
    else:
        assert len(layout) >= 2 and np.isfinite(layout.positions).all()


speaker_value = st.one_of(st.none(), st.integers(), st.floats(), st.text(max_size=5), st.lists(st.floats(), max_size=4))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.dictionaries(st.sampled_from(["name", "position", "x"]), speaker_value, max_size=3), max_size=4))
def test_any_list_of_speakers_is_a_layout_or_one_config_error(tmp_path_factory, speakers):
    import yaml

    path = tmp_path_factory.mktemp("speakers") / "room.yaml"
    path.write_text(yaml.safe_dump({"speakers": speakers}), encoding="utf-8")
    try:
        layout = load_layout(str(path))
    except ConfigError as e:
        assert str(e).startswith(str(path)) and "\n" not in str(e)
    else:
        assert len(layout) == len(speakers) and np.isfinite(layout.positions).all()
