"""VBAP against Pulkki (1997): the tangent law for a symmetric pair, constant power, triplets on a
dome, and spaudiopy's implementation as an independent oracle where it is installed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.errors import ConfigError
from kuatro.spatial import VBAP, load_layout, ring

EAR = 1.5


def at_azimuth(deg: float, radius: float = 3.0, height: float = EAR) -> np.ndarray:
    """Stage position at ``deg`` clockwise from front (−z), from (0, height, 0)."""
    a = math.radians(deg)
    return np.array([radius * math.sin(a), height, -radius * math.cos(a)])


@pytest.mark.parametrize("half_angle", [30.0, 45.0])
@pytest.mark.parametrize("source_deg", [-25.0, -10.0, 0.0, 5.0, 20.0, 29.0])
def test_the_tangent_law_for_a_symmetric_pair(half_angle, source_deg):
    # (g_L − g_R) / (g_L + g_R) = tan φ / tan φ0, φ measured towards the left speaker.
    speakers = np.array([at_azimuth(-half_angle), at_azimuth(half_angle)])  # left, right
    vbap = VBAP(speakers, listener=np.array([0.0, EAR, 0.0]))
    g_left, g_right = vbap.gains(at_azimuth(source_deg, radius=5.0))
    phi = math.radians(-source_deg)  # positive to the left
    assert (g_left - g_right) / (g_left + g_right) == pytest.approx(
        math.tan(phi) / math.tan(math.radians(half_angle)), abs=1e-9
    )
    assert g_left**2 + g_right**2 == pytest.approx(1.0)


def test_a_source_on_a_speaker_plays_from_it_alone():
    layout = load_layout("ring8")
    vbap = VBAP(layout.positions)
    assert vbap.dimensions == 2
    for i, position in enumerate(layout.positions):
        expected = np.zeros(8)
        expected[i] = 1.0
        assert vbap.gains(position * np.array([2.0, 1.0, 2.0])) == pytest.approx(expected, abs=1e-12)


def test_the_middle_of_a_pair_is_minus_three_db_on_each():
    vbap = VBAP(load_layout("quad").positions)
    g = vbap.gains(np.array([0.0, EAR, -3.0]))  # front centre, between FL and FR
    assert g == pytest.approx([math.sqrt(0.5), math.sqrt(0.5), 0, 0])


def test_elevation_is_ignored_on_a_ring():
    vbap = VBAP(load_layout("ring8").positions)
    assert vbap.gains(np.array([1.0, 3.0, -2.0])) == pytest.approx(vbap.gains(np.array([1.0, 0.2, -2.0])))


direction = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(direction, direction, direction), min_size=1, max_size=10))
def test_constant_power_and_at_most_a_pair_on_a_ring(sources):
    g = VBAP(load_layout("ring8").positions).gains(np.array(sources))
    assert (g**2).sum(axis=1) == pytest.approx(np.ones(len(sources)), abs=1e-9)
    assert np.all(g >= 0)
    # Two speakers at most, but for a source above or below the listener: every speaker alike.
    assert np.all(((g > 1e-12).sum(axis=1) <= 2) | np.isclose(g, 1 / math.sqrt(8)).all(axis=1))


def dome() -> np.ndarray:
    """Eight at ear height (radius 4 m), four at 4 m high (radius 2.5 m), one overhead."""
    ring8 = ring(8, 4.0, first_deg=0.0).positions
    upper = ring(4, 2.5, 4.0, first_deg=45.0).positions
    return np.vstack([ring8, upper, [[0.0, 5.0, 0.0]]])


def test_triplets_of_the_convex_hull_on_a_dome():
    speakers = dome()
    vbap = VBAP(speakers)
    assert vbap.dimensions == 3
    assert vbap.bases.shape[1] == 3
    listener = vbap.listener
    rng = np.random.default_rng(7)
    directions = rng.normal(size=(300, 3))
    directions[:, 1] = np.abs(directions[:, 1])  # the upper hemisphere the dome covers
    g = vbap.gains(listener + directions)
    assert (g**2).sum(axis=1) == pytest.approx(np.ones(300), abs=1e-9)
    assert np.all((g > 1e-12).sum(axis=1) <= 3)
    # The gains pan each direction exactly (Pulkki eq. 11): Σ g_i l_i is parallel to p.
    unit = (speakers - listener) / np.linalg.norm(speakers - listener, axis=1, keepdims=True)
    panned = g @ unit
    panned /= np.linalg.norm(panned, axis=1, keepdims=True)
    p = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    inside = (g > 1e-12).sum(axis=1) >= 1
    assert np.einsum("ij,ij->i", panned[inside], p[inside]) == pytest.approx(np.ones(inside.sum()), abs=1e-9)


def test_overhead_plays_from_the_overhead_speaker():
    speakers = dome()
    vbap = VBAP(speakers)
    g = vbap.gains(vbap.listener + np.array([0.0, 1.0, 0.0]))
    assert g[-1] == pytest.approx(1.0)


def test_a_stereo_pair_needs_a_listener_off_its_line():
    stereo = load_layout("stereo").positions
    with pytest.raises(ConfigError, match="listener"):
        VBAP(stereo)
    vbap = VBAP(stereo, listener=np.array([0.0, EAR, 0.0]))
    # Behind the pair, outside its arc: the nearer speaker alone.
    assert vbap.gains(np.array([0.5, EAR, 3.0])) == pytest.approx([0, 1])
    assert vbap.gains(np.array([-4.0, EAR, -3.0])) == pytest.approx([1, 0])


def sphere(azimuths: np.ndarray, elevation_deg: float, centre: np.ndarray, radius: float = 3.0) -> np.ndarray:
    az, el = np.radians(azimuths), math.radians(elevation_deg)
    return centre + radius * np.stack(
        [np.cos(el) * np.sin(az), np.full(len(az), math.sin(el)), -np.cos(el) * np.cos(az)], axis=1
    )


def test_agrees_with_spaudiopy_on_a_spherical_layout():
    spa = pytest.importorskip("spaudiopy", reason="spaudiopy (the test-only VBAP oracle) is not installed")
    listener = np.array([0.0, 1.5, 0.0])
    speakers = np.vstack(
        [
            sphere(np.arange(0, 360, 45.0), 0.0, listener),
            sphere(np.arange(45, 360, 90.0), 45.0, listener),
            sphere(np.array([0.0]), 90.0, listener),
            sphere(np.arange(0, 360, 90.0), -30.0, listener),
        ]
    )
    setup = spa.decoder.LoudspeakerSetup(*speakers.T, listener_position=listener)
    setup.pop_triangles(normal_limit=85, aperture_limit=90, opening_limit=150)
    rng = np.random.default_rng(1)
    directions = rng.normal(size=(400, 3))
    sources = listener + 3.0 * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    expected = spa.decoder.vbap(sources, setup)
    covered = np.linalg.norm(expected, axis=1) > 1e-9  # spaudiopy leaves the directions of dropped faces silent
    assert covered.sum() > 300
    expected = expected[covered] / np.linalg.norm(expected[covered], axis=1, keepdims=True)
    assert VBAP(speakers, listener).gains(sources[covered]) == pytest.approx(expected, abs=1e-9)
