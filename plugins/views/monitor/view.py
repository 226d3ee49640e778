"""The ``monitor`` view: the server's GUI (SPEC.md §8) as a view of the view host.

In the loop thread (``update``/``play``/``tick``) it keeps the newest fused frame and the last
seconds of every sensor's raw tracks, services the page's control requests (the fusion core is
not thread-safe, so only the loop touches it) and, at most ``hz`` times a second of wall time,
swaps in a new snapshot for the HTTP thread. Nothing the HTTP side does can block the loop: it
reads the newest snapshot, and a slow browser misses snapshots instead of queueing them.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kuatro.errors import ConfigError
from kuatro.faces import CoreFace
from kuatro.plugins.views.monitor.calibrate import CalibrationJob, Proposal
from kuatro.plugins.views.monitor.http import Hub, MonitorHttpServer, Request, start_server
from kuatro.plugins.views.monitor.recent import RecentTracks
from kuatro.plugins.views.monitor.state import WarningLog, build_state, static_state
from kuatro.plugins.views.monitor.timeline import LiveTimeline, plan_state, timeline_state
from kuatro.scene import SceneFrame
from kuatro.sound import SoundEvent
from kuatro.support.options import parse_argument_options
from kuatro.view import View
from kuatro.wire.address import parse_address

log = logging.getLogger("kuatro.plugins.views.monitor")

DEFAULT_SAVE = "calibration.yaml"


@dataclass(frozen=True)
class MonitorOptions:
    host: str = "127.0.0.1"
    port: int = 8080
    #: the installation's key (SPEC §9); required when ``host`` is beyond loopback
    key: str | None = None
    #: snapshots per second of wall time (SPEC §8 allows at most 10–20)
    hz: float = 10.0
    #: how many seconds of raw tracks are kept for "Calibrate from the last N seconds"
    history_s: float = 60.0
    #: a client with no frame for this long is ``gone`` (default: when the core drops its bodies)
    gone_s: float | None = None
    #: the calibration method of the Calibrate button
    method: str = "kabsch"
    #: where Accept writes the calibration (default: the file in use, else calibration.yaml)
    save: str | None = None
    #: how many seconds of the mappings' values the timeline shows (under ``kuatro perform``)
    timeline_s: float = 60.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.hz <= 20.0:
            raise ValueError(f"hz: between 1 and 20 snapshots a second, got {self.hz:g}")
        if not 5.0 <= self.history_s <= 600.0:
            raise ValueError(f"history_s: between 5 and 600 seconds, got {self.history_s:g}")
        if self.gone_s is not None and not 1.0 < self.gone_s <= 3600.0:
            raise ValueError(f"gone_s: more than 1 and at most 3600 seconds, got {self.gone_s:g}")
        if not 5.0 <= self.timeline_s <= 600.0:
            raise ValueError(f"timeline_s: between 5 and 600 seconds, got {self.timeline_s:g}")


class MonitorView(View):
    """``--monitor [HOST:]PORT`` or ``--view monitor:[HOST:]PORT[,key=...,hz=...]``."""

    name = "monitor"
    description = "the live web page of the server: clients, skeletons, views, the piece, calibration"
    Options = MonitorOptions
    accepts_sound = True  # to show the notes the piece plays
    accepts_scene = True

    def __init__(
        self,
        argument: str | None = None,
        options: dict[str, Any] | None = None,
        *,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(argument, options)
        self._monotonic = monotonic
        self.hub = Hub()
        self.httpd: MonitorHttpServer | None = None
        self.recent = RecentTracks(self.options.history_s)
        self.warnings = WarningLog()
        self.frame: SceneFrame | None = None
        self.notes: deque[Any] = deque(maxlen=8)
        self.now = 0.0
        self.job: CalibrationJob | None = None
        self._job_waiters: list[Request] = []
        self._job_taken = True
        self.proposal: Proposal | None = None
        self.saved: dict[str, Any] | None = None
        self._method: Any = None  # the calibration class of the Calibrate button, found at open
        self._static: dict[str, Any] = {}
        self._next_publish = -float("inf")
        self.published = 0
        self.timeline: LiveTimeline | None = None  # under kuatro perform: what the timeline panel draws
        self._plan: dict[str, Any] = {}
        self._unsubscribe: Callable[[], None] | None = None

    def _parse_argument(self, argument: str | None) -> dict[str, Any]:
        if not argument:
            return {}
        first, _, rest = argument.partition(",")
        if "=" in first:
            return parse_argument_options(argument)
        host, port = parse_address(first, what="--monitor")
        return {"host": host, "port": port, **parse_argument_options(rest)}

    # ------------------------------------------------------------------ lifecycle

    @property
    def url(self) -> str:
        assert self.httpd is not None
        host, port = self.httpd.server_address[:2]
        return f"http://{'[' + str(host) + ']' if ':' in str(host) else host}:{port}/"

    @property
    def save_path(self) -> Path:
        show = self.show
        return Path(self.options.save or (show.calibration_path if show and show.calibration_path else DEFAULT_SAVE))

    def open(self) -> None:
        if self.show is None:
            raise ConfigError("the monitor needs a host that gives it the show (kuatro server or perform)")
        o = self.options
        self._method = self._find_method()
        self.httpd = start_server(o.host, o.port, self.hub, key=o.key, max_seconds=o.history_s)
        logging.getLogger("kuatro").addHandler(self.warnings)
        self._static = static_state(self.show)
        performance = self.show.performance
        if performance is not None:
            self.timeline = LiveTimeline(o.timeline_s)
            self._plan = plan_state(performance)
            self._unsubscribe = performance.subscribe(self.timeline)
        self._publish(force=True)
        log.info("monitor on %s", self.url)

    def _find_method(self) -> type | None:
        """The calibration class named by ``method``, from the plugins the show's hook knows
        (the registration hook, as the registry calls it); None when the show has no hook."""
        hook = self.show.hook if self.show else None
        if hook is None:
            return None
        found: dict[str, type] = {}
        hook.register_calibrations(register=lambda cls: found.setdefault(getattr(cls, "name", ""), cls))
        if self.options.method not in found:
            known = ", ".join(sorted(n for n in found if n)) or "none"
            raise ConfigError(
                f"views.monitor.method: no calibration method {self.options.method!r} (installed: {known})"
            )
        return found[self.options.method]

    def close(self) -> None:
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        logging.getLogger("kuatro").removeHandler(self.warnings)
        self.hub.close()
        for request in self.hub.take_requests() + self._job_waiters:
            if not request.future.done():
                request.future.set_result((503, {"error": "the show has ended"}))
        self._job_waiters = []
        if self.httpd is not None:
            self.httpd.shutdown()
            self.httpd.server_close()
            self.httpd = None

    # ------------------------------------------------------------------ the loop's calls

    def _core_now(self, fallback: float) -> float:
        """Now on the core's timeline: the time of its last step, to which its arrivals and tracks
        belong. (The host hands views show time, which starts at zero; and the wall clock runs
        ahead of a loop that is late, which would make every sensor look silent.)"""
        core = self.show.core if self.show else None
        if core is not None and math.isfinite(core.last_step_t):
            return float(core.last_step_t)
        return fallback

    def _update(self, frame: SceneFrame) -> None:
        self.frame = frame
        self.now = self._core_now(frame.t)
        core = self.show.core if self.show else None
        if core is not None:
            self.recent.record(core.tracks, self.now)
        self._service()

    def _play(self, event: SoundEvent) -> None:
        if hasattr(event, "pitch"):
            self.notes.append(event)

    def _tick(self, t: float) -> None:
        self.now = max(self.now, self._core_now(t))
        self._service()

    def _service(self) -> None:
        answers: list[tuple[Request, tuple[int, dict[str, Any]]]] = []
        for request in self.hub.take_requests():
            if request.future.cancelled():
                continue
            try:
                answer = self._handle(request)
            except Exception as e:  # a control request must never take the loop down
                log.exception("monitor: %s failed", request.kind)
                answer = (500, {"error": f"{request.kind} failed: {e}"})
            if answer is not None:
                answers.append((request, answer))
        if self.job is not None and self.job.done.is_set() and not self._job_taken:
            self._job_taken = True  # its proposal waits for Accept even if nobody waited for it
            answer = self._job_answer(self.job)
            answers.extend((request, answer) for request in self._job_waiters)
            self._job_waiters = []
        # What a control changed is in the snapshot before its answer goes out.
        self._publish(force=bool(answers))
        for request, answer in answers:
            if not request.future.done():
                request.future.set_result(answer)

    # ------------------------------------------------------------------ control requests

    def _handle(self, request: Request) -> tuple[int, dict[str, Any]] | None:
        core = self.show.core if self.show else None
        if core is None:
            return 409, {"error": "this run has no fusion core to calibrate"}
        if request.kind == "calibrate":
            if self.job is not None and not self.job.done.is_set():
                return 409, {"error": "a calibration is already running"}
            if self._method is None:
                return 409, {"error": f"no calibration method {self.options.method!r} here: this run has no plugins"}
            seconds = request.payload["seconds"]
            obs = self.recent.observations(self.now - seconds)
            self.job = CalibrationJob(seconds)
            self._job_taken = False
            self.job.start(obs, copy.deepcopy(core.calibration), self._method)
            self._job_waiters.append(request)
            log.info(
                "monitor: calibrating from the last %g s of live data (%s)",
                seconds,
                ", ".join(f"{s} {obs.frames(s)} frames" for s in obs.sensors) or "nobody seen",
            )
            return None  # answered when the job is done
        if request.kind == "save":
            if self.proposal is None:
                return 409, {"error": "nothing to save: calibrate first"}
            path = self.save_path.resolve()
            try:
                self.proposal.calibration.save(path)
            except OSError as e:
                return 500, {"error": f"cannot write {path}: {e.strerror or e}"}
            core.set_calibration(self.proposal.calibration)  # live re-calibration, on or off, starts over against it
            self.saved = {"path": str(path), "t": time.time(), "sensors": self.proposal.sensors}
            self.proposal = None
            self._static = static_state(self.show)
            log.info("monitor: calibration accepted, saved %s; in use from the next frame", path)
            return 200, {"saved": str(path), "calibration": self._calibration_state()}
        if request.kind == "discard":
            if self.proposal is None:
                return 409, {"error": "nothing to discard"}
            self.proposal = None
            return 200, {"discarded": True}
        if request.kind == "recalibration":
            return 200, {"live_recalibration": self._set_live(core, request.payload["enabled"])}
        if request.kind == "accept-recalibration":
            sensor = request.payload["sensor"]
            try:
                core.accept_recalibration(sensor)
            except KeyError:
                return 409, {"error": f"no re-calibration is proposed for {sensor!r}"}
            except OSError as e:
                return 500, {"error": f"cannot write the calibration: {e.strerror or e}"}
            log.info("monitor: the proposed re-calibration of %s accepted", sensor)
            return 200, {"accepted": sensor, "calibration": self._calibration_state()}
        return 404, {"error": f"unknown request {request.kind}"}

    def _job_answer(self, job: CalibrationJob) -> tuple[int, dict[str, Any]]:
        if job.proposal is None:
            return 422, {"error": job.error or "calibration failed"}
        self.proposal = job.proposal
        return 200, job.proposal.to_json()

    def _set_live(self, core: CoreFace, enabled: bool) -> bool:
        """The page's switch: the core keeps its drift monitor while it is off."""
        if bool(enabled) != core.live_recalibration:
            core.live_recalibration = bool(enabled)
            log.info("monitor: live re-calibration %s", "on" if enabled else "off")
        return core.live_recalibration

    # ------------------------------------------------------------------ snapshots

    def _calibration_state(self) -> dict[str, Any]:
        core = self.show.core if self.show else None
        cal = core.calibration if core is not None else None
        sensors = {}
        if cal is not None:
            for cid, s in cal.sensors.items():
                sensors[cid] = {
                    "method": s.method,
                    "rms_m": None if s.rms_m is None else round(float(s.rms_m), 6),
                    "pairs": s.pairs,
                    "live": bool(s.extra.get("live", False)),
                }
        in_use = self.saved["path"] if self.saved else (self.show.calibration_path if self.show else None)
        return {
            "path": in_use,
            "save_path": str(self.save_path.resolve()),
            "reference": cal.reference if cal is not None else None,
            "stage": cal is not None and cal.stage is not None,
            "sensors": sensors,
            "method": self.options.method,
            "live_recalibration": core is not None and core.live_recalibration,
            "recalibrations": {}
            if core is None
            else {
                cid: {"before_rms_m": round(float(r.before_rms_m), 6), "after_rms_m": round(float(r.after_rms_m), 6)}
                for cid, r in core.recalibration_proposals.items()
            },
            "history_s": self.options.history_s,
            "job": None if self.job is None else self.job.to_json(),
            "proposal": None if self.proposal is None else self.proposal.to_json(),
            "saved": self.saved,
        }

    def _timeline_state(self) -> dict[str, Any] | None:
        """The timeline panel's data on performance time (None under ``kuatro server``)."""
        performance = self.show.performance if self.show else None
        if self.timeline is None or performance is None:
            return None
        return timeline_state(self.timeline, self._plan, float(performance.status.t))

    def _publish(self, force: bool = False) -> None:
        wall = self._monotonic()
        if not force and wall < self._next_publish:
            return
        self._next_publish = wall + 1.0 / self.options.hz
        show = self.show
        assert show is not None
        core = show.core
        gone_s = self.options.gone_s or (max(core.identity.grace_s, 5.0) if core is not None else 5.0)
        self.hub.publish(
            build_state(
                now=self.now,
                show=show,
                frame=self.frame,
                recent=self.recent,
                warnings=self.warnings,
                gone_s=gone_s,
                calibration=self._calibration_state(),
                notes=self.notes,
                static=self._static,
                timeline=self._timeline_state(),
            )
        )
        self.published += 1


__all__ = ["MonitorOptions", "MonitorView"]
