"""More than two sensors (paper §3.5): the graph of sensor pairs that saw the same person at the
same time. Every sensor reaches the reference through the path of lowest accumulated residual —
all sensors around one area (§3.5.1), a chain along a corridor (§3.5.2), and mixes (§3.5.3) —
and the chain is composed into one matrix per sensor. ``refine_jointly`` then adjusts all the
rigid transforms together over every overlapping pair, so that loops close."""

from __future__ import annotations

import heapq
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from kuatro.calibration.base import CalibrationResult, PointPairs
from kuatro.calibration.rigid import Moments, apply


@dataclass(frozen=True)
class Edge:
    """A direct fit ``p_target = result.matrix · [p_source, 1]`` from paired skeletons."""

    source: str
    target: str
    result: CalibrationResult
    pairs: PointPairs

    @property
    def cost(self) -> float:
        """Errors along a chain add up roughly as variances: the edge costs its MSE, plus a
        small charge per hop so that equal chains prefer fewer links."""
        return self.result.rms_m**2 + 1e-6


def _neighbours(edges: list[Edge]) -> dict[str, list[tuple[str, Edge]]]:
    out: dict[str, list[tuple[str, Edge]]] = {}
    for e in edges:
        out.setdefault(e.source, []).append((e.target, e))
        out.setdefault(e.target, []).append((e.source, e))
    return out


def shortest_paths(reference: str, edges: list[Edge]) -> dict[str, tuple[float, list[str]]]:
    """Dijkstra from ``reference``: for each reachable sensor, ``(cost, path)`` with
    ``path = [reference, ..., sensor]``."""
    nb = _neighbours(edges)
    best: dict[str, tuple[float, list[str]]] = {reference: (0.0, [reference])}
    heap: list[tuple[float, str, list[str]]] = [(0.0, reference, [reference])]
    done: set[str] = set()
    while heap:
        cost, node, path = heapq.heappop(heap)
        if node in done:
            continue
        done.add(node)
        for other, e in sorted(nb.get(node, []), key=lambda x: x[0]):
            c = cost + e.cost
            if other not in best or c < best[other][0] - 1e-15:
                best[other] = (c, path + [other])
                heapq.heappush(heap, (c, other, path + [other]))
    return best


def choose_reference(sensors: list[str], edges: list[Edge]) -> str:
    """The graph's centre: the sensor whose worst chain is cheapest (fewest errors accumulate);
    ties go to the sensor with more direct pairs, then to the first one seen."""

    def key(s: str) -> tuple[int, float, int, int]:
        paths = shortest_paths(s, edges)
        direct = sum(len(e.pairs) for e in edges if s in (e.source, e.target))
        return (-len(paths), max(c for c, _ in paths.values()), -direct, sensors.index(s))

    return min(sensors, key=key)


def edge_matrix(edges: list[Edge], a: str, b: str) -> np.ndarray:
    """``p_b = M · [p_a, 1]`` from the edge between ``a`` and ``b`` (inverted if need be)."""
    for e in edges:
        if (e.source, e.target) == (a, b):
            return e.result.matrix
        if (e.source, e.target) == (b, a):
            return np.linalg.inv(e.result.matrix)
    raise KeyError((a, b))


def compose(path: list[str], edges: list[Edge]) -> np.ndarray:
    """The matrix from ``path[-1]`` into ``path[0]``'s frame through every link of the chain."""
    m = np.eye(4)
    for near, far in zip(path[:-1], path[1:]):
        m = m @ edge_matrix(edges, far, near)
    return m


# ------------------------------------------------------------------ consistency


def edge_quality(e: Edge) -> float:
    """How much an edge is to be trusted: skeleton pairs over the squared median residual."""
    med = float(e.result.extra.get("median_tracked_m", e.result.rms_m)) or 1e-3
    return len(np.unique(e.pairs.body)) / max(med, 1e-3) ** 2


