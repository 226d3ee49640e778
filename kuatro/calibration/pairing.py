"""Pairing skeletons of two sensors in time and identity (the issue's "Pairing" section).

- **Time**: unsynchronised 30 fps sensors sample up to 17 ms apart and may keep a constant phase
  offset, so a bare nearest-frame window would lose whole takes. Instead each of the target
  sensor's tracks is interpolated (linearly, per joint) to the source sensor's capture times.
- **Identity**: client user ids are per client and unrelated. Every pair of overlapping tracks
  proposes a transform (a robust rigid fit); the proposal that explains the most joints across
  *all* tracks wins (a wrong pairing of two dancers maps the other dancer nowhere), then bodies
  are matched frame by frame as mutual nearest neighbours under it, within a gate. A bystander
  seen by one sensor only matches nothing and is left out.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np

from kuatro.calibration.base import PointPairs, rows_where
from kuatro.calibration.rigid import apply, fit_model, residuals
from kuatro.calibration.robust import robust_fit
from kuatro.calibration.subsets import sum3, transform_many
from kuatro.errors import BadInput
from kuatro.skeleton import N_JOINTS
from kuatro.wire.protocol import Joints, LostUser, parse_client_message
from kuatro.wire.take import read_take

SCORE_FRAMES = 600  # frames on which the proposals of pair_sensors are compared
OFFSET_FRAMES = 1200  # candidate frames the clock offset is estimated from (~600 pair)
PROPOSAL_FRAMES = 45  # frames of a candidate its proposal is fitted on (evenly spread)

Record = tuple[float, str, tuple[Any, ...]]
"""One message with its capture time: ``(t, address, args)``."""


@dataclass
class Track:
    """One body seen continuously by one sensor: ``t (n,)``, ``positions (n, 25, 3)`` (NaN where
    unreported), ``confidence (n, 25)``."""

    client_id: str
    user_id: int
    t: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    def at(self, times: np.ndarray, max_gap_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joints interpolated to ``times``: ``(positions (m, 25, 3), confidence (m, 25))``.

        Linear between the two captures around each time when they are at most ``max_gap_s``
        apart (a capture within 1 ms counts as exact); NaN and confidence 0 elsewhere. The
        confidence is the lower of the two neighbours'. ``max_gap_s`` may be one per time
        ``(m,)``: every time is read on its own, so reads with different gaps share one call.
        """
        m = len(times)
        if len(self.t) == 0 or m == 0:
            return np.full((m, N_JOINTS, 3), np.nan), np.zeros((m, N_JOINTS))
        j = np.searchsorted(self.t, times)
        lo = np.clip(j - 1, 0, len(self.t) - 1)
        hi = np.clip(j, 0, len(self.t) - 1)
        # A time just past the last capture (or before the first) snaps to it when within 1 ms.
        t0, t1 = self.t[lo], self.t[hi]
        exact_lo = np.abs(times - t0) <= 1e-3
        exact_hi = np.abs(times - t1) <= 1e-3
        inside = (t0 <= times) & (times <= t1) & (t1 - t0 <= max_gap_s)
        ok = inside | exact_lo | exact_hi
        span = np.where(t1 > t0, t1 - t0, 1.0)
        alpha = np.where(exact_lo & ~inside, 0.0, np.where(exact_hi & ~inside, 1.0, (times - t0) / span))
        alpha = np.clip(alpha, 0.0, 1.0)
        # Where alpha is exactly 0 or 1, the other neighbour's NaNs must not leak in: both ends
        # are then the one capture (p + α·0 is p exactly, and NaN where p is), so every row is
        # one expression over whole arrays (issue 10: masked row copies cost more than the maths).
        lo, hi = np.where(alpha == 1.0, hi, lo), np.where(alpha == 0.0, lo, hi)
        # (take: the same rows as fancy indexing, faster)
        p0 = self.positions.take(lo, axis=0)
        p = self.positions.take(hi, axis=0) - p0
        p *= alpha[:, None, None]
        p += p0
        c = np.minimum(self.confidence.take(lo, axis=0), self.confidence.take(hi, axis=0))
        if not ok.all():
            p[~ok] = np.nan
            c[~ok] = 0.0
        np.copyto(c, 0.0, where=~_finite(p))
        return p, c

    def smoothed(self, frames: int = 7) -> Track:
        """A centred moving average over ``frames`` captures (NaN-aware), same times."""
        ok = _finite(self.positions) & (self.confidence > 0)
        x = np.where(ok[..., None], self.positions, 0.0)
        pad = frames // 2
        idx = np.arange(len(x))
        lo, hi = np.clip(idx - pad, 0, len(x)), np.clip(idx + pad + 1, 0, len(x))

        def run(a: np.ndarray) -> np.ndarray:
            c = np.zeros((len(a) + 1,) + a.shape[1:])  # a running sum from 0
            np.cumsum(a, axis=0, out=c[1:])
            return c.take(hi, axis=0) - c.take(lo, axis=0)

        n = run(ok.astype(float))
        pos = run(x) / np.maximum(n, 1)[..., None]
        np.copyto(pos, np.nan, where=(n == 0)[..., None])
        return Track(self.client_id, self.user_id, self.t, pos, np.where(n > 0, self.confidence, 0.0))


