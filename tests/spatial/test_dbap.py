"""DBAP against the equations of Lossius, Baltazar & de la Hogue (ICMC 2009, revised 2011),
worked by hand: the numbers below come from the paper's formulas evaluated on paper (with a
pocket calculator), not from the code under test.

    a = R / (20 log10 2)      R = 6 dB → a = 0.996578...,  R = 3 dB → a = 0.498289...
    d_i = sqrt(|x − x_i|² + r_s²),  g_i = d_i^−a / sqrt(Σ d_j^−2a)
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.spatial import dbap_gains, load_layout, rolloff_exponent

QUAD = load_layout("quad").positions  # FL (−3,1.5,−3), FR (3,1.5,−3), RL (−3,1.5,3), RR (3,1.5,3)


def test_the_exponent_of_the_rolloff():
    assert rolloff_exponent(6.0) == pytest.approx(0.9965784, abs=1e-7)
    assert rolloff_exponent(3.0) == pytest.approx(0.4982892, abs=1e-7)


def test_a_source_at_the_centre_of_a_quad_is_heard_equally_from_every_speaker():
    # All four distances equal: g_i = 1 / sqrt(4) = 0.5.
    assert dbap_gains(np.array([0.0, 1.5, 0.0]), QUAD) == pytest.approx([0.5, 0.5, 0.5, 0.5], abs=1e-12)


def test_two_speakers_at_one_and_two_metres():
    # d = 1, 2; R = 6 dB: g_A/g_B = 2^a = 1.995262; g_A = 1.995262 / sqrt(1 + 1.995262²).
    speakers = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    assert dbap_gains(np.array([1.0, 0.0, 0.0]), speakers) == pytest.approx([0.894002, 0.448063], abs=1e-6)


def test_blur_is_added_in_quadrature():
    # Source (1, 1.5, −1), r_s = 0.5: d² = 20 + 0.25, 8 + 0.25, 32 + 0.25, 20 + 0.25
    # → d = 4.5, 2.872281, 5.678908, 4.5; R = 6 dB.
    g = dbap_gains(np.array([1.0, 1.5, -1.0]), QUAD, blur_m=0.5)
    assert g == pytest.approx([0.443856, 0.694322, 0.351995, 0.443856], abs=1e-6)


@pytest.mark.parametrize(("rolloff_db", "expected"), [(3.0, [0.587535, 0.393450]), (6.0, [0.645200, 0.289338])])
def test_a_source_on_the_left_wall(rolloff_db, expected):
    # Source (−3, 1.5, 0): d = 3 to FL and RL, sqrt(45) = 6.708204 to FR and RR.
    g = dbap_gains(np.array([-3.0, 1.5, 0.0]), QUAD, rolloff_db=rolloff_db)
    near, far = expected
    assert g == pytest.approx([near, far, near, far], abs=1e-6)


@pytest.mark.parametrize("rolloff_db", [3.0, 6.0, 9.0])
def test_the_rolloff_is_the_level_difference_per_doubling_of_distance(rolloff_db):
    # Speakers at 1.5 m and 3 m from the source (no blur): they differ by R dB.
    speakers = np.array([[-1.5, 0.0, 0.0], [3.0, 0.0, 0.0]])
    g = dbap_gains(np.zeros(3), speakers, rolloff_db=rolloff_db)
    assert 20 * math.log10(g[0] / g[1]) == pytest.approx(rolloff_db, abs=1e-9)


def test_a_source_on_a_speaker_with_no_blur_plays_from_that_speaker_alone():
    assert dbap_gains(QUAD[2], QUAD) == pytest.approx([0, 0, 1, 0])


coordinate = st.floats(-20, 20, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=1, max_size=8),
    st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=2, max_size=16, unique=True),
    st.floats(0.5, 12),
    st.floats(0, 3),
)
def test_the_squares_of_the_gains_sum_to_one(sources, speakers, rolloff_db, blur_m):
    g = dbap_gains(np.array(sources), np.array(speakers), rolloff_db=rolloff_db, blur_m=blur_m)
    assert g.shape == (len(sources), len(speakers))
    assert np.all(g >= 0)
    assert (g**2).sum(axis=1) == pytest.approx(np.ones(len(sources)), abs=1e-9)


def test_vectorised_over_sources_like_one_at_a_time():
    rng = np.random.default_rng(3)
    sources = rng.uniform(-4, 4, size=(50, 3))
    together = dbap_gains(sources, QUAD, blur_m=0.2)
    one_by_one = np.array([dbap_gains(s, QUAD, blur_m=0.2) for s in sources])
    assert together == pytest.approx(one_by_one)
