"""Vector base amplitude panning (Pulkki, "Virtual Sound Source Positioning Using Vector Base
Amplitude Panning", JAES 45(6), 1997).

Directions are taken from the listener (by default the centroid of the speakers). For speakers
in one plane (a ring) the panning is pair-wise in that plane (§2 of the paper: the tangent law
for a symmetric pair); otherwise by triplets, the triangles of the convex hull of the speakers'
directions (§3). For a direction ``p`` and a base ``L`` whose rows are the speakers' unit vectors,
``g = p L⁻¹`` (eq. 6/11); the base chosen is the one whose smallest gain is largest (§3.2: the
active base has no negative gain), and the gains are scaled to constant power, Σ g² = 1 (eq. 9).
"""

from __future__ import annotations

import numpy as np

from kuatro.errors import ConfigError

_EPS = 1e-9


class VBAP:
    """Panning over ``speakers (N, 3)`` heard from ``listener (3,)``; ``gains`` is vectorised
    over sources. ``dimensions`` is 2 for a ring (pairs) and 3 for a dome (triplets).

    :raises ConfigError: the speakers admit no base from this listener (e.g. two speakers with
        the listener on the line between them).
    """

    def __init__(self, speakers: np.ndarray, listener: np.ndarray | None = None) -> None:
        self.speakers = np.asarray(speakers, dtype=np.float64)
        self.listener = self.speakers.mean(axis=0) if listener is None else np.asarray(listener, dtype=np.float64)
        n = len(self.speakers)
        centred = self.speakers - self.speakers.mean(axis=0)
        _, sv, vt = np.linalg.svd(centred, full_matrices=True)
        planar = n < 4 or sv[2] <= 1e-6 * max(sv[0], 1e-12)
        if planar:
            self.dimensions = 2
            if sv[1] <= 1e-6 * max(sv[0], 1e-12):
                # Speakers on one line (a stereo pair): the plane holds the line and the listener.
                points = np.vstack([self.speakers, self.listener])
                _, _, vt = np.linalg.svd(points - points.mean(axis=0), full_matrices=True)
            # The plane of the ring; directions are projected into it (elevation ignored).
            self._basis = vt[:2]  # (2, 3)
            vectors = self._unit((self.speakers - self.listener) @ self._basis.T)
            angles = np.arctan2(vectors[:, 1], vectors[:, 0])
            order = np.argsort(angles)
            # Neighbours round the ring; with two speakers both ways round are candidates.
            self.bases = np.stack([order, np.roll(order, -1)], axis=1)
        else:
            from scipy.spatial import ConvexHull  # only 3-D layouts need it

            self.dimensions = 3
            self._basis = np.eye(3)
            vectors = self._unit(self.speakers - self.listener)
            try:
                self.bases = ConvexHull(vectors).simplices
            except Exception as e:  # qhull: degenerate input
                raise ConfigError(
                    f"law=vbap: the speakers' directions from the listener have no convex hull: {e}"
                ) from e
        self._vectors = vectors
        # L[b] has the unit vectors of base b's speakers as rows; keep the invertible ones.
        matrices = vectors[self.bases]  # (B, D, D)
        det = np.linalg.det(matrices)
        if self.dimensions == 2:
            # A pair spanning 180° or more covers nothing (and is singular at exactly 180°).
            span_ok = np.einsum("bi,bi->b", matrices[:, 0], matrices[:, 1]) > -1 + 1e-6
            keep = (np.abs(det) > 1e-6) & span_ok & (det > 0)
        else:
            keep = np.abs(det) > 1e-6
        if not keep.any():
            raise ConfigError(
                "law=vbap: no pair or triplet of speakers surrounds any direction from the listener "
                f"at {[round(float(c), 3) for c in self.listener]}; give listener=X:Y:Z off the line of the speakers"
            )
        self.bases = self.bases[keep]
        self._inverse = np.linalg.inv(matrices[keep])  # (B, D, D)

    @staticmethod
    def _unit(v: np.ndarray) -> np.ndarray:
        norm = np.linalg.norm(v, axis=-1, keepdims=True)
        return v / np.where(norm > _EPS, norm, 1.0)

    def gains(self, sources: np.ndarray) -> np.ndarray:
        """Gains ``(S, N)`` for source positions ``(S, 3)`` (or ``(N,)`` for one ``(3,)``);
        Σ g² = 1 per source. A source at the listener plays equally from every speaker."""
        src = np.asarray(sources, dtype=np.float64)
        one = src.ndim == 1
        src = np.atleast_2d(src)
        p = (src - self.listener) @ self._basis.T  # (S, D)
        norm = np.linalg.norm(p, axis=1)
        p = p / np.where(norm > _EPS, norm, 1.0)[:, None]
        g_all = np.einsum("sd,bde->sbe", p, self._inverse)  # g = p L⁻¹ for every base: (S, B, D)
        best = g_all.min(axis=2).argmax(axis=1)  # the base with no (or the least) negative gain
        g = np.clip(g_all[np.arange(len(src)), best], 0.0, None)
        out = np.zeros((len(src), len(self.speakers)))
        np.put_along_axis(out, self.bases[best], g, axis=1)
        silent = (out <= _EPS).all(axis=1)
        if silent.any():
            # Outside every base (behind a stereo pair): the nearest speaker alone.
            nearest = (p[silent] @ self._vectors.T).argmax(axis=1)
            out[silent] = 0.0
            out[np.flatnonzero(silent), nearest] = 1.0
        power = np.sqrt((out * out).sum(axis=1, keepdims=True))
        out = out / np.where(power > _EPS, power, 1.0)
        centre = norm <= _EPS
        if centre.any():
            out[centre] = 1.0 / np.sqrt(len(self.speakers))
        return out[0] if one else out
