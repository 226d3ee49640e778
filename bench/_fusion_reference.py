"""The fusion step as it was before it was vectorised over people (issue 10): one ``unswap``
and one ``fuse`` per person, a full identity assignment every step. Kept as the reference that
``bench/fusion.py`` times in the same run, on the same input, beside ``FusionCore.step``."""

from __future__ import annotations

import warnings

import numpy as np

from kuatro.fusion.core import FusionCore
from kuatro.fusion.identity import TrackKey
from kuatro.scene import SceneFrame
from kuatro.skeleton import JOINT_INDEX, N_JOINTS, HandState, body_centre, body_centres

# Sensors that see a person from behind often report the skeleton mirrored: left and right
# limbs swapped, at full confidence. Arms and legs are checked as groups.
_LIMBS = {
    "arms": ("Shoulder", "Elbow", "Wrist", "Hand", "HandTip", "Thumb"),
    "legs": ("Hip", "Knee", "Ankle", "Foot"),
}
_LEFT = [np.array([JOINT_INDEX[j + "Left"] for j in group]) for group in _LIMBS.values()]
_RIGHT = [np.array([JOINT_INDEX[j + "Right"] for j in group]) for group in _LIMBS.values()]
SWAP_GAIN_M = 0.10  # mean distance per joint that a swap must save before it is believed

OUTLIER_M = 0.15  # beyond this from the sensors' consensus a view fades out (gone at 2x)


