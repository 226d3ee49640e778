"""One instant: every track's view brought to the step's time before it is fused (issue 19).

Each sensor's newest frame is up to a frame period old when a step fuses it (and 20 ms more on
the way), and the sensors' frames are not taken at the same instants: fused as they are, a
moving dancer's joints are a mix of positions 20–55 ms old (noise-free, 4 sensors × 3 dancers
dancing in place, 4 seeds: 16.7 mm p95 error, 20 ms lag; walking the area: 21.9 mm). Here each
joint of each track has a constant-velocity Kalman filter (state: position and velocity, the
three axes sharing one covariance) that takes in the track's frames; a step takes each view
forward from its frame's capture time to the step's, ``a = min(now − t_capture, ahead_periods ·
interval)``:

    view(now) = x + v · a  (+ ½ · Δv/Δt · a² · r₀ / (r₀ + r) for a clean joint)
    weight    = 1 / (P_xx + 2a · P_xv + a² · P_vv + q · a³ / 3)   (its predicted variance)

The naive estimate, the difference of the last two frames, removes the lag but adds √2 · 30 ×
the frame noise to the velocity: more noise than lag (fused median with the usual faults 16.2 →
27.0 mm). A filter with a fixed noise either smooths a noise-free scene into lag or follows the
noise; so each joint's filter estimates its noise ``r`` from its own innovations (the part of
their square its prediction does not explain, followed at the rate ``adapt``, at least
``min_noise_m``). A joint starts from ``noise_m`` (2 cm), over its usual noise, which counts as
``settle`` frames in the mean of its first innovations (then ``adapt``: a newcomer's views are
no noisier than the others' after a few frames, nor do they lag for a second); one frame can
raise the estimate at most ``r_clip``-fold (a heel strike's innovation is not noise). Inferred
joints (confidence 0.5) start with four times the variance.

The fusion then weighs each view's joint by the inverse of its variance at ``now`` (times its
confidence, as before; ``fuse_many``'s ``joint_weight``, in the average only): noise-free, the
newest frames count most; with noise it stays near an average; a track that just started, a
joint that coasts, count little. The process noise ``q`` (``accel_m_s2``) is scaled per joint
group (``q_scale``: the trunk a quarter, elbows and knees 1, wrists, ankles and feet 2, hands 3):
less smoothing where joints accelerate, more where they do not. A joint whose noise estimate is
about ``accel_noise_m`` (3 mm) or less is carried by its last change of velocity too: the
½ · acc · a² a constant velocity misses over the 20–55 ms (with noise that change is mostly
noise, and its share ``r₀ / (r₀ + r)`` falls to a few %).

Figures (``bench/instant.py --seeds 1 2 3 4 --dance "in place"``, the table there): noise-free
p95 16.71 → 0.78 mm, lag 20 → 0 ms; usual noise, median 16.21 → 14.73 mm, lag 20 → 2 ms (the
filter as first merged: 2.29 mm, 16.06 mm, 7 ms). Walking the area (``--seeds 1 2 3``):
noise-free p95 27.14 → 1.71 mm (first merged: 6.32; seed 3 alone 3.7 mm: hands and kicks at
2–4 m/s), median with noise 17.62 → 15.24 mm, its lag 20 → 4 ms (first merged: 13 ms). The
cost at 8 × 6: about 12 µs of the compiled step (its update and view run four joints at a time;
19–20 µs branch by branch); ``bench/fusion.py --against`` a checkout of the step before it:
0.92–1.02× on a quiet machine, up to 1.15× on a loaded one, where the filter's state often comes
from memory (1.25× before).

Per joint: a frame whose innovation exceeds ``gate_m`` is taken for an outlier once (the filter
coasts on its prediction: the view does not carry it); twice in a row, for a jump (the joint
starts over from the frame, at rest); a joint not reported (confidence 0) is forgotten; a track
whose frames stop for ``reset_s``, or new, starts over. A frame that came between two steps and
was replaced before the second is not seen: the filter takes the longer interval.

``NumpyKernel.bring_forward`` runs it in numpy (``bring_forward`` here, on the track table's
``(rows, 25, 3)`` and ``(rows, 25)`` views ``est_x``, ``est_v``, ``est_p``, ...); the compiled
kernel runs the same operations joint by joint at the start of its step call
(kuatro/fusion/compiled.py), on the memory behind them: ``estimate`` ``(rows, 15, 25)``, each
row's filter component by component over the joints, and ``est_row``; both write ``instant``
and ``instant_w`` (the weights both kernels' fusions read). Chosen by measurement:
``bench/instant.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kuatro.fusion.tracks import TrackTable
from kuatro.skeleton import JOINT_INDEX, N_JOINTS

# Each joint's group for its process noise (``InstantSettings.q_scale``): the trunk, elbows and
# knees, wrists, ankles and feet, the hands (hands and feet accelerate more than the spine).
_GROUPS = (
    ("Elbow", "Knee"),
    ("Wrist", "Ankle", "Foot"),
    ("Hand", "HandTip", "Thumb"),
)
JOINT_GROUP = np.zeros(N_JOINTS, dtype=np.int64)
for _g, _names in enumerate(_GROUPS, start=1):
    for _name in _names:
        JOINT_GROUP[[JOINT_INDEX[_name + "Left"], JOINT_INDEX[_name + "Right"]]] = _g


@dataclass(frozen=True)
class InstantSettings:
    """The estimator's parameters (``FusionCore(instant=...)``; ``None`` there: views fused as they are)."""

    accel_m_s2: float = 10.0  # process noise: the white acceleration's density is accel² · (1 frame)
    q_scale: tuple[float, float, float, float] = (0.25, 1.0, 2.0, 3.0)  # that density's factor per JOINT_GROUP
    noise_m: float = 0.02  # a tracked joint's noise (per axis) as a filter assumes it at first (then its own)
    # an innovation beyond this is an outlier (once) or a jump (twice running); at 12 cm a quick
    # noisy hand (2–3 m/s, 2.5 cm of noise per axis, 4 cm inferred) was often taken for one and
    # started over at rest: hands lagged 11 ms walking, against 5 ms at 20 cm
    gate_m: float = 0.2
    reset_s: float = 0.2  # a gap this long between a track's frames: it starts over
    ahead_periods: float = 1.5  # never carried further than this many of the track's frame intervals
    min_confidence: float = 0.0  # joints reported with less are fused as they are
    initial_speed_m_s: float = 1.0  # the velocity's prior standard deviation, when a track starts
    adapt: float = 0.1  # how fast each joint's noise estimate follows its innovations (0: noise_m throughout)
    min_noise_m: float = 0.0003  # the least noise a joint's estimate assumes
    filtered: bool = True  # fuse the filter's positions (False: the frames as reported, carried forward)
    settle: float = 1.0  # noise_m's weight, in frames, in a joint's first noise estimates (inf: adapt throughout)
    r_clip: float = 4.0  # one frame raises a joint's noise estimate towards at most this many times itself
    weighted: bool = True  # each view's joint weighed by the inverse of its predicted variance at the step
    # a joint whose noise estimate r is about this or less is carried by its last change of velocity
    # too (its share r₀ / (r₀ + r)); 0: by its velocity alone
    accel_noise_m: float = 0.003

    def __post_init__(self) -> None:
        names = ("accel_m_s2", "noise_m", "gate_m", "reset_s", "ahead_periods", "initial_speed_m_s", "min_noise_m")
        for name in (*names, "settle", "r_clip", "accel_noise_m"):
            value = getattr(self, name)
            if not value >= 0:
                raise ValueError(f"instant: {name} must be ≥ 0, got {value!r}")
        if len(self.q_scale) != len(_GROUPS) + 1 or not all(f >= 0 for f in self.q_scale):
            raise ValueError(f"instant: q_scale must be {len(_GROUPS) + 1} factors ≥ 0, got {self.q_scale!r}")
        if not 0 <= self.adapt <= 1:
            raise ValueError(f"instant: adapt must be within 0..1, got {self.adapt!r}")

    @property
    def q(self) -> float:
        """The process noise's density (m²/s³): ``accel²`` over a 30 fps frame."""
        return self.accel_m_s2**2 / 30.0

    @property
    def r(self) -> float:
        return self.noise_m**2

    def numbers(self) -> tuple[float, ...]:
        """``(q, r, gate², reset_s, ahead_periods, min_confidence, initial velocity variance,
        adapt, least r, filtered, settle, r_clip, weighted, *q_scale, accel_noise_m²)`` as the
        kernels take them."""
        return (
            self.q,
            self.r,
            self.gate_m**2,
            self.reset_s,
            self.ahead_periods,
            self.min_confidence,
            self.initial_speed_m_s**2,
            self.adapt,
            self.min_noise_m**2,
            float(self.filtered),
            float(self.settle),
            float(self.r_clip),
            float(self.weighted),
            *(float(f) for f in self.q_scale),
            self.accel_noise_m**2,
        )


