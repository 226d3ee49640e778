"""Named directions of the stage frame (docs/pieces.md, "The stage": y up, the audience at -z):
unit vectors for ``moves(direction=...)`` and ``offset(along=...)``."""

from __future__ import annotations

DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "up": (0.0, 1.0, 0.0),
    "down": (0.0, -1.0, 0.0),
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}
