"""The paper's genetic algorithm (K-Multiscope, MOCO 2019, §3.3).

Genotype: the rotation angle φ plus the translation. The paper's 2-D form (``mode="2d"``, sensors
on one plane) evolves ``(φ, tx, tz)``: yaw about +y and the floor translation; the height offset
does not depend on φ (a rotation about y keeps y), so it is the closed-form mean. The 3-D form
(``mode="3d"``) evolves three rotations and three translations. Mutation adds a small random
displacement to each gene within limits (the limit shrinks over the epochs, from coarse search
to fine tuning); crossover swaps the rotation genes (φ) between two parents; fitness is
``1 / (1 + MSE)`` between the reference data and the transformed data (higher is better).

Speed: the fitness of a rigid transform over all the joint pairs is a function of a few
precomputed sums (``rigid.Moments``), so one epoch scores the whole population in a handful of
matrix products instead of transforming every point for every individual.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kuatro.calibration.rigid import Moments, euler_xyz, fitness_of_mse, rotation_y, to_matrix

Score = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``score(rotations (P, 3, 3), translations (P, 3)) -> fitness (P,)``."""


@dataclass(frozen=True)
class GAParams:
    population: int = 200
    epochs: int = 250
    mode: str = "3d"
    crossover: float = 0.7  # probability that two parents swap φ
    tournament: int = 3
    elite: int = 2
    angle_step_deg: tuple[float, float] = (30.0, 0.02)  # mutation limit, first and last epoch
    translation_step_m: tuple[float, float] = (0.3, 0.0003)


@dataclass(frozen=True)
class GAOutcome:
    matrix: np.ndarray
    fitness: float
    history: np.ndarray  # best fitness per epoch
    genes: np.ndarray