def bring_forward(table: TrackTable, rows: np.ndarray, now: float, numbers: tuple[float, ...]) -> None:
    """The numpy form: the filter of each of ``rows`` that has a new frame (a capture time other
    than the one it last took in) updated, then every row's view at ``now`` written into
    ``table.instant``. ``numbers``: ``InstantSettings.numbers()``."""
    q, r, gate2, reset_s, ahead_periods, min_conf, v0, adapt, r_min, filtered, settle, r_clip, weighted = numbers[:13]
    q = q * np.array(numbers[13:17])[JOINT_GROUP]  # (25,): each joint's
    r_acc = numbers[17]
    t = table.t[rows]
    changed = rows[~(t == table.est_t[rows])]  # NaN: a row that never took a frame in
    if len(changed):
        _update(table, changed, q, r, gate2, reset_s, min_conf, v0, adapt, r_min, settle, r_clip)
    ahead = np.minimum(np.maximum(now - t, 0.0), ahead_periods * table.est_dt[rows])
    base = table.est_x[rows] if filtered else table.positions[rows]
    table.instant[rows] = base + table.est_v[rows] * ahead[:, None, None]
    if r_acc > 0:  # clean joints: their acceleration too (with noise it would add more than it removes)
        share = r_acc / (r_acc + table.est_r[rows])
        table.instant[rows] += table.est_a[rows] * ((0.5 * ahead * ahead)[:, None] * share)[..., None]
    if weighted:  # each joint's variance at ``now``: the covariance carried forward by ``ahead``
        a = ahead[:, None]
        p = table.est_p[rows]
        with np.errstate(divide="ignore"):  # (a joint never reported: not fused)
            table.instant_w[rows] = 1.0 / (p[..., 0] + a * (2.0 * p[..., 1] + a * p[..., 2]) + q * a * a * a * THIRD)


