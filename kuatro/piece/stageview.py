"""A stick figure of the dancers seen from above and from the front, with the stage zones, as
text for the live display (the monitor page is the graphical one).

Top view: x across, z up the page (the audience, −z, at the bottom). Front view: x across,
height up. Each person is drawn in the digit of their order of entry (0, 1, …) at their head
and ``•`` along their bones; zones are ``·`` outlines (a cylinder's circle from above, its
height range from the front; a box's rectangle in both).
"""

from __future__ import annotations

import numpy as np

from kuatro.piece.zones import Box, Cylinder, Zone
from kuatro.skeleton import BONES, JOINT_INDEX

_BONES = np.array(BONES)
_ALONG = np.linspace(0.0, 1.0, 6)[None, :, None]  # points drawn along each bone
_HEAD = JOINT_INDEX["Head"]


class Canvas:
    """A character grid over a rectangle of the world (metres)."""

    def __init__(self, width: int, height: int, x: tuple[float, float], y: tuple[float, float]) -> None:
        self.w, self.h, self.x, self.y = width, height, x, y
        self.grid = np.full((height, width), " ", dtype="<U1")

    def cells(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Columns and rows of world points (NaN and off-canvas points dropped)."""
        c = (px - self.x[0]) / (self.x[1] - self.x[0]) * (self.w - 1)
        r = (self.y[1] - py) / (self.y[1] - self.y[0]) * (self.h - 1)  # up is up
        ok = np.isfinite(c) & np.isfinite(r)
        c, r = np.round(c[ok]).astype(int), np.round(r[ok]).astype(int)
        inside = (c >= 0) & (c < self.w) & (r >= 0) & (r < self.h)
        return c[inside], r[inside]

    def plot(self, px: np.ndarray, py: np.ndarray, char: str) -> None:
        c, r = self.cells(np.asarray(px, float).ravel(), np.asarray(py, float).ravel())
        self.grid[r, c] = char

    def lines(self) -> list[str]:
        return ["".join(row) for row in self.grid]


def _outline(zone: Zone, view: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(0, 2 * np.pi, 48)
    if isinstance(zone, Cylinder):
        cx, cz = zone.centre
        if view == "top":
            return cx + zone.radius * np.sin(a), cz + zone.radius * np.cos(a)
        xs = np.array([cx - zone.radius, cx + zone.radius])
        return _rectangle(xs, np.array([zone.bottom, min(zone.top, 2.4)]))
    if isinstance(zone, Box):
        lo, hi = zone.low, zone.high
        axis = 2 if view == "top" else 1
        return _rectangle(np.array([lo[0], hi[0]]), np.array([lo[axis], min(hi[axis], 2.4)]))
    return np.zeros(0), np.zeros(0)


def _rectangle(xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0, 1, 16)
    px = np.concatenate(
        [xs[0] + (xs[1] - xs[0]) * t, np.full(16, xs[1]), xs[1] - (xs[1] - xs[0]) * t, np.full(16, xs[0])]
    )
    py = np.concatenate(
        [np.full(16, ys[0]), ys[0] + (ys[1] - ys[0]) * t, np.full(16, ys[1]), ys[1] - (ys[1] - ys[0]) * t]
    )
    return px, py


def stage_view(
    positions: np.ndarray,
    order: np.ndarray,
    zones: list[Zone],
    *,
    half_width_m: float = 2.5,
    width: int = 31,
    height: int = 11,
) -> list[str]:
    """Top and front views side by side: ``height`` lines of text. ``positions`` is
    ``(n, 25, 3)`` stage metres (NaN where not seen), ``order`` each person's order of entry."""
    top = Canvas(width, height, (-half_width_m, half_width_m), (-half_width_m, half_width_m))
    front = Canvas(width, height, (-half_width_m, half_width_m), (0.0, 2.4))
    for zone in zones:
        for canvas, view in ((top, "top"), (front, "front")):
            px, py = _outline(zone, view)
            canvas.plot(px, py, "·")
    if len(positions):
        # Every bone of every person at once: (n, bones, points, 3).
        a, b = positions[:, _BONES[:, 0]], positions[:, _BONES[:, 1]]
        pts = a[:, :, None, :] + (b - a)[:, :, None, :] * _ALONG
        # From above, z grows upstage (away from the audience): up the page.
        top.plot(pts[..., 0], pts[..., 2], "•")
        front.plot(pts[..., 0], pts[..., 1], "•")
        for k in range(len(positions)):  # one label per person (a handful), not per joint
            label = str(int(order[k]) % 10)
            head = positions[k, _HEAD]
            top.plot(head[0:1], head[2:3], label)
            front.plot(head[0:1], head[1:2], label)
    lines = [f"{'from above (audience below)':<{width}}  {'from the front':<{width}}"]
    lines += [f"{t}  {f}" for t, f in zip(top.lines(), front.lines())]
    return lines


def zones_of(gestures: list) -> list[Zone]:  # type: ignore[type-arg]
    """The zones the gestures test (``inside``), once each."""
    out: list[Zone] = []
    for g in gestures:
        for part in g.walk():
            zone = getattr(part, "zone", None)
            if isinstance(zone, Zone) and all(zone is not z for z in out):
                out.append(zone)
    return out