@dataclass
class Observations:
    """Everything some sensors saw: tracks per client id, in the order sensors first appear."""

    tracks: dict[str, list[Track]] = field(default_factory=dict)

    @property
    def sensors(self) -> list[str]:
        return list(self.tracks)

    def frames(self, client_id: str) -> int:
        return sum(len(tr) for tr in self.tracks.get(client_id, []))


def read_take_records(path: str | Path) -> Iterator[Record]:
    """``(t, address, args)`` of a take file (SPEC.md §3). Raises ``TakeError``."""
    for line in read_take(path):
        yield line.t, line.address, tuple(line.args)


def observations_from_records(records: Iterable[Record], *, max_gap_s: float = 0.5) -> Observations:
    """Tracks from messages. A client's user becomes a new track after ``/lostUser`` or after
    ``max_gap_s`` without a skeleton. Invalid messages are skipped (they are counted in
    ``kuatro server``; here only skeletons matter)."""
    open_tracks: dict[tuple[str, int], list[tuple[float, np.ndarray, np.ndarray]]] = {}
    done: dict[str, list[tuple[int, list[tuple[float, np.ndarray, np.ndarray]]]]] = {}

    def close(key: tuple[str, int]) -> None:
        rows = open_tracks.pop(key, None)
        if rows:
            done.setdefault(key[0], []).append((key[1], rows))

    for t, address, args in records:
        if address not in ("/jointCoordinates", "/lostUser"):
            if address == "/registerDevice" and args and isinstance(args[0], str):
                done.setdefault(args[0], [])
            continue
        try:
            rec = parse_client_message(address, tuple(args))
        except BadInput:
            continue
        if isinstance(rec, LostUser):
            close((rec.client_id, rec.user_id))
            continue
        assert isinstance(rec, Joints)
        key = (rec.client_id, rec.user_id)
        done.setdefault(rec.client_id, [])
        rows = open_tracks.get(key)
        if rows and t - rows[-1][0] > max_gap_s:
            close(key)
            rows = None
        if rows and t <= rows[-1][0]:  # a repeated capture time: keep the first
            continue
        open_tracks.setdefault(key, []).append((t, rec.positions, rec.confidence))
    for key in list(open_tracks):
        close(key)
    obs = Observations()
    for cid, tracks in done.items():
        obs.tracks[cid] = []
        for uid, rows in tracks:
            obs.tracks[cid].append(
                Track(
                    client_id=cid,
                    user_id=uid,
                    t=np.array([r[0] for r in rows]),
                    positions=np.stack([r[1] for r in rows]),
                    confidence=np.stack([r[2] for r in rows]),
                )
            )
    return obs


def read_observations(paths: Iterable[str | Path]) -> Observations:
    """Tracks of every sensor in the takes (several takes add up; their times stay apart)."""
    obs = Observations()
    offset = 0.0
    for path in paths:
        records = list(read_take_records(path))
        part = observations_from_records(records)
        for cid, tracks in part.tracks.items():
            for tr in tracks:
                tr.t = tr.t + offset  # keep takes apart in time: frames never pair across takes
            obs.tracks.setdefault(cid, []).extend(tracks)
        if records:
            offset += max(r[0] for r in records) + 10.0
    return obs


# ------------------------------------------------------------------ pairing two sensors


