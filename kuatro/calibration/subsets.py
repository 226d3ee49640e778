"""The robust fit of many subsets of the same pairs at once: model selection's held-out folds.

Choosing a model fits every candidate on the whole set and on each fold's training part (nine
fits per model, each with its trimmed refits). One at a time they were most of a calibration's
time (issue 10), mostly numpy's fixed cost per call on a few thousand pairs. Here the subsets are
rows of a mask ``(F, n)`` over one set of pairs: every fit is a few weighted moments, so all rows
fit in one batched product, and the trimming runs in lockstep with each row stopping on its own.

The result of row ``f`` is ``robust.robust_fit(..., ransac=0)`` of the pairs where
``rows[f]`` holds (the same steps, the same stopping rules); only the order of summation differs.
"""

from __future__ import annotations

import numpy as np

from kuatro.calibration.rigid import MODELS


def fit_weighted(
    model: str, source: np.ndarray, target: np.ndarray, weights: np.ndarray, *, max_strain: float = 0.1
) -> np.ndarray:
    """``rigid.fit_model`` for every row of ``weights (F, n)`` (zero: the pair is left out):
    ``(F, 4, 4)``. ``yaw`` is not batched (the selection never tries it)."""
    if model not in MODELS or model == "yaw":
        raise ValueError(f"batched fits know rigid, similarity and affine, not {model!r}")
    w_sum = weights.sum(axis=1)
    if np.any(w_sum <= 0):
        raise ValueError("all weights are zero")
    cs = weights @ source / w_sum[:, None]
    ct = weights @ target / w_sum[:, None]
    # Σ w q pᵀ / W − q̄ p̄ᵀ, as rigid.fit_rigid forms it
    cross = np.matmul((target[None] * weights[..., None]).transpose(0, 2, 1), source) / w_sum[:, None, None]
    cov = cross - ct[:, :, None] * cs[:, None, :]
    out = np.tile(np.eye(4), (len(weights), 1, 1))
    rigid = _rigid(cov, source, weights, w_sum, cs, scale=model == "similarity")
    if model == "affine":
        auto = np.matmul((source[None] * weights[..., None]).transpose(0, 2, 1), source) / w_sum[:, None, None]
        sxx = auto - cs[:, :, None] * cs[:, None, :]  # Σ w (p − p̄)(p − p̄)ᵀ / W
        a = rigid.copy()
        ok = np.linalg.cond(sxx) < 1.0 / np.finfo(float).eps
        if ok.any():
            a[ok] = np.linalg.solve(sxx[ok].transpose(0, 2, 1), cov[ok].transpose(0, 2, 1)).transpose(0, 2, 1)
        ok &= np.linalg.det(a) > 0  # degenerate: the rigid form, as fit_affine falls back
        a[~ok] = rigid[~ok]
        if max_strain is not None and ok.any():
            u, s, vt = np.linalg.svd(a[ok])
            a[ok] = np.matmul(u * np.clip(s, 1.0 - max_strain, 1.0 + max_strain)[:, None, :], vt)
        linear = a
    else:
        linear = rigid
    out[:, :3, :3] = linear
    out[:, :3, 3] = ct - np.matmul(linear, cs[:, :, None])[:, :, 0]
    return out


def _rigid(
    cov: np.ndarray, source: np.ndarray, weights: np.ndarray, w_sum: np.ndarray, cs: np.ndarray, *, scale: bool
) -> np.ndarray:
    """Kabsch (or Umeyama with ``scale``) rotations of the covariances ``cov (F, 3, 3)``."""
    u, s, vt = np.linalg.svd(cov)
    d = np.ones((len(cov), 3))
    sign = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    d[:, 2] = np.where(sign == 0, 1.0, sign)
    r = np.matmul(u * d[:, None, :], vt)
    if not scale:
        return r
    var_s = weights @ np.einsum("ij,ij->i", source, source) / w_sum - np.einsum("fi,fi->f", cs, cs)
    c = np.where(var_s > 0, (s * d).sum(axis=1) / np.where(var_s > 0, var_s, 1.0), 1.0)
    return r * c[:, None, None]