def fuse(
    positions: np.ndarray,
    confidence: np.ndarray,
    sensor_weight: np.ndarray | None = None,
    *,
    outlier_m: float = OUTLIER_M,
    previous: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fuse ``k`` views of one body.

    :param positions: ``(k, 25, 3)`` in the common frame, NaN where a sensor does not report.
    :param confidence: ``(k, 25)`` in [0, 1].
    :param sensor_weight: ``(k,)`` multiplies the confidences (live re-calibration weights a
        suspect sensor down); ones by default.
    :param previous: ``(25, 3)`` the last fused skeleton, which breaks a two-sensor
        disagreement of equal confidence in favour of continuity.
    :returns: ``(25, 3)`` positions (NaN where no sensor reports) and ``(25,)`` confidences
        (the best confidence among the sensors kept).
    """
    k = positions.shape[0]
    if sensor_weight is None:
        sensor_weight = np.ones(k)
    finite = np.isfinite(positions).all(axis=2)
    w = np.where(finite, confidence * sensor_weight[:, None], 0.0)
    valid = w > 0
    if k == 1:
        out = np.where(valid[0, :, None], positions[0], np.nan)
        return out, np.where(valid[0], confidence[0], 0.0)
    masked = np.where(valid[..., None], positions, np.nan)
    n_valid = valid.sum(axis=0)
    consensus = _nan_median(masked, n_valid)  # (25, 3): robust for k >= 3
    # With two views the median is their midpoint, which cannot tell who is wrong: when they
    # disagree, keep the more confident one, or the one nearer the previous fused position.
    two = n_valid == 2
    if two.any():
        score = w.copy()
        if previous is not None:
            dist_prev = np.linalg.norm(np.nan_to_num(masked - previous[None], nan=1e3), axis=2)
            score = score - 1e-3 * dist_prev  # only decides between equal confidences
        best = np.argmax(np.where(valid, score, -np.inf), axis=0)  # (25,)
        pick = positions[best, np.arange(positions.shape[1])]
        consensus = np.where(two[:, None], pick, consensus)
    dist = np.linalg.norm(np.nan_to_num(masked - consensus[None], nan=np.inf), axis=2)  # (k, 25)
    # A view counts fully up to ``outlier_m`` from the consensus and fades out by twice that:
    # a hard cut would make the fused joint jump whenever a disagreement crossed it.
    fade = np.clip((2 * outlier_m - dist) / outlier_m, 0.0, 1.0)
    keep = valid & (fade > 0)
    # A joint whose views all disagree with the consensus keeps the best-weighted view.
    lost = valid.any(axis=0) & ~keep.any(axis=0)
    if lost.any():
        best = np.argmax(w, axis=0)
        cols = np.flatnonzero(lost)
        keep[best[lost], cols] = True
        fade[best[lost], cols] = 1.0
    wk = np.where(keep, w * fade, 0.0)
    total = wk.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        fused = np.einsum("kj,kjd->jd", wk, np.nan_to_num(positions)) / total[:, None]
    reported = total > 0
    fused[~reported] = np.nan
    conf = np.where(keep, confidence, 0.0).max(axis=0)
    return fused, np.where(reported, conf, 0.0)


def _mirror_gain(views: np.ndarray, reference: np.ndarray) -> list[np.ndarray]:
    """Per limb group, how much nearer each view's limbs come to ``reference`` (per view, or
    one skeleton for all) when its left and right sides are swapped: ``(k,)`` metres, NaN where
    nothing can be compared."""
    gains = []
    for left, right in zip(_LEFT, _RIGHT):
        a, b = views[:, left], views[:, right]
        rl, rr = reference[..., left, :], reference[..., right, :]
        keep = np.linalg.norm(a - rl, axis=-1) + np.linalg.norm(b - rr, axis=-1)
        swap = np.linalg.norm(a - rr, axis=-1) + np.linalg.norm(b - rl, axis=-1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # limbs no view reports
            gains.append(np.nanmean(keep - swap, axis=-1))
    return gains


def unswap(positions: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """``positions`` (k, 25, 3) with mirrored limbs put back.

    A view whose left and right arms (or legs) are each much nearer the other side of what the
    *other views* report (the other view, or the median of three or more) is swapped back.
    Only two views that mirror each other fall back on the ``previous`` fused skeleton to tell
    which one is mirrored. A lone view is left as it is: judged against the fused past, one
    wrong frame would lock the mirror in (measured on the simulator: kicks and still legs were
    flipped). Returns a new array when anything changed."""
    k = positions.shape[0]
    if k < 2:
        return positions
    out = positions
    if k == 2:
        others = positions[::-1]
    else:
        # the median of all views: one mirrored view among three or more cannot move it much
        others = _nan_median(positions, np.isfinite(positions).all(axis=2).sum(axis=0))
    gains = _mirror_gain(positions, others)
    prev_gains = None
    for g, (left, right) in enumerate(zip(_LEFT, _RIGHT)):
        flip = np.isfinite(gains[g]) & (gains[g] > 2 * SWAP_GAIN_M)
        if k == 2 and flip.all():
            # the two views mirror each other: the one mirrored against the past is wrong
            if prev_gains is None and previous is not None:
                prev_gains = _mirror_gain(positions, previous)
            if prev_gains is None or not np.isfinite(prev_gains[g]).all():
                continue
            flip = prev_gains[g] == np.max(prev_gains[g])
            flip &= prev_gains[g] > 2 * SWAP_GAIN_M
        if flip.any():
            if out is positions:
                out = positions.copy()
            rows = np.flatnonzero(flip)
            out[np.ix_(rows, left)] = positions[np.ix_(rows, right)]
            out[np.ix_(rows, right)] = positions[np.ix_(rows, left)]
    return out


def _nan_median(masked: np.ndarray, n_valid: np.ndarray) -> np.ndarray:
    """``(m, n, 3)`` → ``(n, 3)``: per row, per axis, the median over the first axis ignoring
    NaN (NaN where nothing is valid; a row is valid or NaN as a whole). Sorting puts NaN last,
    so the median sits at ``(n-1)//2`` and ``n//2``: much cheaper than ``np.nanmedian``, which
    goes through masked arrays."""
    ordered = np.sort(masked, axis=0)
    lo = np.maximum((n_valid - 1) // 2, 0)[None, :, None]
    hi = np.maximum(n_valid // 2, 0)[None, :, None]
    lo = np.broadcast_to(lo, (1, *masked.shape[1:]))
    hi = np.broadcast_to(hi, (1, *masked.shape[1:]))
    median = 0.5 * (np.take_along_axis(ordered, lo, 0)[0] + np.take_along_axis(ordered, hi, 0)[0])
    median[n_valid == 0] = np.nan
    return median


def vote_hands(states: np.ndarray) -> np.ndarray:
    """Hand state per hand from ``(k, 2)`` views: the state most views report, ties to the
    higher state (SPEC.md §1). ``unknown`` views do not vote unless no view knows."""
    out = np.zeros(2, dtype=np.int8)
    for hand in range(2):  # two hands, not a loop over joints
        counts = np.bincount(states[:, hand].astype(np.intp), minlength=len(HandState))
        known = counts[1:]
        if known.any():
            # argmax over reversed counts picks the highest state among the tied maxima
            out[hand] = len(HandState) - 1 - int(np.argmax(known[::-1]))
        else:
            out[hand] = HandState.UNKNOWN
    return out


class ReferenceCore(FusionCore):
    """``FusionCore`` with the per-person step of before."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.identity._unchanged = lambda *args: False  # type: ignore[method-assign]  # always assign

    def step(self, now: float) -> SceneFrame:
        """The fused scene at ``now``: every person seen within the grace period, with the
        users that appeared or were lost since the last step."""
        for key in [k for k, tr in self.tracks.items() if now - tr.t > max(self.identity.grace_s, 5.0)]:
            del self.tracks[key]  # a body whose client went silent without /lostUser
        keys = [k for k, tr in self.tracks.items() if now - tr.t <= self.stale_s and (tr.confidence > 0).any()]
        n = len(keys)
        tracks = [self.tracks[k] for k in keys]
        raw = np.array([tr.positions for tr in tracks]).reshape(n, N_JOINTS, 3)
        conf = np.array([tr.confidence for tr in tracks]).reshape(n, N_JOINTS)
        m = np.array([self._output_matrix(k[0]) for k in keys]).reshape(n, 4, 4)
        # The newest frame of each sensor, as it is: carrying views forward by their velocity
        # amplifies tracking noise more than it removes lag (measured on the simulator).
        pos = np.einsum("nij,nkj->nki", m[:, :3, :3], raw) + m[:, None, :3, 3]
        centres = body_centres(pos, conf)
        ok = np.isfinite(centres).all(axis=1)
        new, lost = self.identity.update(now, [k for k, good in zip(keys, ok) if good], centres[ok])
        row_of = {k: i for i, k in enumerate(keys)}

        people = sorted((p for p in self.identity.persons.values() if p.tracks), key=lambda p: p.id)
        ids = np.array([p.id for p in people], dtype=np.int64)
        out_pos = np.full((len(people), N_JOINTS, 3), np.nan)
        out_conf = np.zeros((len(people), N_JOINTS))
        out_hands = np.zeros((len(people), 2), dtype=np.int8)
        observe = self.monitor is not None and now - self._last_observe >= self.monitor_every_s
        if observe:
            self._last_observe = now
        for j, person in enumerate(people):  # one fusion per person
            track_keys = sorted(person.tracks)
            rows = [row_of[k] for k in track_keys]
            weights = np.array([self.monitor.weight(k[0]) if self.monitor else 1.0 for k in track_keys])
            previous = self._previous.get(person.id)
            views = unswap(pos[rows], previous)
            out_pos[j], out_conf[j] = fuse(views, conf[rows], weights, previous=previous)
            out_hands[j] = vote_hands(np.stack([self.tracks[k].hands for k in track_keys]))
            centre = body_centre(out_pos[j], out_conf[j])
            self.identity.set_centre(person.id, centre)
            self._previous[person.id] = out_pos[j]
            if observe and len(rows) > 1:
                self._observe(now, person.id, track_keys, pos[rows], conf[rows], weights)
        for pid in lost:
            self._previous.pop(pid, None)
        if self.monitor is not None:
            for change in self.monitor.poll(now):
                self._matrices.pop(change.client_id, None)
                if self.on_recalibration is not None:
                    self.on_recalibration(change)
        new_centres = tuple(
            tuple(float(v) for v in self.identity.persons[pid].centre) for pid in new if pid in self.identity.persons
        )
        self.stats.frames_out += 1
        return SceneFrame(
            t=now,
            user_ids=ids,
            positions=out_pos,
            confidence=out_conf,
            hands=out_hands,
            new_users=tuple(pid for pid in new if pid in self.identity.persons),
            lost_users=tuple(lost),
            new_user_centres=new_centres,
        )

    def _observe(
        self, now: float, pid: int, keys: list[TrackKey], pos: np.ndarray, conf: np.ndarray, weights: np.ndarray
    ) -> None:
        """Give the drift monitor each sensor's raw view beside the fusion of the *other*
        sensors (leave-one-out, so a drifted sensor cannot pull its own reference)."""
        assert self.monitor is not None
        stage_inv = None if self.calibration.stage is None else np.linalg.inv(self.calibration.stage)
        for i, key in enumerate(keys):
            others = [r for r in range(len(keys)) if r != i]
            o_pos, o_conf = fuse(pos[others], conf[others], weights[others])
            if stage_inv is not None:  # the monitor works in the reference frame
                o_pos = o_pos @ stage_inv[:3, :3].T + stage_inv[:3, 3]
            tr = self.tracks[key]
            self.monitor.observe(tr.t, key[0], tr.positions, tr.confidence, o_pos, o_conf)
