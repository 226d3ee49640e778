"""A live two-sensor show for the monitor's tests: a simulated take replayed into a FusionCore
behind a FusionServer, with the monitor hosted by a ViewHost, the loop in its own thread."""

from __future__ import annotations

import http.client
import json
import threading
import time
from typing import Any

from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.plugins.views.monitor import MonitorView
from kuatro.registry import load_plugins
from kuatro.server.server import FusionServer
from kuatro.sim import SimScene
from kuatro.sim.records import scene_records
from kuatro.viewhost import Show, ViewHost

FRAME_S = 1 / 30


class LiveShow:
    """Replays ``seconds`` of a simulated take (sensors ``sim0``, ``sim1``) into the core at
    ``speed`` times real time, stepping it at 30 Hz and hosting the monitor. The monitor's
    throttle runs on the take's clock, so what it publishes does not depend on the machine.

    ``stop_client`` makes a sensor fall silent from then on, as a killed client does."""

    def __init__(
        self,
        seconds: float = 40.0,
        *,
        speed: float = 4.0,
        seed: int = 3,
        monitor: str = "127.0.0.1:0",
        options: dict[str, Any] | None = None,
        tmp_path: Any = None,
    ) -> None:
        scene = SimScene.around(2, radius_m=2.5, dancers=1, seed=seed)
        self.records = scene_records(scene, seconds)
        self.core = FusionCore()
        self.clock = VirtualClock(0.0)  # the take's time: arrivals, steps and the monitor agree
        self.server: FusionServer | None = None
        self.t = 0.0
        opts = dict(options or {})
        if tmp_path is not None:
            opts.setdefault("save", str(tmp_path / "calibration.yaml"))
        self.monitor = MonitorView(monitor, opts, monotonic=lambda: self.t)
        # the plugins' hook: where the monitor finds the calibration method of its Calibrate button
        self.host = ViewHost([self.monitor], strict=True, show=Show(hook=load_plugins(entry_points=False).pm.hook))
        self.speed = speed
        self.silenced: set[str] = set()
        self.seconds = seconds
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.errors: list[BaseException] = []

    def __enter__(self) -> LiveShow:
        self.server = FusionServer(self.core, ("127.0.0.1", 0), clock=self.clock, host=self.host)  # opens the host
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(10)
        self.server.close()  # closes the host

    def _run(self) -> None:
        try:
            i, k = 0, 1
            while not self._stop.is_set():
                t = k * FRAME_S
                while i < len(self.records) and self.records[i][0] <= t:
                    stamp, address, args = self.records[i]
                    i += 1
                    if args and args[0] in self.silenced:
                        continue
                    self.core.receive(address, args, timetag=stamp, arrival_t=stamp, sender="127.0.0.1:9")
                self.clock.sleep_until(t)
                self.t = t
                self.server.step()  # the core's frame to every view, then a tick
                k += 1
                if t >= self.seconds:  # the take ended: time goes on, nothing arrives
                    self.records = []
                time.sleep(FRAME_S / self.speed)
        except BaseException as e:  # surfaced by the tests
            self.errors.append(e)
            raise

    @property
    def address(self) -> tuple[str, int]:
        assert self.monitor.httpd is not None
        return self.monitor.httpd.server_address[:2]

    def wait_until(self, t: float, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while self.t < t:
            if time.monotonic() > end or self.errors:
                raise AssertionError(f"the show did not reach t={t} (at {self.t}; errors {self.errors})")
            time.sleep(0.02)

    def request(
        self,
        method: str,
        path: str,
        body: Any = None,
        headers: dict[str, str] | None = None,
        raw: bytes | None = None,
        timeout: float = 120.0,
    ) -> tuple[int, Any]:
        conn = http.client.HTTPConnection(*self.address, timeout=timeout)
        try:
            data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
            hdrs = {"Content-Type": "application/json", **(headers or {})}
            conn.request(method, path, body=data, headers=hdrs)
            response = conn.getresponse()
            payload = response.read()
            ctype = response.getheader("Content-Type", "")
            return response.status, json.loads(payload) if "json" in ctype else payload
        finally:
            conn.close()
