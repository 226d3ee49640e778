"""Live re-calibration (the paper's closing idea, §3.4): the server keeps checking each sensor's
residual against the fused skeletons of the *other* sensors. When a sensor drifts away (bumped or
moved), it is flagged within a few seconds and weighted down so the fused output stays clean,
re-calibrated from the data seen since the drift began (robust kabsch), and the new calibration is
saved atomically. It must not fire on ordinary noise or when a person walks out of view: no
observations is not drift, so the state only moves when there is data.

The fusion server drives it::

    monitor = DriftMonitor(calibration, save_path=path)
    monitor.observe(t, client_id, sensor_positions, confidence, others_positions, others_confidence)
    w = monitor.weight(client_id)          # multiply the sensor's fusion weights by this
    for change in monitor.poll(t): ...     # matrices changed since the last poll

The refits never stall the server's step (issue 10: a robust fit of a 10 s window took tens of
milliseconds inside ``poll``): the step only copies the window; the fit runs on ``executor``
(a worker thread on stage) and its result is taken up by the first ``observe``/``poll`` at least
``publish_after_s`` later on the monitor's clock. That instant depends only on the data, never
on how fast the worker was (a late worker is waited for), so with any executor, an inline one
or a thread, the same input gives the same re-calibrations at the same times. The file is still
saved in the step, when a re-calibration is taken up: ``calibration_changed`` hands plugins a
path already written.
"""

from __future__ import annotations

import datetime
import logging
import sys
from collections import deque
from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kuatro.calibration.file import CalibrationSet, SensorCalibration
from kuatro.calibration.rigid import apply
from kuatro.calibration.robust import robust_fit
from kuatro.skeleton import JOINT_INDEX, JOINTS

log = logging.getLogger("kuatro.calibration")

#: ``recalibrate:`` in an installation file: never, a proposal to accept, or applied and saved.
RECALIBRATE_MODES = ("off", "propose", "on")

# Left ↔ right: a sensor that sees someone's back may report them mirrored for a second or so;
# that is a tracking error, not drift, so each frame is also scored with the sides swapped.
MIRROR = np.array(
    [JOINT_INDEX[n.replace("Left", "\0").replace("Right", "Left").replace("\0", "Right")] for n in JOINTS]
)


