"""Closed-form transforms between corresponding point sets, and the moments that make the error
of a rigid transform cheap to evaluate.

Every fit maps ``source`` onto ``target``: ``target ≈ A · source + b``, returned as a 4×4
matrix. Weights are joint confidences (≥ 0). Models:

- ``rigid``: Kabsch / Umeyama without scale, with the reflection guard (det R = +1).
- ``similarity``: Umeyama with one isotropic scale.
- ``yaw``: the constrained 4-DoF form for level sensors: a rotation about +y plus translation.
- ``affine``: weighted least squares for a full 3×3 ``A``; optionally constrained so that its
  singular values stay within ``1 ± max_strain`` (two cameras' body tracking differs by a few
  per cent, anisotropically, but an unconstrained affine extrapolates badly across the floor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MODELS = ("rigid", "similarity", "yaw", "affine")


def to_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[[A, b], [0, 0, 0, 1]]``."""
    m = np.eye(4)
    m[:3, :3] = a
    m[:3, 3] = b
    return m


def apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``matrix · [p, 1]`` for points ``(..., 3)``."""
    # A contiguous Aᵀ and an in-place add: numpy's matmul is ~2× slower against a transposed
    # view, and the extra temporary of a second array costs as much again (issue 10).
    out = points @ np.ascontiguousarray(matrix[:3, :3].T)
    out += matrix[:3, 3]
    return out


def _weighted_centres(
    source: np.ndarray, target: np.ndarray, weight: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    w_sum = float(weight.sum())
    if w_sum <= 0:
        raise ValueError("all weights are zero")
    return weight @ source / w_sum, weight @ target / w_sum, w_sum


def fit_rigid(
    source: np.ndarray, target: np.ndarray, weight: np.ndarray | None = None, *, scale: bool = False
) -> np.ndarray:
    """Weighted Kabsch (``scale=False``) or Umeyama similarity (``scale=True``) fit.

    The reflection guard flips the axis of the smallest singular value when the best orthogonal
    matrix would be a reflection, so the result is always a proper rotation (times scale).
    """
    w = np.ones(len(source)) if weight is None else np.asarray(weight, dtype=np.float64)
    cs, ct, w_sum = _weighted_centres(source, target, w)
    # By moments, Σ w (q − q̄)(p − p̄)ᵀ / W = Σ w q pᵀ / W − q̄ p̄ᵀ: one product over the points
    cov = (target.T * w) @ source / w_sum - np.outer(ct, cs)
    u, s, vt = np.linalg.svd(cov)
    d = np.ones(3)
    d[2] = np.sign(np.linalg.det(u) * np.linalg.det(vt)) or 1.0
    r = (u * d) @ vt
    c = 1.0
    if scale:
        var_s = float(w @ np.einsum("ij,ij->i", source, source)) / w_sum - float(cs @ cs)
        c = float((s * d).sum() / var_s) if var_s > 0 else 1.0
    return to_matrix(c * r, ct - c * r @ cs)


def fit_yaw(source: np.ndarray, target: np.ndarray, weight: np.ndarray | None = None) -> np.ndarray:
    """The 4-DoF fit for level sensors: rotation about +y by φ plus a translation.

    With centred points, the weighted error is minimised by ``φ = atan2(Σ w (z·x' − x·z'),
    Σ w (x·x' + z·z'))`` (rotating (x, z) into (x', z')); the vertical offset is the mean one.
    """
    w = np.ones(len(source)) if weight is None else np.asarray(weight, dtype=np.float64)
    cs, ct, _ = _weighted_centres(source, target, w)
    ps, pt = source - cs, target - ct
    # R_y(φ) maps (x, z) to (x cosφ + z sinφ, −x sinφ + z cosφ).
    num = float(w @ (ps[:, 2] * pt[:, 0] - ps[:, 0] * pt[:, 2]))
    den = float(w @ (ps[:, 0] * pt[:, 0] + ps[:, 2] * pt[:, 2]))
    r = rotation_y(np.arctan2(num, den))
    return to_matrix(r, ct - r @ cs)


def rotation_y(phi: float | np.ndarray) -> np.ndarray:
    """Rotation(s) about +y by ``phi`` radians: ``(3, 3)`` or ``(n, 3, 3)``."""
    phi = np.asarray(phi, dtype=np.float64)
    c, s = np.cos(phi), np.sin(phi)
    r = np.zeros(phi.shape + (3, 3))
    r[..., 0, 0] = c
    r[..., 0, 2] = s
    r[..., 1, 1] = 1.0
    r[..., 2, 0] = -s
    r[..., 2, 2] = c
    return r


def fit_affine(
    source: np.ndarray, target: np.ndarray, weight: np.ndarray | None = None, *, max_strain: float | None = None
) -> np.ndarray:
    """Weighted least-squares affine fit; with ``max_strain`` the linear part's singular values
    are clipped to ``[1 − max_strain, 1 + max_strain]`` and the translation refitted."""
    w = np.ones(len(source)) if weight is None else np.asarray(weight, dtype=np.float64)
    cs, ct, _ = _weighted_centres(source, target, w)
    ps, pt = source - cs, target - ct
    sxx = (ps * w[:, None]).T @ ps
    syx = (pt * w[:, None]).T @ ps
    try:
        a = np.linalg.solve(sxx.T, syx.T).T  # A = Syx · Sxx⁻¹
    except np.linalg.LinAlgError:
        return fit_rigid(source, target, w)
    if np.linalg.det(a) <= 0:  # a degenerate set of points: fall back to the rigid form
        return fit_rigid(source, target, w)
    if max_strain is not None:
        u, s, vt = np.linalg.svd(a)
        a = (u * np.clip(s, 1.0 - max_strain, 1.0 + max_strain)) @ vt
    return to_matrix(a, ct - a @ cs)


def fit_model(
    model: str, source: np.ndarray, target: np.ndarray, weight: np.ndarray | None = None, *, max_strain: float = 0.1
) -> np.ndarray:
    """Dispatch on ``model`` (one of ``MODELS``)."""
    if model == "rigid":
        return fit_rigid(source, target, weight)
    if model == "similarity":
        return fit_rigid(source, target, weight, scale=True)
    if model == "yaw":
        return fit_yaw(source, target, weight)
    if model == "affine":
        return fit_affine(source, target, weight, max_strain=max_strain)
    raise ValueError(f"unknown model {model!r} (known: {', '.join(MODELS)})")


def residuals(matrix: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Distance ``|M·p − q|`` per pair, metres."""
    d = apply(matrix, source)
    d -= target
    np.square(d, out=d)
    return np.sqrt(d @ np.ones(3))  # (not norm(axis=1) nor einsum: numpy is slow over 3 values)