def robust_fit_rows(
    source: np.ndarray,
    target: np.ndarray,
    weight: np.ndarray,
    rows: np.ndarray,
    *,
    model: str = "rigid",
    refits: int = 6,
    k: float = 3.0,
    floor_m: float = 0.06,
    max_strain: float = 0.1,
) -> np.ndarray:
    """``robust_fit(source[row], target[row], weight[row], model=model, ransac=0, ...)`` for
    every row of the boolean ``rows (F, n)``: ``(F, 4, 4)``."""
    rows = np.asarray(rows, dtype=bool)
    valid = rows & (weight > 0)[None]
    n_row = rows.sum(axis=1)
    keep = valid.copy()
    matrices = fit_weighted(model, source, target, weight * keep, max_strain=max_strain)
    active = np.ones(len(rows), dtype=bool)
    count = valid.sum(axis=1)
    lo_i, hi_i = np.maximum(count - 1, 0) // 2, count // 2  # the two middle ranks (np.median)
    for _ in range(refits):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        m = matrices[idx]
        d = residuals_many(m, source, target)
        ranked = np.sort(np.where(valid[idx], d, np.inf), axis=1)
        med = (
            np.take_along_axis(ranked, lo_i[idx, None], 1)[:, 0] + np.take_along_axis(ranked, hi_i[idx, None], 1)[:, 0]
        ) / 2
        threshold = np.maximum(floor_m, k * med)
        new_keep = (d <= threshold[:, None]) & valid[idx]
        too_few = new_keep.sum(axis=1) < np.maximum(12, n_row[idx] // 10)
        same = (new_keep == keep[idx]).all(axis=1)
        go = ~(too_few | same)
        active[idx[~go]] = False
        idx = idx[go]
        if not len(idx):
            break
        keep[idx] = new_keep[go]
        matrices[idx] = fit_weighted(model, source, target, weight * keep[idx], max_strain=max_strain)
    return matrices


def fit_rigid_groups(source: np.ndarray, target: np.ndarray, weight: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``rigid.fit_rigid`` of each run of consecutive pairs (``lengths``: how many pairs each
    run holds, all > 0 with positive weight): ``(G, 4, 4)``. RANSAC's hypotheses, one per
    skeleton pair, in one batch."""
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    w_sum = np.add.reduceat(weight, starts)
    cs = np.add.reduceat(source * weight[:, None], starts) / w_sum[:, None]
    ct = np.add.reduceat(target * weight[:, None], starts) / w_sum[:, None]
    outer = (target * weight[:, None])[:, :, None] * source[:, None, :]  # w q pᵀ
    cov = np.add.reduceat(outer, starts) / w_sum[:, None, None] - ct[:, :, None] * cs[:, None, :]
    r = _rigid(cov, source, weight[None], w_sum, cs, scale=False)
    out = np.tile(np.eye(4), (len(lengths), 1, 1))
    out[:, :3, :3] = r
    out[:, :3, 3] = ct - np.matmul(r, cs[:, :, None])[:, :, 0]
    return out


def transform_many(matrices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Every point ``(n, 3)`` under each of ``matrices (K, 4, 4)``: ``(n, K, 3)``, in one matrix
    product against ``[A_1ᵀ | A_2ᵀ | ...]`` (numpy's batched matmul makes one small product per
    matrix, several times slower at these shapes; so is einsum)."""
    k = len(matrices)
    stacked = matrices[:, :3, :3].transpose(2, 0, 1).reshape(3, 3 * k)
    moved = (points @ stacked).reshape(len(points), k, 3)
    moved += matrices[None, :, :3, 3]
    return moved


def residuals_many(matrices: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``rigid.residuals`` under each of ``matrices (K, 4, 4)``: ``(K, n)``."""
    diff = transform_many(matrices, source)
    diff -= target[:, None, :]
    np.square(diff, out=diff)
    return np.sqrt(sum3(diff)).T


def sum3(a: np.ndarray) -> np.ndarray:
    """``(..., 3)`` → ``(...)``: the sum over the last axis, as ``a @ np.ones(3)`` (the same
    values: one matrix-vector product over rows of three). Flattened to two dimensions first:
    numpy multiplies a stack of ``(K, 3)`` by a vector in its own loop, several times slower
    than the one BLAS call over every row (issue 10)."""
    return (a.reshape(-1, 3) @ np.ones(3)).reshape(a.shape[:-1])
