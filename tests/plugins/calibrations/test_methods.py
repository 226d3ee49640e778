"""The three calibration plugins: registered, documented, options checked, same report shape."""

from __future__ import annotations

import numpy as np
import pytest

from kuatro.calibration.base import PointPairs
from kuatro.calibration.rigid import apply, rotation_y, to_matrix, transform_error
from kuatro.commands.plugins import list_plugins
from kuatro.errors import CalibrationError, ConfigError
from kuatro.registry import load_plugins


@pytest.fixture(scope="module")
def plugins():
    return load_plugins(entry_points=False)


def _pairs(seed: int = 0) -> tuple[PointPairs, np.ndarray]:
    rng = np.random.default_rng(seed)
    truth = to_matrix(rotation_y(np.radians(75)), np.array([1.5, 0.2, -2.0]))
    frames = 60
    base = rng.normal(0, 0.4, (25, 3)) + [0, 1, 3]
    sway = np.sin(np.linspace(0, 6, frames))[:, None, None] * rng.normal(0, 0.3, (1, 25, 3))
    src = base + sway + np.linspace(0, 1.5, frames)[:, None, None] * [1, 0, 0]
    dst = apply(truth, src) + rng.normal(0, 0.01, src.shape)
    body, joint = np.divmod(np.arange(frames * 25), 25)
    return PointPairs(src.reshape(-1, 3), dst.reshape(-1, 3), np.ones(frames * 25), body / 30, joint, body), truth


def test_kuatro_plugins_lists_the_three_methods(plugins) -> None:
    rows = list_plugins(plugins)
    for name in ("regression", "ga", "kabsch"):
        assert any(r.startswith(f"calibration {name}  ") for r in rows), name


@pytest.mark.parametrize("name", ["kabsch", "regression", "ga"])
def test_every_method_recovers_the_transform_and_reports_the_same_way(plugins, name: str) -> None:
    pairs, truth = _pairs()
    result = plugins.calibration(name)(seed=0).fit(pairs)
    rot, trans = transform_error(result.matrix, truth, at=pairs.source.mean(axis=0))
    assert rot < 0.5 and trans < 0.01
    assert result.method == name and result.pairs == len(pairs)
    assert result.fitness == pytest.approx(1.0 / (1.0 + result.rms_m**2))
    assert 0.005 < result.rms_m < 0.03


def test_options_are_checked_by_name(plugins) -> None:
    with pytest.raises(ConfigError, match="unknown option 'modle'.*'model'"):
        plugins.calibration("kabsch")({"modle": "rigid"})
    with pytest.raises(ConfigError, match="model must be"):
        plugins.calibration("kabsch")({"model": "projective"})
    with pytest.raises(ConfigError, match="mode must be"):
        plugins.calibration("ga")({"mode": "4d"})
    assert plugins.calibration("ga")({"population": "50", "epochs": "10"}).options.population == 50


def test_too_few_pairs_is_a_calibration_error(plugins) -> None:
    pairs, _ = _pairs()
    few = PointPairs(*(np.asarray(getattr(pairs, f))[:5] for f in ("source", "target", "weight", "t", "joint", "body")))
    with pytest.raises(CalibrationError, match="too few"):
        plugins.calibration("kabsch")().fit(few)
