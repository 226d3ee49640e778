"""Speaker layouts: named speakers at positions in the output frame (SPEC.md §4: the stage frame
when the calibration has one — metres, y = height above the floor, front towards −z), in
channel order.

The presets, all at ear height (1.5 m), round a stage centred on (0, 0):

- ``stereo``: L (−3, 1.5, −3), R (3, 1.5, −3) — the front corners of a 6 m square stage.
- ``quad``: FL (−3, 1.5, −3), FR (3, 1.5, −3), RL (−3, 1.5, 3), RR (3, 1.5, 3) — its four
  corners, in the WAV quadraphonic channel order (front left, front right, back left, back right).
- ``ring8``: S1..S8 on a circle of radius 4 m, S1 at 22.5° left of front and then clockwise seen
  from above (S2 at 22.5° right of front, S3 at 67.5° right, ..., S8 at 67.5° left).

A YAML file names its own, in channel order::

    speakers:
      - {name: L, position: [-3, 1.5, -3]}
      - {name: R, position: [3, 1.5, -3]}
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from kuatro.errors import ConfigError
from kuatro.support.options import read_yaml_text, yaml_error_message

EAR_HEIGHT_M = 1.5


@dataclass(frozen=True, eq=False)
class SpeakerLayout:
    """``positions[i]`` is speaker ``names[i]``, channel ``i`` (output frame, metres)."""

    names: tuple[str, ...]
    positions: np.ndarray  # (N, 3) float64
    source: str = ""  # the preset's name or the file it came from

    def __post_init__(self) -> None:
        positions = np.asarray(self.positions, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) != len(self.names):
            raise ConfigError(f"speakers {self.source}: expected one [x, y, z] per speaker")
        if len(positions) < 2:
            raise ConfigError(f"speakers {self.source}: a layout needs at least two speakers, got {len(positions)}")
        if not np.isfinite(positions).all():
            raise ConfigError(f"speakers {self.source}: positions must be finite numbers")
        object.__setattr__(self, "positions", positions)

    def __len__(self) -> int:
        return len(self.names)

    def __eq__(self, other: object) -> bool:
        """The same speakers at the same places, in the same order (wherever they came from)."""
        if not isinstance(other, SpeakerLayout):
            return NotImplemented
        return self.names == other.names and np.array_equal(self.positions, other.positions)

    __hash__ = None  # type: ignore[assignment]

    @property
    def centroid(self) -> np.ndarray:
        return self.positions.mean(axis=0)

    def to_dict(self) -> dict[str, object]:
        """The layout as the YAML file would hold it (and the monitor draws it)."""
        return {
            "speakers": [{"name": n, "position": [float(c) for c in p]} for n, p in zip(self.names, self.positions)]
        }


def ring(
    n: int, radius_m: float, height_m: float = EAR_HEIGHT_M, *, first_deg: float | None = None, source: str = ""
) -> SpeakerLayout:
    """``n`` speakers evenly on a circle round (0, 0), clockwise seen from above, the first at
    ``first_deg`` clockwise from front (default: half a step left of front)."""
    step = 360.0 / n
    start = -step / 2 if first_deg is None else first_deg
    az = np.radians(start + step * np.arange(n))
    # Clockwise from front (−z) seen from above (+y): towards +x, the right.
    positions = np.stack([radius_m * np.sin(az), np.full(n, height_m), -radius_m * np.cos(az)], axis=1)
    return SpeakerLayout(tuple(f"S{i + 1}" for i in range(n)), positions, source or f"ring{n}")


def _corners(names: tuple[str, ...], corners: list[tuple[float, float]], source: str) -> SpeakerLayout:
    return SpeakerLayout(names, np.array([(x, EAR_HEIGHT_M, z) for x, z in corners]), source)


PRESETS = {
    "stereo": lambda: _corners(("L", "R"), [(-3, -3), (3, -3)], "stereo"),
    "quad": lambda: _corners(("FL", "FR", "RL", "RR"), [(-3, -3), (3, -3), (-3, 3), (3, 3)], "quad"),
    "ring8": lambda: ring(8, 4.0, source="ring8"),
}


def load_layout(spec: str, base: Path | None = None) -> SpeakerLayout:
    """A preset name (``stereo``, ``quad``, ``ring8``) or the path of a speakers YAML file
    (relative to ``base`` when given).

    :raises ConfigError: an unknown preset, or the file unreadable or invalid (``FILE:LINE:
        problem``).
    """
    if spec in PRESETS:
        return PRESETS[spec]()
    path = Path(spec)
    if base is not None and not path.is_absolute():
        path = base / path
    if path.suffix.lower() not in (".yaml", ".yml") and not path.exists():
        close = difflib.get_close_matches(spec, list(PRESETS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"speakers {spec!r}: not a preset ({', '.join(PRESETS)}) nor a .yaml file{hint}")
    return read_layout_file(path)


def read_layout_file(path: Path) -> SpeakerLayout:
    """Read ``speakers: [{name, position: [x, y, z]}, ...]``. Errors name the file and line."""
    text = read_yaml_text(path, "speakers file", ConfigError)
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as e:
        raise ConfigError(yaml_error_message(path, e)) from e

    def at(node: yaml.Node | None) -> str:
        return f"{path}:{node.start_mark.line + 1}" if node is not None else str(path)

    if not isinstance(root, yaml.MappingNode):
        raise ConfigError(f"{at(root)}: expected `speakers:` with a list of {{name, position: [x, y, z]}}")
    found = [(k, v) for k, v in root.value if k.value == "speakers"]
    other = [k for k, _ in root.value if k.value != "speakers"]
    if other:
        raise ConfigError(f"{at(other[0])}: unknown key {other[0].value!r} (a speakers file holds only `speakers:`)")
    if not found or not isinstance(found[0][1], yaml.SequenceNode):
        raise ConfigError(
            f"{at(found[0][1] if found else root)}: `speakers:` must be a list of {{name, position: [x, y, z]}}"
        )
    names: list[str] = []
    positions: list[list[float]] = []
    for item in found[0][1].value:
        value = yaml.safe_load(yaml.serialize(item))
        if not isinstance(value, dict) or set(value) - {"name", "position"} or "position" not in value:
            raise ConfigError(f"{at(item)}: each speaker is {{name: NAME, position: [x, y, z]}}, got {value!r}")
        position = value["position"]
        ok = (
            isinstance(position, list)
            and len(position) == 3
            and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in position)
        )
        if not ok:
            raise ConfigError(f"{at(item)}: position must be three numbers [x, y, z] in metres, got {position!r}")
        name = str(value.get("name", f"S{len(names) + 1}"))
        if name in names:
            raise ConfigError(f"{at(item)}: speaker name {name!r} is used twice")
        names.append(name)
        positions.append([float(c) for c in position])
    if len(names) < 2:
        raise ConfigError(f"{at(found[0][1])}: a layout needs at least two speakers, got {len(names)}")
    return SpeakerLayout(tuple(names), np.array(positions), str(path))