class InlineExecutor(Executor):
    """Runs each job at ``submit``, on the caller's thread (tests, benchmarks' baseline)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # handed to whoever takes the result, as a thread would
            future.set_exception(exc)
        return future


def worker_thread(*, switch_interval_s: float = 0.0005) -> ThreadPoolExecutor:
    """The executor the server gives the monitor: one worker thread, so fits run in the order
    they were submitted.

    It also lowers the interpreter's thread switch interval to ``switch_interval_s`` (never
    raises it): a fit is mostly short numpy calls, and with Python's default of 5 ms the step
    thread waited up to that long for the GIL at every call while a fit ran (bench/recalibration.py
    with 3 dancers: the worst monitor time per step 9 ms at 5 ms, 2.7 ms at 0.5 ms)."""
    if sys.getswitchinterval() > switch_interval_s:
        sys.setswitchinterval(switch_interval_s)
    return ThreadPoolExecutor(max_workers=1, thread_name_prefix="kuatro-refit")


@dataclass
class Recalibration:
    """A sensor's new matrix (``p_ref = matrix · [p_sensor, 1]``) and its residuals (median
    joint distance to the fused skeletons of the others, metres) before and after."""

    client_id: str
    matrix: np.ndarray
    before_rms_m: float
    after_rms_m: float


@dataclass
class _Sensor:
    """Rolling window and drift state of one sensor."""

    t: deque[float] = field(default_factory=deque)
    source: deque[np.ndarray] = field(default_factory=deque)  # (25, 3) sensor space
    target: deque[np.ndarray] = field(default_factory=deque)  # (25, 3) reference frame
    weight: deque[np.ndarray] = field(default_factory=deque)  # (25,)
    residual: deque[float] = field(default_factory=deque)  # per frame, under the current matrix
    levels: deque[float] = field(default_factory=lambda: deque(maxlen=120))  # smoothed, per check
    calm: deque[float] = field(default_factory=lambda: deque(maxlen=60))  # levels while not suspect
    baseline_m: float | None = None
    high_since: float | None = None  # first check above the threshold, not yet suspect
    suspect_since: float | None = None  # first check above the threshold
    last_refit_t: float = -np.inf
    recalibrations: int = 0
    onset: float | None = None  # since when the data shows the sensor's present pose
    next_refine: float | None = None  # when to refit again from the longer span since onset
    job: _Job | None = None  # a refit running on the executor


@dataclass(frozen=True)
class _Job:
    """A fit handed to the executor, and what deciding on its result needs."""

    kind: str  # "refit" or "refine"
    due_t: float  # taken up by the first observe/poll at or after this time
    onset: float
    frames: int
    threshold: float  # (refit) the level the new matrix must beat
    before: float  # (refit) the median residual since the onset under the old matrix
    future: Future[_Fitted | None]


@dataclass(frozen=True)
class _Fitted:
    """What a worker returns: the new matrix, its inliers, the median residual of the frames
    under it and under the matrix the sensor had."""

    matrix: np.ndarray
    inliers: int
    after: float
    before: float


def _masked_median(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per row of ``x (F, J)``, ``np.median`` of the entries where ``mask``; NaN where none."""
    ranked = np.sort(np.where(mask, x, np.inf), axis=1)
    n = mask.sum(axis=1)
    lo = np.take_along_axis(ranked, (np.maximum(n - 1, 0) // 2)[:, None], axis=1)[:, 0]
    hi = np.take_along_axis(ranked, (n // 2)[:, None], axis=1)[:, 0]
    out = (lo + hi) / 2
    out[n == 0] = np.nan
    return out


def frame_residuals(matrix: np.ndarray, src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per frame ``(F, 25, 3)``: median joint distance under ``matrix``, the lower of as reported
    and with left and right swapped (when at least 6 joints pair up mirrored)."""
    moved = apply(matrix, src)
    ok = w > 0
    plain = _masked_median(np.linalg.norm(moved - dst, axis=2), ok)
    mirrored = ok[:, MIRROR] & ok
    swapped = _masked_median(np.linalg.norm(moved[:, MIRROR] - dst, axis=2), mirrored)
    return np.where(mirrored.sum(axis=1) < 6, plain, np.minimum(plain, swapped))


def _robust_refit(
    src: np.ndarray, dst: np.ndarray, w: np.ndarray, current: np.ndarray, ransac: int, seed: int
) -> _Fitted:
    """The robust fit (``kuatro calibrate``'s kabsch: RANSAC over skeletons, trimmed refits) of
    frames ``(F, 25, 3)`` and their residuals under it and under ``current``. Runs on the
    executor: it reads only its arguments."""
    frame, joint = np.nonzero(w > 0)
    fit = robust_fit(
        src[frame, joint], dst[frame, joint], w[frame, joint], model="rigid", body=frame, ransac=ransac, seed=seed
    )
    after = float(np.median(frame_residuals(fit.matrix, src, dst, w)))
    before = float(np.median(frame_residuals(current, src, dst, w)))
    return _Fitted(fit.matrix, int(fit.inliers.sum()), after, before)


class DriftMonitor:
    """Watches each sensor's residual against the others' fused skeletons and re-calibrates a
    sensor that drifted. See the module docstring for how the server drives it.

    :param window_s: how much recent data each sensor keeps (the refit uses what came after the
        drift began, within this window).
    :param check_every_s: how often the smoothed residual is compared with the baseline.
    :param smooth_s: the smoothed residual is the median of per-frame residuals over this span.
    :param persist_s: how long the residual must stay high before a refit.
    :param factor, margin_m: the threshold is ``max(factor · baseline, baseline + margin_m)``;
        the baseline is the median smoothed residual of the last minute of calm checks. Two
        checks in a row above it make the sensor suspect (one may be a tracking hiccup).
    :param suspect_weight: ``weight()`` of a suspect sensor.
    :param min_joints: joints seen by both sides for a frame to count.
    :param min_gain: a refit is accepted only if it divides the residual by at least this much
        and brings it under the threshold.
    :param refine_every_s: after a re-calibration, refit this often from everything seen since
        the drift began (within ``window_s``), keeping the better matrix: the first refit has
        only ``persist_s`` of data (issue 10: it came back 2.5× worse than the first calibration).
    :param refine_gain: a refinement is kept when it lowers the residual by this fraction.
    :param ransac: hypotheses of the robust fit (the same fit as ``kuatro calibrate``'s kabsch).
    :param executor: where the fits run: ``None`` runs them inline, on the
        caller's thread (``InlineExecutor``); the server passes ``worker_thread()``.
    :param publish_after_s: a fit's result is taken up this long after it was started (monitor
        time), whatever the executor: the worker has that long before the step waits for it.
    :param mode: ``"on"``: a refit that passes is applied and saved; ``"propose"``: it is kept in
        ``proposals`` and logged, nothing changes until ``accept`` (the sensor stays weighted
        down meanwhile, so the fused output stays clean).
    :param min_pair_share: a refit needs at least this share of the joint pairs the sensor's
        calibration was fitted on (when the file says), and never fewer than ``min_pairs``
        (issue 18: a refit from 495 pairs replaced one from 16 596 and came out 28° off).
    :param now: the wall clock that names the copies kept of the file (``save_path``).
    """

    def __init__(
        self,
        calibration: CalibrationSet,
        *,
        save_path: Path | None = None,
        window_s: float = 10.0,
        check_every_s: float = 1.0,
        seed: int = 0,
        smooth_s: float = 1.0,
        persist_s: float = 2.0,
        warmup_s: float = 3.0,
        factor: float = 3.0,
        margin_m: float = 0.08,
        suspect_weight: float = 0.05,
        min_joints: int = 6,
        min_refit_s: float = 1.5,
        min_gain: float = 2.0,
        refine_every_s: float = 2.0,
        refine_gain: float = 0.05,
        ransac: int = 48,
        executor: Executor | None = None,
        publish_after_s: float = 0.25,
        mode: str = "on",
        min_pair_share: float = 0.1,
        min_pairs: int = 500,
        now: Callable[[], datetime.datetime] = lambda: datetime.datetime.now().astimezone(),
    ) -> None:
        if mode not in RECALIBRATE_MODES[1:]:
            raise ValueError(f"mode must be 'propose' or 'on', got {mode!r}")
        self.calibration = calibration
        self.mode = mode
        self.min_pair_share = min_pair_share
        self.min_pairs = min_pairs
        self.now = now
        self.proposals: dict[str, Recalibration] = {}
        self._proposed: dict[str, tuple[_Job, _Fitted]] = {}
        self.save_path = None if save_path is None else Path(save_path)
        self.window_s = window_s
        self.check_every_s = check_every_s
        self.seed = seed
        self.smooth_s = smooth_s
        self.persist_s = persist_s
        self.warmup_s = warmup_s
        self.factor = factor
        self.margin_m = margin_m
        self.suspect_weight = suspect_weight
        self.min_joints = min_joints
        self.min_refit_s = min_refit_s
        self.min_gain = min_gain
        self.refine_every_s = refine_every_s
        self.refine_gain = refine_gain
        self.ransac = ransac
        self.executor: Executor = InlineExecutor() if executor is None else executor
        self.publish_after_s = publish_after_s
        self._sensors: dict[str, _Sensor] = {}
        self._pending: list[Recalibration] = []
        self._next_check = -np.inf
        self._first_t: dict[str, float] = {}

    # ----------------------------------------------------------------- the server's side

    def observe(
        self,
        t: float,
        client_id: str,
        sensor_positions: np.ndarray,
        confidence: np.ndarray,
        others_positions: np.ndarray,
        others_confidence: np.ndarray,
    ) -> None:
        """One skeleton of ``client_id`` (its own space) beside the same person fused from the
        other sensors (reference frame). Frames with fewer than ``min_joints`` joints seen by
        both are ignored."""
        w = np.where(
            np.isfinite(sensor_positions).all(axis=1) & np.isfinite(others_positions).all(axis=1),
            np.asarray(confidence) * np.asarray(others_confidence),
            0.0,
        )
        if (w > 0).sum() < self.min_joints:
            self._maybe_check(t)
            return
        s = self._sensors.setdefault(client_id, _Sensor())
        self._first_t.setdefault(client_id, t)
        src = np.where(w[:, None] > 0, sensor_positions, 0.0)
        dst = np.where(w[:, None] > 0, others_positions, 0.0)
        s.t.append(float(t))
        s.source.append(src)
        s.target.append(dst)
        s.weight.append(w)
        s.residual.append(self._frame_residual(self.calibration.matrix(client_id), src, dst, w))
        while s.t and s.t[0] < t - self.window_s:
            s.t.popleft(), s.source.popleft(), s.target.popleft(), s.weight.popleft(), s.residual.popleft()
        self._maybe_check(t)

    def use(self, calibration: CalibrationSet) -> None:
        """Watch against ``calibration`` from now on (a new calibration was accepted): every
        sensor's window and baseline start over, since they were measured under the old one."""
        self.calibration = calibration
        self._sensors.clear()  # (with any fit still running: it was of the old calibration)
        self.proposals.clear()
        self._proposed.clear()
        self._first_t.clear()

    def weight(self, client_id: str) -> float:
        """1.0 normally; ``suspect_weight`` while the sensor is suspect."""
        s = self._sensors.get(client_id)
        return self.suspect_weight if s is not None and s.suspect_since is not None else 1.0

    def poll(self, t: float) -> list[Recalibration]:
        """The re-calibrations since the last poll (their matrices are already in the
        ``CalibrationSet``, and saved when ``save_path`` was given)."""
        self._maybe_check(t)
        out, self._pending = self._pending, []
        return out

    def wait(self) -> None:
        """Wait for the fits still running (at shutdown, in tests)."""
        futures_wait([s.job.future for s in self._sensors.values() if s.job is not None])

    def residual_m(self, client_id: str) -> float | None:
        """The latest smoothed residual of a sensor (median joint distance, metres)."""
        s = self._sensors.get(client_id)
        return s.levels[-1] if s is not None and s.levels else None

    def baseline_m(self, client_id: str) -> float | None:
        s = self._sensors.get(client_id)
        return None if s is None else s.baseline_m

    # ----------------------------------------------------------------- the checks

    @staticmethod
    def _frame_residual(matrix: np.ndarray, src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> float:
        """Median joint distance, the lower of as reported and with left and right swapped."""
        return float(frame_residuals(matrix, src[None], dst[None], w[None])[0])

    def threshold_m(self, baseline_m: float) -> float:
        return max(self.factor * baseline_m, baseline_m + self.margin_m)

    def _maybe_check(self, t: float) -> None:
        self._take_up(t)
        if t < self._next_check:
            return
        self._next_check = t + self.check_every_s
        for cid, s in self._sensors.items():
            self._check(t, cid, s)
        if self.publish_after_s <= 0:  # (due at once: decided in the same call, as inline fits were)
            self._take_up(t)

    def _check(self, t: float, cid: str, s: _Sensor) -> None:
        if s.next_refine is not None and t >= s.next_refine and s.suspect_since is None and s.job is None:
            self._refine(t, cid, s)
        times = np.fromiter(s.t, float, len(s.t))
        recent = times >= t - self.smooth_s
        if recent.sum() < 5:  # nobody in view of this sensor lately: nothing to judge
            return
        level = float(np.median(np.fromiter(s.residual, float, len(s.residual))[recent]))
        s.levels.append(level)
        if s.baseline_m is None:
            s.calm.append(level)
            if t - self._first_t[cid] >= self.warmup_s:
                s.baseline_m = float(np.median(s.calm))
            return
        threshold = self.threshold_m(s.baseline_m)
        if level <= threshold:
            if s.suspect_since is not None:
                log.info(
                    "sensor %s: residual back to %.1f cm (baseline %.1f cm); no longer suspect",
                    cid,
                    level * 100,
                    s.baseline_m * 100,
                )
            s.suspect_since = s.high_since = None
            if self._proposed.pop(cid, None) is not None:  # what it proposed no longer applies
                del self.proposals[cid]
                log.info("sensor %s: the proposed re-calibration is withdrawn", cid)
            # The baseline (median of the recent calm levels) follows slow changes, not jumps.
            s.calm.append(level)
            s.baseline_m = float(np.median(s.calm))
            return
        if s.suspect_since is None:
            if s.high_since is None:  # one high check may be a tracking hiccup: wait for another
                s.high_since = t
                return
            # The drift began at the first frame above the threshold, not at this check.
            res = np.fromiter(s.residual, float, len(s.residual))
            low = np.flatnonzero(res <= threshold)
            onset = times[low[-1] + 1] if len(low) and low[-1] + 1 < len(times) else times[0]
            s.suspect_since = float(min(onset, s.high_since))
            log.warning(
                "sensor %s: residual %.1f cm, above %.1f cm (baseline %.1f cm); weighting it down",
                cid,
                level * 100,
                threshold * 100,
                s.baseline_m * 100,
            )
            return
        if t - s.suspect_since >= self.persist_s and t - s.last_refit_t >= self.min_refit_s and s.job is None:
            if cid == self.calibration.reference and any(
                o.suspect_since is not None for c, o in self._sensors.items() if c != cid
            ):
                # Two sensors that disagree are both suspect, each against the other: the one
                # that defines the frame stays, the other is re-calibrated (then the reference's
                # residual comes back down by itself).
                return
            self._refit(t, cid, s, threshold)

    def _submit(self, t: float, kind: str, cid: str, s: _Sensor, since: float, *, threshold: float = np.inf) -> bool:
        """Copy what the sensor saw since ``since`` and start its robust fit on the executor;
        ``False`` when there are too few frames."""
        times = np.fromiter(s.t, float, len(s.t))
        use = times >= since
        if use.sum() < 15:
            return False
        idx = np.flatnonzero(use)
        src = np.stack([s.source[i] for i in idx])
        dst = np.stack([s.target[i] for i in idx])
        w = np.stack([s.weight[i] for i in idx])
        before = float(np.median(np.fromiter(s.residual, float, len(s.residual))[use]))
        future = self.executor.submit(
            _robust_refit, src, dst, w, self.calibration.matrix(cid).copy(), self.ransac, self.seed
        )
        s.job = _Job(kind, t + self.publish_after_s, since, len(idx), threshold, before, future)
        return True

    def _take_up(self, t: float) -> None:
        """Decide on every fit whose time has come (waiting for a worker that is late)."""
        for cid, s in list(self._sensors.items()):
            job = s.job
            if job is None or t < job.due_t:
                continue
            s.job = None
            fitted = job.future.result()  # a failed fit raises here, as it did inline
            if fitted is not None:
                (self._decide_refit if job.kind == "refit" else self._decide_refine)(cid, s, job, fitted)

    def _refit(self, t: float, cid: str, s: _Sensor, threshold: float) -> None:
        s.last_refit_t = t
        assert s.suspect_since is not None
        self._submit(t, "refit", cid, s, s.suspect_since, threshold=threshold)  # only what the moved sensor saw

    def _decide_refit(self, cid: str, s: _Sensor, job: _Job, fitted: _Fitted) -> None:
        before, after = job.before, fitted.after
        if s.suspect_since is None:  # back to normal meanwhile: nothing to re-calibrate
            return
        if not (after * self.min_gain <= before and after <= job.threshold):
            log.info(
                "sensor %s: refit from %d frames rejected (residual %.1f cm → %.1f cm)",
                cid,
                job.frames,
                before * 100,
                after * 100,
            )
            return
        needed = self.pairs_needed(cid)
        if fitted.inliers < needed:
            log.info(
                "sensor %s: refit rejected: %d joint pairs, at least %d needed (residual %.1f cm → %.1f cm)",
                cid,
                fitted.inliers,
                needed,
                before * 100,
                after * 100,
            )
            return
        if self.mode == "propose":
            first = cid not in self.proposals
            self._proposed[cid] = (job, fitted)
            self.proposals[cid] = Recalibration(cid, fitted.matrix.copy(), before, after)
            if first:
                log.warning(
                    "sensor %s moved: a re-calibration from %d joint pairs is proposed (residual %.1f cm → %.1f cm), "
                    "not applied (recalibrate: propose); the sensor is weighted down until it is accepted on the "
                    "monitor",
                    cid,
                    fitted.inliers,
                    before * 100,
                    after * 100,
                )
            return
        self._adopt(cid, s, job, fitted)

    def pairs_needed(self, client_id: str) -> int:
        """The joint pairs a refit of ``client_id`` needs: ``min_pair_share`` of those its
        calibration was fitted on, and at least ``min_pairs``."""
        entry = self.calibration.sensors.get(client_id)
        fitted_on = entry.pairs if entry is not None and entry.pairs else 0
        return max(self.min_pairs, int(np.ceil(self.min_pair_share * fitted_on)))

    def accept(self, client_id: str) -> Recalibration:
        """Apply the re-calibration proposed for ``client_id`` (mode ``"propose"``): as if the
        mode had been ``"on"`` when it was fitted. Raises ``KeyError`` when there is none."""
        job, fitted = self._proposed.pop(client_id)
        self.proposals.pop(client_id)
        s = self._sensors.setdefault(client_id, _Sensor())
        self._adopt(client_id, s, job, fitted)
        return self._pending[-1]

    def _adopt(self, cid: str, s: _Sensor, job: _Job, fitted: _Fitted) -> None:
        onset = job.onset
        s.onset, s.next_refine = onset, job.due_t - self.publish_after_s + self.refine_every_s
        s.suspect_since = s.high_since = None
        s.recalibrations += 1
        s.levels.clear()
        self._apply(
            cid, s, fitted.matrix, fitted.inliers, job.before, fitted.after, f"re-calibrated from {job.frames} frames"
        )
        # The others' references since the drift began were fused with this sensor's old
        # matrix: they say nothing about the others, so they go, and the others start calm.
        for other_id, other in self._sensors.items():
            if other_id == cid:
                continue
            other_times = np.fromiter(other.t, float, len(other.t))
            keep = other_times < onset
            for name in ("t", "source", "target", "weight", "residual"):
                values = getattr(other, name)
                setattr(other, name, deque(v for v, k in zip(values, keep) if k))
            other.suspect_since = other.high_since = None
            other.levels.clear()

    def _refine(self, t: float, cid: str, s: _Sensor) -> None:
        """Refit from the longer span since the drift began; keep the better matrix."""
        assert s.onset is not None
        times = np.fromiter(s.t, float, len(s.t))
        done = len(times) == 0 or times[0] >= s.onset or t - s.onset >= self.window_s
        s.next_refine = None if done else t + self.refine_every_s
        self._submit(t, "refine", cid, s, s.onset)

    def _decide_refine(self, cid: str, s: _Sensor, job: _Job, fitted: _Fitted) -> None:
        if s.suspect_since is not None:  # moved again meanwhile: the refit will see to it
            return
        before, after = fitted.before, fitted.after
        if after <= before * (1.0 - self.refine_gain):  # not for noise: each change is saved and announced
            self._apply(cid, s, fitted.matrix, fitted.inliers, before, after, f"refined from {job.frames} frames")

    def _apply(
        self, cid: str, s: _Sensor, matrix: np.ndarray, pairs: int, before: float, after: float, how: str
    ) -> None:
        """Make ``matrix`` the sensor's, re-score its window under it, save and report."""
        entry = self.calibration.sensors.get(cid)
        if entry is None:
            entry = self.calibration.sensors[cid] = SensorCalibration(matrix=self.calibration.matrix(cid))
        entry.matrix = matrix
        entry.method = "kabsch"
        entry.rms_m = after
        entry.pairs = pairs
        entry.via = []
        entry.extra = dict(entry.extra, live=True)
        if s.t:  # the window re-scored in one batch
            s.residual = deque(
                frame_residuals(matrix, np.stack(s.source), np.stack(s.target), np.stack(s.weight)).tolist()
            )
        self._pending.append(Recalibration(cid, matrix.copy(), before, after))
        where = ""
        if self.save_path is not None:
            # Written here, not on the executor: calibration_changed promises the file is
            # written when it is called (one atomic write per re-calibration, a few ms).
            kept = self.calibration.save(self.save_path, keep_previous=self.now())
            where = f"; saved {self.save_path}" + (f", the previous one kept as {kept}" if kept else "")
        log.warning("sensor %s moved: %s, residual %.1f cm → %.1f cm%s", cid, how, before * 100, after * 100, where)
