"""The paper's regression (K-Multiscope, MOCO 2019, §3.2), reproduced as published.

For each pair of near-simultaneous skeletons, ``V`` and ``V′`` hold the joint coordinates
relative to each skeleton's centre of gravity (joints paired by name). Then

    Â = (V′·Vᵀ)·(V·Vᵀ)⁻¹,   b̂ = c′ − Â·c,   ε = (1/n) Σ |Â·v + b̂ − v′|²

per skeleton pair; the estimates are averaged with weights 1/ε and rescaled so that det A = 1.
Joint pairs whose distances from their centre of gravity differ by more than 10 cm between the
two views are eliminated as outliers (a rigid or nearly rigid map preserves those distances).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kuatro.calibration.base import PointPairs, unique_ints
from kuatro.calibration.rigid import to_matrix
from kuatro.skeleton import N_JOINTS


@dataclass(frozen=True)
class RegressionFit:
    matrix: np.ndarray
    skeletons: int  # skeleton pairs that gave an estimate
    joints_used: int  # joint pairs left after the outlier rule


def per_body_arrays(pairs: PointPairs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scatter pairs into ``(bodies, 25, 3)`` source and target arrays and a ``(bodies, 25)``
    mask of present joints."""
    bodies, inv = unique_ints(pairs.body, return_inverse=True)
    v = np.zeros((len(bodies), N_JOINTS, 3))
    vp = np.zeros((len(bodies), N_JOINTS, 3))
    mask = np.zeros((len(bodies), N_JOINTS), dtype=bool)
    v[inv, pairs.joint] = pairs.source
    vp[inv, pairs.joint] = pairs.target
    mask[inv, pairs.joint] = pairs.weight > 0
    return v, vp, mask


def _centres(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    n = np.maximum(mask.sum(axis=1), 1)[:, None]
    return (x * mask[..., None]).sum(axis=1) / n


@dataclass(frozen=True)
class PerBody:
    """The regression's estimate of each skeleton pair (``bodies`` their ``PointPairs.body``
    ids, sorted): ``a (B, 3, 3)``, centres ``c``, ``cp (B, 3)``, averaging weight ``1/ε``
    (0 where the pair gives no estimate) and the joints each used. The estimate of any set of
    whole skeleton pairs is their weighted average (``combine``)."""

    bodies: np.ndarray
    a: np.ndarray
    c: np.ndarray
    cp: np.ndarray
    weight: np.ndarray
    joints: np.ndarray


def per_body(pairs: PointPairs, *, outlier_m: float = 0.10, min_joints: int = 6) -> PerBody:
    """Each skeleton pair's estimate, vectorised over them (no loop over skeletons or joints)."""
    bodies = unique_ints(pairs.body)
    v, vp, mask = per_body_arrays(pairs)
    # The outlier rule (§3.2): compare each joint's distance from its skeleton's centre.
    c, cp = _centres(v, mask), _centres(vp, mask)
    r = np.linalg.norm(v - c[:, None], axis=2)
    rp = np.linalg.norm(vp - cp[:, None], axis=2)
    mask = mask & (np.abs(r - rp) <= outlier_m)
    c, cp = _centres(v, mask), _centres(vp, mask)
    m = mask[..., None]
    x = (v - c[:, None]) * m  # rows of Vᵀ, zero where absent
    y = (vp - cp[:, None]) * m
    vvt = np.einsum("bji,bjk->bik", x, x)  # V·Vᵀ (3×3 per skeleton)
    vpvt = np.einsum("bji,bjk->bik", y, x)  # V′·Vᵀ
    n = mask.sum(axis=1)
    ok = n >= min_joints
    ok &= np.linalg.cond(np.where(ok[:, None, None], vvt, np.eye(3))) < 1e6
    a = np.zeros_like(vvt)
    if ok.any():
        a[ok] = np.linalg.solve(vvt[ok].transpose(0, 2, 1), vpvt[ok].transpose(0, 2, 1)).transpose(0, 2, 1)
    b = cp - np.einsum("bij,bj->bi", a, c)
    pred = np.einsum("bij,bkj->bki", a, v) + b[:, None]
    err = ((pred - vp) ** 2).sum(axis=2)
    eps = (err * mask).sum(axis=1) / np.maximum(n, 1)
    ok &= np.isfinite(eps) & (np.linalg.det(a) > 0)
    weight = np.where(ok, 1.0 / np.maximum(eps, 1e-12), 0.0)
    return PerBody(bodies=bodies, a=a, c=c, cp=cp, weight=weight, joints=np.where(ok, n, 0))


def combine(est: PerBody, select: np.ndarray | None = None) -> RegressionFit:
    """The paper's average over the skeleton pairs ``select`` (a boolean over ``est.bodies``;
    all of them by default)."""
    weight = est.weight if select is None else np.where(select, est.weight, 0.0)
    if not (weight > 0).any():
        raise ValueError("no skeleton pair has enough well-spread joints for the regression")
    a_mean = np.einsum("b,bij->ij", weight, est.a) / weight.sum()
    # Rescale so that det A = 1 (the paper), then give b the same 1/ε average of c′ − A·c so it
    # agrees with the rescaled A.
    a_mean /= np.cbrt(np.linalg.det(a_mean))
    b_mean = weight @ (est.cp - est.c @ a_mean.T) / weight.sum()
    used = weight > 0
    return RegressionFit(
        matrix=to_matrix(a_mean, b_mean), skeletons=int(used.sum()), joints_used=int(est.joints[used].sum())
    )


def fit_regression(pairs: PointPairs, *, outlier_m: float = 0.10, min_joints: int = 6) -> RegressionFit:
    """The paper's estimate: every skeleton pair's (``per_body``), averaged (``combine``)."""
    return combine(per_body(pairs, outlier_m=outlier_m, min_joints=min_joints))
