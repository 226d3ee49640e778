"""Plots like the paper's: the fitness per frame over time for the chosen method(s) (Fig. 5) and,
for ``ga``, the convergence of the best fitness over epochs across 20 runs with the mean and a
95 % band (Fig. 4). matplotlib, PNG."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from kuatro.calibration.base import Calibration, PointPairs
from kuatro.calibration.ga import GAParams, run_ga
from kuatro.calibration.metrics import fitness_per_body
from kuatro.support.atomic import write_atomic

if TYPE_CHECKING:
    from kuatro.calibration.session import CalibrationReport


def ga_convergence(pairs: PointPairs, params: GAParams, runs: int = 20, seed: int = 0) -> np.ndarray:
    """Best fitness per epoch of ``runs`` seeded GA runs: ``(runs, epochs)``."""
    return np.stack(
        [run_ga(pairs.source, pairs.target, pairs.weight, params, seed=seed + k).history for k in range(runs)]
    )


def plot_report(
    report: CalibrationReport,
    methods: Mapping[str, Callable[[], Calibration]],
    path: str | Path,
    *,
    seed: int = 0,
    runs: int = 20,
) -> None:
    """Write a PNG: Fig. 5 for every direct sensor pair and method (``methods`` maps a name to
    a factory of the configured method); Fig. 4 when ``ga`` is among them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with_ga = "ga" in methods
    fig, axes = plt.subplots(1, 2 if with_ga else 1, figsize=(13 if with_ga else 8, 4.5), squeeze=False)
    ax = axes[0, 0]
    for edge in report.edges:
        for name, make in methods.items():
            res = make().fit(edge.pairs)
            t, f = fitness_per_body(res.matrix, edge.pairs)
            ax.plot(t, f, lw=0.8, label=f"{name} {edge.source}→{edge.target} (mean {f.mean():.5f})")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("fitness per frame  1/(1+MSE m²)")
    ax.set_title("Fitness per frame (cf. paper Fig. 5)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    if with_ga and report.edges:
        edge = report.edges[0]
        ga = methods["ga"]()
        params = ga.params() if hasattr(ga, "params") else GAParams()
        hist = ga_convergence(edge.pairs, params, runs=runs, seed=seed)
        epochs = np.arange(1, hist.shape[1] + 1)
        mean = hist.mean(axis=0)
        lo, hi = np.percentile(hist, [2.5, 97.5], axis=0)
        ax2 = axes[0, 1]
        for h in hist:
            ax2.plot(epochs, h, color="0.8", lw=0.5)
        ax2.fill_between(epochs, lo, hi, alpha=0.3, label="95 % of runs")
        ax2.plot(epochs, mean, lw=1.5, label=f"mean of {runs} runs")
        ax2.set_xlabel("epoch")
        ax2.set_ylabel("best fitness")
        ax2.set_ylim(max(0.0, float(np.percentile(hist[:, min(5, hist.shape[1] - 1)], 5))), 1.0)
        ax2.set_title(f"GA convergence {edge.source}→{edge.target} (cf. paper Fig. 4)")
        ax2.legend(fontsize=8)
        ax2.grid(alpha=0.3)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