def _finite(points: np.ndarray) -> np.ndarray:
    """``(..., 3)`` → ``(...)``: all three coordinates finite (a matrix product, ``sum3``:
    numpy is several times slower at reducing over three values)."""
    return np.isfinite(sum3(points))


@dataclass(frozen=True)
class Candidate:
    """Joints of a source track and a target track interpolated to the source's times."""

    source_track: int
    target_track: int
    t: np.ndarray  # (m,)
    source: np.ndarray  # (m, 25, 3)
    source_conf: np.ndarray  # (m, 25)
    target: np.ndarray  # (m, 25, 3)
    target_conf: np.ndarray  # (m, 25)


def _candidates(
    src: list[Track], dst: list[Track], max_interp_gap_s: float, offset_s: float = 0.0, stride: int = 1
) -> list[Candidate]:
    """Every overlapping (source track, target track), the target read at source time +
    ``offset_s`` (the target clock's lead). With ``stride`` > 1, only the source captures on a
    grid of ``stride`` frames (the same instants for every track of the source sensor, so that
    bodies seen together still meet in ``_assign``)."""
    # Every target track is read once, at the times of all the source tracks it overlaps
    # (one interpolation per target track, not per pair: issue 10).
    picks: list[list[tuple[int, np.ndarray]]] = [[] for _ in dst]
    for i, a in enumerate(src):
        on_grid = np.round(a.t * 30.0).astype(np.int64) % stride == 0 if stride > 1 else True
        for j, b in enumerate(dst):
            lo, hi = max(a.t[0], b.t[0] - offset_s) - 1e-3, min(a.t[-1], b.t[-1] - offset_s) + 1e-3
            sel = np.flatnonzero((a.t >= lo) & (a.t <= hi) & on_grid)
            if len(sel) >= 3:
                picks[j].append((i, sel))
    found: dict[tuple[int, int], Candidate] = {}
    for j, b in enumerate(dst):
        if not picks[j]:
            continue
        times = np.concatenate([src[i].t[sel] for i, sel in picks[j]]) + offset_s
        pos_all, conf_all = b.at(times, max_interp_gap_s)
        start = 0
        for i, sel in picks[j]:
            pos, conf = pos_all[start : start + len(sel)], conf_all[start : start + len(sel)]
            start += len(sel)
            good = (conf > 0).any(axis=1)
            if good.sum() < 3:
                continue
            a, idx = src[i], sel[good]
            found[i, j] = Candidate(
                i,
                j,
                a.t[idx],
                a.positions.take(idx, axis=0),
                a.confidence.take(idx, axis=0),
                rows_where(pos, good),
                rows_where(conf, good),
            )
    return [found[key] for key in sorted(found)]  # by source track, then target track


def _thin(cands: list[Candidate], frames: int) -> list[Candidate]:
    """The candidates on a grid of source instants with about ``frames`` frames in all: enough
    to compare transforms (consecutive frames at 30 fps say nearly the same), at a fraction of
    the cost (issue 10)."""
    total = sum(len(c.t) for c in cands)
    stride = total // frames
    if stride <= 1:
        return cands
    out = []
    for c in cands:
        f = np.flatnonzero(np.round(c.t * 30.0).astype(np.int64) % stride == 0)
        parts = (a.take(f, axis=0) for a in (c.source, c.source_conf, c.target, c.target_conf))
        out.append(Candidate(c.source_track, c.target_track, c.t[f], *parts))
    return out