def weighted_rms(distances: np.ndarray, weight: np.ndarray | None = None) -> float:
    if len(distances) == 0:
        return float("nan")
    if weight is None:
        return float(np.sqrt(np.mean(distances**2)))
    return float(np.sqrt(weight @ distances**2 / weight.sum()))


def fitness_of_mse(mse_m2: float | np.ndarray) -> float | np.ndarray:
    """The fitness every method reports: ``1 / (1 + MSE in m²)`` (higher is better)."""
    return 1.0 / (1.0 + mse_m2)


# ------------------------------------------------------------------ rotation helpers


def rotation_angle_deg(r: np.ndarray) -> float:
    """The angle of a rotation matrix, degrees."""
    c = (np.trace(r) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def nearest_rotation(a: np.ndarray) -> np.ndarray:
    """The proper rotation closest to ``a`` (polar decomposition)."""
    u, _, vt = np.linalg.svd(a)
    d = np.ones(3)
    d[2] = np.sign(np.linalg.det(u @ vt)) or 1.0
    return (u * d) @ vt


def transform_error(estimate: np.ndarray, truth: np.ndarray, *, at: np.ndarray | None = None) -> tuple[float, float]:
    """``(rotation error °, translation error m)`` of one 4×4 against another. The translation
    error is measured at the point ``at`` of the source space (the origin by default), which is
    what matters for a sensor: where its view of the stage lands."""
    delta = estimate[:3, :3] @ np.linalg.inv(truth[:3, :3])
    p = np.zeros(3) if at is None else np.asarray(at, dtype=np.float64)
    return rotation_angle_deg(nearest_rotation(delta)), float(np.linalg.norm(apply(estimate, p) - apply(truth, p)))


def euler_xyz(angles: np.ndarray) -> np.ndarray:
    """Rotations ``Rz(γ)·Ry(β)·Rx(α)`` for angles ``(n, 3)`` = (α, β, γ): ``(n, 3, 3)``."""
    a, b, g = angles[..., 0], angles[..., 1], angles[..., 2]
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    r = np.empty(angles.shape[:-1] + (3, 3))
    r[..., 0, 0] = cg * cb
    r[..., 0, 1] = cg * sb * sa - sg * ca
    r[..., 0, 2] = cg * sb * ca + sg * sa
    r[..., 1, 0] = sg * cb
    r[..., 1, 1] = sg * sb * sa + cg * ca
    r[..., 1, 2] = sg * sb * ca - cg * sa
    r[..., 2, 0] = -sb
    r[..., 2, 1] = cb * sa
    r[..., 2, 2] = cb * ca
    return r


# ------------------------------------------------------------------ moments (fast rigid error)


@dataclass(frozen=True)
class Moments:
    """The sums that determine the weighted squared error of any rigid transform.

    For ``R, t``: ``Σ w |R p + t − q|² = Spp + Sqq + W |t|² + 2 tᵀ R mp − 2 tᵀ mq − 2 tr(R M)``
    with ``W = Σ w``, ``mp = Σ w p``, ``mq = Σ w q``, ``M = Σ w p qᵀ``, ``Spp = Σ w |p|²``,
    ``Sqq = Σ w |q|²`` (expand the square; ``qᵀ R p = tr(R p qᵀ)``). Evaluating it is O(1) in
    the number of pairs, so a GA can score a whole population in a few matrix products.
    """

    w: float
    mp: np.ndarray
    mq: np.ndarray
    m: np.ndarray
    spp: float
    sqq: float

    @classmethod
    def of(cls, source: np.ndarray, target: np.ndarray, weight: np.ndarray | None = None) -> Moments:
        w = np.ones(len(source)) if weight is None else np.asarray(weight, dtype=np.float64)
        # Coordinates are metres and residuals centimetres: the expansion loses ~4 of 16 digits.
        return cls(
            w=float(w.sum()),
            mp=w @ source,
            mq=w @ target,
            m=(source * w[:, None]).T @ target,
            spp=float(w @ (source * source).sum(axis=1)),
            sqq=float(w @ (target * target).sum(axis=1)),
        )

    def sse(self, r: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Weighted sum of squared residuals for rotations ``r (..., 3, 3)`` and translations
        ``t (..., 3)``."""
        rm = np.einsum("...ij,j->...i", r, self.mp)
        tr = np.einsum("...ij,ji->...", r, self.m)
        return (
            self.spp
            + self.sqq
            + self.w * np.einsum("...i,...i->...", t, t)
            + 2.0 * np.einsum("...i,...i->...", t, rm)
            - 2.0 * (t @ self.mq)
            - 2.0 * tr
        )

    def mse(self, r: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Weighted mean squared error, m² (never below 0: rounding can make the sum dip)."""
        return np.maximum(self.sse(r, t), 0.0) / self.w