def _update(
    table: TrackTable,
    c: np.ndarray,
    q: np.ndarray,
    r0: float,
    gate2: float,
    reset_s: float,
    min_conf: float,
    v0: float,
    adapt: float,
    r_min: float,
    settle: float,
    r_clip: float,
) -> None:
    """The filters of rows ``c`` take in their new frames (see the module docstring)."""
    z, conf, t_new = table.positions[c], table.confidence[c], table.t[c]
    dt = t_new - table.est_t[c]
    restart = ~(dt > 0) | (dt > reset_s)  # new, or after a gap (or a capture time that went back)
    dt = np.where(restart, 0.0, dt)[:, None]  # (n, 1): against the joints
    v = table.est_v[c]
    x_pred = table.est_x[c] + v * dt[..., None]
    y = z - x_pred
    d2 = np.einsum("njd,njd->nj", y, y)  # NaN where the frame or the prediction has none
    seen = (conf >= min_conf) & (conf > 0) & np.isfinite(z).all(axis=2)
    prior = seen & ~restart[:, None] & np.isfinite(d2)
    inside = prior & (d2 <= gate2)
    coast = prior & (d2 > gate2) & (table.est_miss[c] == 0)  # an outlier, once
    start = ~inside & ~coast  # a jump, a joint that comes back, a new track: from the frame, at rest
    p, r = table.est_p[c], table.est_r[c]
    pp = p[..., 0] + dt * (2.0 * p[..., 1] + dt * p[..., 2]) + q * (dt * dt * dt * THIRD)
    pv = p[..., 1] + dt * p[..., 2] + q * (dt * dt * 0.5)
    vv = p[..., 2] + q * dt
    with np.errstate(invalid="ignore", divide="ignore"):  # (0/0 where a joint starts over: not used)
        s = 1.0 / (pp + r)
        kp, kv = pp * s, pv * s
    table.est_x[c] = np.where(inside[..., None], x_pred + kp[..., None] * y, np.where(coast[..., None], x_pred, z))
    v_new = np.where(inside[..., None], v + kv[..., None] * y, np.where(coast[..., None], v, 0.0))
    per_s = (1.0 / np.where(dt > 0, dt, 1.0))[..., None]  # (dt > 0 wherever a frame was taken in)
    a = np.where(inside[..., None], (v_new - v) * per_s, np.where(coast[..., None], table.est_a[c], 0.0))
    table.est_v[c] = v_new
    table.est_a[c] = a
    # the covariance: updated where the frame was taken in, predicted where it coasted
    p_new = np.stack(
        (
            np.where(inside, (1.0 - kp) * pp, np.where(coast, pp, r0)),
            np.where(inside, (1.0 - kp) * pv, np.where(coast, pv, 0.0)),
            np.where(inside, vv - kv * pv, np.where(coast, vv, v0)),
        ),
        axis=-1,
    )
    table.est_p[c] = p_new
    n = table.est_n[c] + inside
    if adapt > 0:  # the noise the innovations show, beyond what the prediction explains
        rate = np.maximum(adapt, 1.0 / (n + settle))  # (settle = inf: adapt from the first frame)
        with np.errstate(invalid="ignore"):  # (NaN where not inside: not used)
            x = np.minimum(np.maximum(d2 * THIRD - pp, r_min), r_clip * r)
        r = np.where(inside, r + rate * (x - r), r)
    table.est_r[c] = np.where(start, r0 / np.maximum(conf, 0.25) ** 2, r)  # inferred joints: noisier
    table.est_miss[c] = coast
    table.est_n[c] = np.where(start, 0.0, n)
    table.est_dt[c] = dt[:, 0]
    table.est_t[c] = t_new


THIRD = 1.0 / 3.0  # (a product is cheaper than a division, in the compiled loop and the same in numpy)

__all__ = ["InstantSettings", "bring_forward"]