class Genome:
    """How a mode's genes decode into rigid transforms."""

    def __init__(self, mode: str, moments: Moments, bound_m: float) -> None:
        if mode not in ("2d", "3d"):
            raise ValueError(f"mode must be '2d' or '3d', got {mode!r}")
        self.mode = mode
        self.bound_m = bound_m
        # 2-D: the height offset that is best for every φ (see the module docstring).
        self.ty = float((moments.mq[1] - moments.mp[1]) / moments.w)
        self.n_angles = 1 if mode == "2d" else 3
        self.n_genes = 3 if mode == "2d" else 6

    def decode(self, genes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.mode == "2d":
            r = rotation_y(genes[:, 0])
            t = np.stack([genes[:, 1], np.full(len(genes), self.ty), genes[:, 2]], axis=1)
        else:
            r = euler_xyz(genes[:, :3])
            t = genes[:, 3:6]
        return r, t

    def random(self, n: int, rng: np.random.Generator) -> np.ndarray:
        g = np.empty((n, self.n_genes))
        g[:, : self.n_angles] = rng.uniform(-np.pi, np.pi, (n, self.n_angles))
        if self.mode == "3d":  # the middle Euler angle spans half a turn
            g[:, 1] = rng.uniform(-np.pi / 2, np.pi / 2, n)
        g[:, self.n_angles :] = rng.uniform(-self.bound_m, self.bound_m, (n, self.n_genes - self.n_angles))
        return g

    def matrix(self, genes: np.ndarray) -> np.ndarray:
        r, t = self.decode(genes[None])
        return to_matrix(r[0], t[0])


def fast_score(moments: Moments) -> Score:
    """Fitness from the precomputed sums: O(population) per epoch, whatever the pairs."""

    def score(r: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.asarray(fitness_of_mse(moments.mse(r, t)))

    return score


def evolve(genome: Genome, score: Score, params: GAParams, rng: np.random.Generator) -> GAOutcome:
    """Run the GA; ``history[e]`` is the best fitness after epoch ``e``."""
    p, na = params.population, genome.n_angles
    genes = genome.random(p, rng)
    history = np.empty(params.epochs)
    steps0 = np.r_[
        np.full(na, np.radians(params.angle_step_deg[0])), np.full(genome.n_genes - na, params.translation_step_m[0])
    ]
    steps1 = np.r_[
        np.full(na, np.radians(params.angle_step_deg[1])), np.full(genome.n_genes - na, params.translation_step_m[1])
    ]
    fit = score(*genome.decode(genes))
    for epoch in range(params.epochs):
        frac = epoch / max(params.epochs - 1, 1)
        step = steps0 * (steps1 / steps0) ** frac
        order = np.argsort(-fit)
        elite = genes[order[: params.elite]]
        # Tournament selection: each parent is the fittest of a few drawn at random.
        n_children = p - params.elite
        draws = rng.integers(0, p, (2 * n_children, params.tournament))
        winners = draws[np.arange(len(draws)), np.argmax(fit[draws], axis=1)]
        mothers, fathers = genes[winners[:n_children]].copy(), genes[winners[n_children:]]
        # Crossover swaps φ (the rotation genes) between the two parents.
        swap = rng.random(n_children) < params.crossover
        mothers[swap, :na] = fathers[swap, :na]
        # Mutation: a small random displacement of every gene, within the current limit.
        children = mothers + rng.uniform(-1.0, 1.0, mothers.shape) * step
        children[:, :na] = (children[:, :na] + np.pi) % (2 * np.pi) - np.pi
        children[:, na:] = np.clip(children[:, na:], -genome.bound_m, genome.bound_m)
        genes = np.concatenate([elite, children])
        fit = score(*genome.decode(genes))
        history[epoch] = fit.max()
    best = int(np.argmax(fit))
    return GAOutcome(matrix=genome.matrix(genes[best]), fitness=float(fit[best]), history=history, genes=genes[best])


def run_ga(
    source: np.ndarray,
    target: np.ndarray,
    weight: np.ndarray,
    params: GAParams,
    *,
    seed: int = 0,
    score: Callable[[np.ndarray, np.ndarray, np.ndarray], Score] | None = None,
) -> GAOutcome:
    """Fit a rigid transform by the GA. By default the fitness comes from the moments;
    ``score(source, target, weight)`` builds another one from the (centred) points: the
    benchmark passes ``naive_score`` to measure what the moments save."""
    # Genes are expressed about the clouds' weighted centres: p' = R (p − cs) + ct + u. It is the
    # same family of transforms, but rotating about the data rather than the sensor decouples the
    # rotation genes from the translation genes, which a GA (mutating each gene independently)
    # needs to converge.
    cs = weight @ source / weight.sum()
    ct = weight @ target / weight.sum()
    src, dst = source - cs, target - ct
    moments = Moments.of(src, dst, weight)
    # |u| cannot usefully exceed the clouds' own size (plus a margin).
    bound = float(max(np.linalg.norm(src, axis=1).max(), np.linalg.norm(dst, axis=1).max())) + 1.0
    genome = Genome(params.mode, moments, bound)
    rng = np.random.default_rng(seed)
    make = fast_score if score is None else score
    out = evolve(genome, make(moments) if score is None else make(src, dst, weight), params, rng)
    m = out.matrix.copy()
    m[:3, 3] = ct + m[:3, 3] - m[:3, :3] @ cs
    return GAOutcome(matrix=m, fitness=out.fitness, history=out.history, genes=out.genes)


def naive_score(source: np.ndarray, target: np.ndarray, weight: np.ndarray) -> Score:
    """The fitness computed by transforming every point for every individual (the baseline the
    benchmark compares against; same values as ``fast_score``). Individuals are scored a few at
    a time as one array operation, so the baseline is honest numpy, not a Python loop."""
    w_sum = float(weight.sum())
    chunk = max(1, 2_000_000 // max(len(source), 1))

    def score(r: np.ndarray, t: np.ndarray) -> np.ndarray:
        out = np.empty(len(r))
        for lo in range(0, len(r), chunk):
            moved = np.einsum("pij,nj->pni", r[lo : lo + chunk], source) + t[lo : lo + chunk, None, :]
            d = moved - target
            out[lo : lo + chunk] = np.einsum("pni,pni->pn", d, d) @ weight / w_sum
        return np.asarray(fitness_of_mse(out))

    return score