def _flatten(c: Candidate, frames: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Joint pairs of some frames of a candidate: source, target, weight, t, joint, frame."""
    f = np.arange(len(c.t)) if frames is None else frames
    source, target = c.source.take(f, axis=0), c.target.take(f, axis=0)
    w = c.source_conf.take(f, axis=0) * c.target_conf.take(f, axis=0)
    ok = (w > 0) & _finite(source) & _finite(target)
    fi, ji = np.nonzero(ok)
    flat = ok.ravel()  # (a mask over flattened rows gathers faster than two index arrays; same order)
    return (
        rows_where(source.reshape(-1, 3), flat),
        rows_where(target.reshape(-1, 3), flat),
        rows_where(w.ravel(), flat),
        c.t[f][fi],
        ji,
        f[fi],
    )


@dataclass(frozen=True)
class _Rows:
    """The frames of some candidates stacked, candidate after candidate, in time order within
    each: what ``_assign_many`` judges in one array operation."""

    cands: list[Candidate]
    source: np.ndarray  # (R, 25, 3)
    target: np.ndarray  # (R, 25, 3)
    weight: np.ndarray  # (R, 25): source × target confidence, 0 where either is not finite
    cand: np.ndarray  # (R,) which candidate
    frame: np.ndarray  # (R,) which of its frames
    group_order: np.ndarray  # rows sorted by (time, source track) and by (time, target track)
    group_of: tuple[np.ndarray, np.ndarray]  # per sorted row, its group number, per kind
    group_start: tuple[np.ndarray, np.ndarray]  # per group, its first sorted row

    @classmethod
    def of(cls, cands: list[Candidate]) -> _Rows:
        if cands:
            source = np.concatenate([c.source for c in cands])
            target = np.concatenate([c.target for c in cands])
            conf = np.concatenate([c.source_conf * c.target_conf for c in cands])
            t = np.concatenate([c.t for c in cands])
            cand = np.concatenate([np.full(len(c.t), k) for k, c in enumerate(cands)])
            frame = np.concatenate([np.arange(len(c.t)) for c in cands])
            a = np.concatenate([np.full(len(c.t), c.source_track) for c in cands])
            b = np.concatenate([np.full(len(c.t), c.target_track) for c in cands])
        else:
            source = target = np.zeros((0, N_JOINTS, 3))
            conf = np.zeros((0, N_JOINTS))
            t = np.zeros(0)
            cand = frame = a = b = np.zeros(0, dtype=np.intp)
        weight = np.where(_finite(source) & _finite(target), conf, 0.0)
        # Mutual nearest means one row per (time, source track) and per (time, target track):
        # the groups depend only on the rows, so they are found once (times of one source
        # sensor are shared exactly by its tracks).
        tkey = np.round(t * 1e4).astype(np.int64)
        orders, group_of, group_start = [], [], []
        for other in (a, b):
            order = np.lexsort((other, tkey))
            new = np.ones(len(order), dtype=bool)
            new[1:] = (tkey[order][1:] != tkey[order][:-1]) | (other[order][1:] != other[order][:-1])
            orders.append(order)
            group_of.append(np.cumsum(new) - 1)
            group_start.append(np.flatnonzero(new))
        return cls(
            cands,
            source,
            target,
            weight,
            cand,
            frame,
            np.stack(orders) if cands else np.zeros((2, 0), np.intp),
            (group_of[0], group_of[1]),
            (group_start[0], group_start[1]),
        )

    def __len__(self) -> int:
        return len(self.cand)


def _frame_costs(matrices: np.ndarray, rows: _Rows) -> np.ndarray:
    """Median joint distance per frame under each of ``matrices (K, 4, 4)``: ``(K, R)``, inf
    where nothing is shared."""
    moved = transform_many(matrices, rows.source.reshape(-1, 3))  # (R·25, K, 3)
    moved -= rows.target.reshape(-1, 1, 3)
    np.square(moved, out=moved)
    # (K, R, 25) squared: the median of the squares is the square of the median
    d2 = np.ascontiguousarray(sum3(moved).T).reshape(len(matrices), len(rows), N_JOINTS)
    valid = rows.weight > 0  # (joints with a weight are finite on both sides)
    d2[:, ~valid] = np.inf
    n = valid.sum(axis=1)
    d2.sort(axis=2)  # the (lower) median of the valid ones: they sort before the infs
    middle = np.broadcast_to((np.maximum(n - 1, 0) // 2)[None, :, None], d2.shape[:2] + (1,))
    cost = np.sqrt(np.take_along_axis(d2, middle, axis=2)[..., 0])
    return np.where(n[None] > 0, cost, np.inf)


def _assign_many(matrices: np.ndarray, rows: _Rows, gate_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows kept under each matrix, ``(K, R)`` bool, and their costs ``(K, R)``: cost under the
    gate and mutual nearest at that instant (the lowest cost of its (time, source track) and of
    its (time, target track); the earlier row on a tie)."""
    costs = _frame_costs(matrices, rows)
    keep = costs < gate_m
    for kind in range(2):
        order, group, start = rows.group_order[kind], rows.group_of[kind], rows.group_start[kind]
        c = costs[:, order]  # (K, R) grouped
        low = np.minimum.reduceat(c, start, axis=1) if len(order) else c
        best = c == low[:, group]
        # the first best row of each group (rows of a group are in their original order)
        seen = np.cumsum(best, axis=1)
        before = np.where(start > 0, seen[:, np.maximum(start - 1, 0)], 0)
        first = best & (seen - before[:, group] == 1)
        chosen = np.zeros_like(keep)
        chosen[:, order] = first
        keep &= chosen
    return keep, costs


def _assign(matrix: np.ndarray, rows: _Rows, gate_m: float) -> np.ndarray:
    """The rows kept under one matrix (``_assign_many``)."""
    return _assign_many(matrix[None], rows, gate_m)[0][0]


def _pairs_of(rows: _Rows, keep: np.ndarray) -> tuple[np.ndarray, ...]:
    """Joint pairs of the kept rows: source, target, weight, t, joint, body (the kept row's
    rank: one skeleton pair each)."""
    r = np.flatnonzero(keep)
    w = rows.weight[r]
    fi, ji = np.nonzero(w > 0)
    flat = (w > 0).ravel()
    t = np.concatenate([c.t for c in rows.cands])[r] if len(r) else np.zeros(0)
    return (
        rows_where(rows.source[r].reshape(-1, 3), flat),
        rows_where(rows.target[r].reshape(-1, 3), flat),
        rows_where(w.ravel(), flat),
        t[fi],
        ji,
        fi,
    )


@dataclass(frozen=True)
class SensorPairing:
    """The joint pairs of ``source`` → ``target`` and how they were found."""

    source: str
    target: str
    pairs: PointPairs
    bodies: int  # skeleton pairs
    track_pairs: list[tuple[int, int]]  # (source track, target track) that contributed
    offset_s: float = 0.0  # the target's capture times read this much later than the source's


def pair_sensors(
    obs: Observations,
    source: str,
    target: str,
    *,
    max_interp_gap_s: float = 0.1,
    gate_m: float = 0.12,
    min_frames: int = 10,
    max_offset_s: float = 0.04,
    seed: int = 0,
) -> SensorPairing | None:
    """Pair the skeletons of two sensors; ``None`` when they never saw the same person together.

    ``PointPairs.body`` numbers the skeleton pairs (one per source frame and matched body).
    With ``max_offset_s`` > 0, a constant offset between the two sensors' clocks (within that
    bound) is estimated and compensated (``estimate_offset``).
    """
    src_tracks, dst_tracks = obs.tracks.get(source, []), obs.tracks.get(target, [])
    cands = [c for c in _candidates(src_tracks, dst_tracks, max_interp_gap_s) if len(c.t) >= min_frames]
    if not cands:
        return None
    # Each overlapping track pair proposes a transform; the one that explains most joints wins
    # (judged on a thinned set of frames, the same for every proposal, all in one batch).
    judge = _Rows.of(_thin(cands, SCORE_FRAMES))
    proposals = []
    for k, c in enumerate(cands):
        frames = np.arange(len(c.t))
        if len(frames) > PROPOSAL_FRAMES:  # a proposal needs a few seconds, not the whole take
            frames = np.linspace(0, len(c.t) - 1, PROPOSAL_FRAMES).round().astype(int)
        s, t, w, _, _, f = _flatten(c, frames)
        if len(s) < 30:
            continue
        proposals.append(robust_fit(s, t, w, body=f, ransac=8, seed=seed + k).matrix)
    if not proposals:
        return None
    matrices = np.stack(proposals)
    keep, costs = _assign_many(matrices, judge, gate_m)
    # Frames that fit tightly count most: two different dancers can be made to overlap
    # loosely by some rigid transform, but never as closely as one dancer seen twice.
    scores = np.where(keep, 1.0 - (np.where(keep, costs, 0.0) / gate_m) ** 2, 0.0).sum(axis=1)
    best = int(np.argmax(scores))  # the first of equal scores, as before
    if scores[best] < min_frames:
        return None
    matrix = matrices[best]
    offset = 0.0
    if max_offset_s > 0:
        offset, matrix = estimate_offset(
            src_tracks,
            dst_tracks,
            matrix,
            max_offset_s=max_offset_s,
            max_interp_gap_s=max_interp_gap_s,
            gate_m=gate_m,
            rows=_Rows.of(_thin(cands, OFFSET_FRAMES)),
            with_matrix=True,
        )
        if offset != 0.0:
            cands = [c for c in _candidates(src_tracks, dst_tracks, max_interp_gap_s, offset) if len(c.t) >= min_frames]
            judge = _Rows.of(_thin(cands, SCORE_FRAMES))
    rows = _Rows.of(cands)
    # Refine: refit on everything assigned, then assign again. The matrix only decides which
    # frames pair; a thinned set of frames decides it as well as every frame (issue 10).
    for _ in range(2):
        s, t, w = _pairs_of(judge, _assign(matrix, judge, gate_m))[:3]
        if len(s) < 12:
            break
        matrix = robust_fit(s, t, w, ransac=0).matrix
    kept = _assign(matrix, rows, gate_m)
    if kept.sum() < max(1, min_frames):
        return None
    s, t, w, tt, j, body = _pairs_of(rows, kept)
    contributed = np.unique(rows.cand[kept])
    track_pairs = [(cands[k].source_track, cands[k].target_track) for k in contributed]
    order = np.lexsort((j, tt))  # by time, then joint
    pairs = PointPairs(
        source=s[order],
        target=t[order],
        weight=w[order],
        t=tt[order],
        joint=j[order].astype(np.intp),
        body=body[order].astype(np.intp),
    )
    return SensorPairing(source, target, pairs, int(kept.sum()), track_pairs, offset)


@dataclass(frozen=True)
class _OffsetFrames:
    """The frames the offset is estimated on: per target track, the source's joints at its
    capture times ``t``."""

    target_track: np.ndarray  # (m,)
    t: np.ndarray  # (m,)
    source: np.ndarray  # (m, 25, 3)
    source_conf: np.ndarray  # (m, 25)


def _offset_frames(rows: _Rows, matrix: np.ndarray, gate_m: float) -> _OffsetFrames | None:
    """About 600 of ``rows`` (candidates read at offset 0) paired under ``matrix``: every few
    of those kept."""
    kept = np.flatnonzero(_assign(matrix, rows, gate_m))
    if not len(kept):
        return None
    step = max(1, len(kept) // 600)
    # every step-th kept frame of each candidate, as each candidate's own subsample
    picked = [r[::step] for r in np.split(kept, np.flatnonzero(np.diff(rows.cand[kept])) + 1)]
    r = np.concatenate(picked)
    track = np.array([c.target_track for c in rows.cands])[rows.cand[r]]
    r = r[np.argsort(track, kind="stable")]  # grouped by target track, for _offset_step
    t = np.concatenate([c.t for c in rows.cands])[r]
    src_conf = np.concatenate([c.source_conf for c in rows.cands])[r]
    track = np.array([c.target_track for c in rows.cands])[rows.cand[r]]
    return _OffsetFrames(track, t, rows.source[r], src_conf)


def _offset_step(
    frames: _OffsetFrames, dst: list[Track], matrix: np.ndarray, offset_s: float, max_interp_gap_s: float
) -> tuple[np.ndarray, float, float] | None:
    """One step of the offset estimate: ``(refitted matrix, correction s, its standard error s)``.

    Reading the target ``ε`` seconds late shifts each joint by ``v·ε`` (``v`` its velocity), so
    the residual of a fit regresses on the velocity. Only the velocity's variation counts: a
    constant velocity is indistinguishable from a translation.
    """
    h = 1.0 / 30.0
    q, q_conf, vel = [], [], []
    bounds = np.flatnonzero(np.diff(frames.target_track)) + 1  # frames come grouped by track
    for sl in np.split(np.arange(len(frames.t)), bounds):  # each target track read once per step
        track = dst[int(frames.target_track[sl[0]])]
        at = frames.t[sl] + offset_s
        m = len(at)
        # the joints at the times and a frame either side (for the velocity), in one read
        gaps = np.concatenate([np.full(m, max_interp_gap_s), np.full(2 * m, max_interp_gap_s + 2 * h)])
        read, conf = track.at(np.concatenate([at, at + h, at - h]), gaps)
        q.append(read[:m])
        q_conf.append(conf[:m])
        vel.append((read[m : 2 * m] - read[2 * m :]) / (2 * h))
    qa, va = np.concatenate(q), np.concatenate(vel)
    w = frames.source_conf * np.concatenate(q_conf)
    ok = (w > 0) & _finite(frames.source) & _finite(qa) & _finite(va)
    # Every joint stays in place, weighted 0 where it does not count (and its NaNs made 0): a
    # zero weight adds nothing, and gathering the rest cost more than the maths (issue 10).
    p = np.nan_to_num(frames.source.reshape(-1, 3))
    qq = np.nan_to_num(qa.reshape(-1, 3), copy=False)
    v = np.nan_to_num(va.reshape(-1, 3), copy=False)
    w = np.where(ok, w, 0.0).ravel()
    w *= residuals(matrix, p, qq) < 0.1
    if np.count_nonzero(w) < 100:
        return None
    fitted = fit_model("rigid", p, qq, w)
    r = apply(fitted, p) - qq  # ≈ −v·ε + noise
    vc = v - (w @ v) / w.sum()
    # (Σ over pairs first, then over xyz: numpy is slow to reduce over three values)
    info = float((w @ np.square(vc)).sum())
    if info <= 0:
        return None
    eps = float((w @ (r * vc)).sum()) / info
    sigma2 = float((w @ np.square(r)).sum()) / w.sum() / 3.0
    return fitted, eps, float(np.sqrt(sigma2 / info))


@overload
def estimate_offset(
    src: list[Track],
    dst: list[Track],
    matrix: np.ndarray,
    *,
    max_offset_s: float = ...,
    max_interp_gap_s: float = ...,
    gate_m: float = ...,
    rows: _Rows | None = ...,
    with_matrix: Literal[False] = ...,
) -> float: ...
@overload
def estimate_offset(
    src: list[Track],
    dst: list[Track],
    matrix: np.ndarray,
    *,
    max_offset_s: float = ...,
    max_interp_gap_s: float = ...,
    gate_m: float = ...,
    rows: _Rows | None = ...,
    with_matrix: Literal[True],
) -> tuple[float, np.ndarray]: ...
def estimate_offset(
    src: list[Track],
    dst: list[Track],
    matrix: np.ndarray,
    *,
    max_offset_s: float = 0.04,
    max_interp_gap_s: float = 0.1,
    gate_m: float = 0.12,
    rows: _Rows | None = None,
    with_matrix: bool = False,
) -> float | tuple[float, np.ndarray]:
    """The constant clock offset between two sensors, seconds (``0.0`` unless it is clear).

    Sensors' clocks may differ by a few milliseconds; a moving body then looks displaced by
    velocity × offset, which biases the fit (walking in a circle, it is a rotation). The offset
    is found by regressing the fit's residuals on the joints' velocities (``_offset_step``),
    refitting in between until the step is below 0.2 ms or its standard error; it is kept when
    it exceeds three standard errors (a still body says nothing about time) and lies within
    ``max_offset_s``. The frames are paired once, under ``matrix`` (an offset within that bound
    moves a joint by centimetres, against a 12 cm gate), from ``rows`` (the candidates at offset
    0, e.g. thinned, when the caller has them) or else from the source captures on a grid; each
    step reads the target tracks again at the new offset. With ``with_matrix``, also the last
    refitted rigid matrix (the given one when there was none).
    """
    start = matrix
    offset, stderr = 0.0, np.inf
    if rows is None:  # the source captures on a grid that gives about 600 before the gate
        stride = max(1, sum(len(tr) for tr in src) // 600)
        rows = _Rows.of(_candidates(src, dst, max_interp_gap_s, 0.0, stride))
    frames = _offset_frames(rows, matrix, gate_m)
    # Velocities from smoothed tracks: a difference of raw noisy captures is mostly noise.
    # (only the tracks the frames read: the others are never looked at)
    used = set() if frames is None else set(np.unique(frames.target_track).tolist())
    dst_s = [tr.smoothed() if k in used else tr for k, tr in enumerate(dst)]
    for _ in range(8 if frames is not None else 0):
        assert frames is not None
        step = _offset_step(frames, dst_s, matrix, offset, max_interp_gap_s)
        if step is None:
            offset, matrix = 0.0, start
            break
        matrix, eps, stderr = step
        offset = float(np.clip(offset + eps, -max_offset_s, max_offset_s))
        if abs(eps) < max(2e-4, stderr):  # a correction within its own noise says no more
            break
    else:
        if frames is None:
            offset = 0.0
    found = offset if abs(offset) > 3.0 * stderr and abs(offset) < max_offset_s else 0.0
    return (found, matrix) if with_matrix else found
