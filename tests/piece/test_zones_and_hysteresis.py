"""Properties: zones' signed distances agree with containment; hysteresis never fires twice
without the signal crossing back below the off threshold."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.piece.api import Box, Cylinder, above
from kuatro.piece.gestures import MotionTracker

from .conftest import body, frame

coord = st.floats(-5, 5, allow_nan=False)
size = st.floats(0.05, 3, allow_nan=False)


@given(
    st.tuples(coord, coord, coord),
    st.tuples(size, size, size),
    st.lists(st.tuples(coord, coord, coord), min_size=1, max_size=20),
)
def test_box_signed_distance_is_negative_exactly_inside(low, extent, points):
    high = tuple(a + e for a, e in zip(low, extent))
    box = Box(low, high)
    p = np.array(points)
    inside = np.all((p >= low) & (p <= high), axis=1)
    d = box.signed_distance(p)
    clear = np.abs(d) > 1e-9  # on the surface, rounding decides
    assert np.array_equal((d <= 0)[clear], inside[clear])
    # Outside, the distance is the distance to the nearest point of the box.
    nearest = np.clip(p, low, high)
    assert np.allclose(d[~inside], np.linalg.norm(p - nearest, axis=1)[~inside])


@given(
    st.tuples(coord, coord),
    size,
    st.floats(0, 1),
    size,
    st.lists(st.tuples(coord, coord, coord), min_size=1, max_size=20),
)
def test_cylinder_signed_distance_is_negative_exactly_inside(centre, radius, bottom, height, points):
    cyl = Cylinder(centre, radius, bottom=bottom, top=bottom + height)
    p = np.array(points)
    r = np.hypot(p[:, 0] - centre[0], p[:, 2] - centre[1])
    inside = (r <= radius) & (p[:, 1] >= bottom) & (p[:, 1] <= bottom + height)
    d = cyl.signed_distance(p)
    clear = np.abs(d) > 1e-9
    assert np.array_equal((d <= 0)[clear], inside[clear])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.5, 2.5, allow_nan=False), min_size=2, max_size=60), st.floats(0.01, 0.4))
def test_hysteresis_fires_once_per_excursion(heights, band):
    """Between two firings the hand must have gone below ``threshold - band``."""
    threshold = 1.5
    g = above("HandLeft", threshold, hysteresis=band, refractory_s=0.0)
    tracker = MotionTracker()
    fired_at = []
    for k, y in enumerate(heights):
        m = tracker.update(frame(k / 30, {1: body(HandLeft=(-0.27, y, 2.0))}))
        if g.fires(m):
            fired_at.append(k)
    for a, b in zip(fired_at, fired_at[1:]):
        assert min(heights[a:b]) <= threshold - band
    for k in fired_at:
        assert heights[k] >= threshold
    # The very first frame counts as already held (someone who walks in with the hand up).
    assert 0 not in fired_at
