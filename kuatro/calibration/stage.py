"""The stage frame: floor-aligned coordinates (y = height above the floor, origin on the floor
under the middle of the space), so that pieces can say "hand above 1.8 m".

The floor comes from the feet over the take: the up direction is first taken from the bodies
(head above feet), then the feet that touch the floor (the lowest ones along up) are fitted with
a plane when they spread widely enough to define its tilt.
"""

from __future__ import annotations

import numpy as np

from kuatro.skeleton import JOINT_INDEX

FEET = np.array([JOINT_INDEX["FootLeft"], JOINT_INDEX["FootRight"]])
HEAD = JOINT_INDEX["Head"]
BASE = JOINT_INDEX["SpineBase"]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def estimate_stage(
    positions: np.ndarray, confidence: np.ndarray, *, contact_fraction: float = 0.4, min_spread_m: float = 0.6
) -> np.ndarray:
    """The stage matrix ``S`` (``p_stage = S · [p_ref, 1]``) from skeletons ``(n, 25, 3)`` in the
    reference frame with confidences ``(n, 25)``. Raises ``ValueError`` without enough feet."""
    ok = confidence > 0
    feet_ok = ok[:, FEET]
    if feet_ok.sum() < 20:
        raise ValueError("too few tracked feet to find the floor")
    feet_mid = np.where(feet_ok.all(axis=1)[:, None], positions[:, FEET].mean(axis=1), np.nan)
    have = ok[:, HEAD] & feet_ok.all(axis=1)
    if have.sum() < 5:
        raise ValueError("too few skeletons with head and both feet to find which way is up")
    up = _unit(np.median(positions[have, HEAD] - feet_mid[have], axis=0))
    feet = positions[:, FEET][feet_ok]
    for _ in range(3):
        h = feet @ up
        contact = feet[h <= np.quantile(h, contact_fraction)]
        centred = contact - contact.mean(axis=0)
        _, s, vt = np.linalg.svd(centred, full_matrices=False)
        # The plane's tilt is only known when the contacts spread in two directions.
        if len(contact) >= 20 and s[1] / np.sqrt(len(contact)) > min_spread_m / 4:
            normal = vt[2] if vt[2] @ up > 0 else -vt[2]
            if normal @ up > np.cos(np.radians(30)):
                up = normal
                continue
        break
    floor_h = float(np.median(contact @ up))
    # Axes: y up; x the reference's x laid on the floor; z completes a right-handed triad.
    x = np.array([1.0, 0.0, 0.0]) - up[0] * up
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 0.0, 1.0]) - up[2] * up
    x = _unit(x)
    z = np.cross(x, up)
    r = np.stack([x, up, z])
    base = positions[ok[:, BASE], BASE]
    where = base if len(base) else feet
    lo, hi = np.quantile(where, 0.05, axis=0), np.quantile(where, 0.95, axis=0)
    middle = (lo + hi) / 2.0
    origin = middle - (middle @ up - floor_h) * up
    s_mat = np.eye(4)
    s_mat[:3, :3] = r
    s_mat[:3, 3] = -r @ origin
    return s_mat