def prune_inconsistent(
    edges: list[Edge], *, factor: float = 1.5, margin_m: float = 0.03
) -> tuple[list[Edge], list[Edge]]:
    """Drop edges that contradict the others: ``(kept, dropped)``.

    With two or more dancers, two sensors that never share a view may still each see *someone*
    at the same time, and a rigid transform can be found that loosely maps one dancer onto the
    other. Such an edge disagrees with the chains of genuine ones. The most trusted edges form a
    spanning forest (Kruskal on ``edge_quality``); every other edge is kept only if the forest's
    chain between its two sensors explains its pairs about as well as the edge itself (median
    within ``max(factor × own, own + margin_m)``).
    """
    order = sorted(edges, key=edge_quality, reverse=True)
    parent: dict[str, str] = {}

    def root(x: str) -> str:
        while parent.get(x, x) != x:
            x = parent[x]
        return x

    tree, rest = [], []
    for e in order:
        ra, rb = root(e.source), root(e.target)
        if ra != rb:
            parent[ra] = rb
            tree.append(e)
        else:
            rest.append(e)
    kept, dropped = list(tree), []
    for e in rest:
        path = shortest_paths(e.target, tree).get(e.source)
        if path is None:
            kept.append(e)
            continue
        chain = compose(path[1], tree)  # source → target through the forest
        d = np.linalg.norm(apply(chain, e.pairs.source) - e.pairs.target, axis=1)
        own = float(e.result.extra.get("median_tracked_m", e.result.rms_m))
        if float(np.median(d)) <= max(factor * own, own + margin_m):
            kept.append(e)
        else:
            dropped.append(e)
    return kept, dropped


# ------------------------------------------------------------------ joint refinement


def refine_jointly(
    matrices: Mapping[str, np.ndarray],
    reference: str,
    edges: list[Edge],
    *,
    k: float = 3.0,
    floor_m: float = 0.06,
    iterations: int = 2,
) -> dict[str, np.ndarray]:
    """Adjust every non-reference sensor's rigid transform over all overlapping pairs at once.

    Each edge (a, b) contributes ``Σ w |Δa·x − Δb·y|²`` where ``x = Ma·p`` and ``y = Mb·q`` are
    its pairs already in the reference frame and ``Δ`` the corrections sought. That sum is a
    rigid error of ``Δbᵀ·Δa`` over (x, y), so it comes from precomputed moments and the whole
    problem is a small smooth minimisation (6 numbers per sensor). Pairs farther apart than
    ``max(floor_m, k × median)`` under the current transforms are left out (outliers, swaps),
    as in the trimmed kabsch fit. Without a loop in the graph there is nothing to reconcile:
    the chained edges are returned unchanged.
    """
    free = [s for s in matrices if s != reference]
    nodes = {s for e in edges for s in (e.source, e.target)}
    if not free or len(edges) < len(nodes):  # a tree (or forest): no loop to close
        return dict(matrices)
    current = {s: np.asarray(m, dtype=np.float64) for s, m in matrices.items()}
    index = {s: i for i, s in enumerate(free)}
    for _ in range(iterations):
        terms = []
        for e in edges:
            if e.source not in current or e.target not in current:
                continue
            x = apply(current[e.source], e.pairs.source)
            y = apply(current[e.target], e.pairs.target)
            d = np.linalg.norm(x - y, axis=1)
            keep = (d <= max(floor_m, k * float(np.median(d)))) & (e.pairs.weight > 0)
            if keep.sum() < 12:
                continue
            origin = y[keep].mean(axis=0)  # the corrections act about the data, for conditioning
            terms.append(
                (
                    index.get(e.source),
                    index.get(e.target),
                    Moments.of(x[keep] - origin, y[keep] - origin, e.pairs.weight[keep]),
                    origin,
                )
            )
        if not terms:
            break
        total_w = sum(t[2].w for t in terms)

        # This round's terms bound as defaults: minimize() below calls it within the round.
        def objective(theta: np.ndarray, terms: list = terms, total_w: float = total_w) -> float:
            params = theta.reshape(-1, 6)
            rots = Rotation.from_rotvec(params[:, :3]).as_matrix()
            total = 0.0
            for ia, ib, mom, origin in terms:
                ra, ta = (rots[ia], params[ia, 3:]) if ia is not None else (np.eye(3), np.zeros(3))
                rb, tb = (rots[ib], params[ib, 3:]) if ib is not None else (np.eye(3), np.zeros(3))
                # Δ acts about the world origin; shift it to the term's origin: Δ(x + o) − o.
                ta_o = ta + ra @ origin - origin
                tb_o = tb + rb @ origin - origin
                r = rb.T @ ra
                t = rb.T @ (ta_o - tb_o)
                total += float(mom.sse(r, t))
            return total / total_w

        res = minimize(objective, np.zeros(6 * len(free)), method="BFGS", options={"gtol": 1e-12, "maxiter": 500})
        params = res.x.reshape(-1, 6)
        rots = Rotation.from_rotvec(params[:, :3]).as_matrix()
        for s, i in index.items():
            delta = np.eye(4)
            delta[:3, :3] = rots[i]
            delta[:3, 3] = params[i, 3:]
            current[s] = delta @ current[s]
    return current
