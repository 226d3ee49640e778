"""The monitor's cost to the fusion loop: per-frame time of the loop (deliver a frame's messages,
step the core, hand the frame to the views) without the monitor, with the monitor and nobody
watching, and with the monitor and open pages — in the same run, on the same data, the phases
interleaved so that a busy machine weighs on all of them alike.

The loop runs at the sensors' real rate (a three-sensor simulated take, 30 fps each, stepped at
60 Hz) so that the monitor publishes at its real rate too (10 snapshots a second of wall time);
only the loop's work is timed, not its sleep.

    python bench/monitor.py [--seconds 6] [--rounds 2] [--readers 1] [--chromium]

``--readers N`` opens N event streams (what a page reads); ``--chromium`` also opens the page
in Debian's headless Chromium (/usr/bin/chromium + /usr/bin/chromedriver), which then draws
every snapshot.
"""

from __future__ import annotations

import argparse
import http.client
import statistics
import tempfile
import threading
import time

from kuatro.fusion.core import FusionCore
from kuatro.plugins.views.monitor import MonitorView
from kuatro.sim import SimScene
from kuatro.sim.records import scene_records
from kuatro.viewhost import Show, ViewHost

STEP_HZ = 60.0


class Loop:
    def __init__(self, seconds_total: float) -> None:
        scene = SimScene.around(3, radius_m=3.0, dancers=2, seed=1)
        self.records = scene_records(scene, seconds_total + 1.0)
        self.core = FusionCore(scene.true_calibration())
        self.i = 0
        self.t = 0.0
        self.view_time: list[float] = []  # the host's share of each step (the monitor's work)

    def run(self, seconds: float, host: ViewHost | None) -> list[float]:
        """Step for ``seconds`` at STEP_HZ; returns the work time of each step (seconds)."""
        times = []
        period = 1.0 / STEP_HZ
        next_wall = time.perf_counter()
        for _ in range(int(seconds * STEP_HZ)):
            self.t += period
            t0 = time.perf_counter()
            while self.i < len(self.records) and self.records[self.i][0] <= self.t:
                stamp, address, args = self.records[self.i]
                self.i += 1
                self.core.receive(address, args, timetag=stamp, arrival_t=self.t)
            frame = self.core.step(self.t)
            if host is not None:
                t1 = time.perf_counter()
                host.update(frame)
                host.tick(self.t)
                self.view_time.append(time.perf_counter() - t1)
            times.append(time.perf_counter() - t0)
            next_wall += period
            delay = next_wall - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        return times


def reader(address: tuple[str, int], stop: threading.Event, counts: list[int]) -> None:
    """An event-stream reader, as the page's EventSource is."""
    conn = http.client.HTTPConnection(*address, timeout=60)
    conn.request("GET", "/events")
    response = conn.getresponse()
    while not stop.is_set():
        line = response.fp.readline()
        if not line:
            break
        if line.startswith(b"data: "):
            counts[0] += 1
    conn.close()


def open_chromium(url: str) -> object:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = "/usr/bin/chromium"
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tempfile.mkdtemp(prefix='kuatro-bench-')}",
    ):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)
    driver.get(url)
    return driver


def summary(name: str, times: list[float], base: list[float]) -> str:
    """The mean carries the monitor's cost (a snapshot every few frames); the median shows the
    ordinary frame."""
    median, mean = statistics.median(times), statistics.fmean(times)
    p99 = sorted(times)[int(0.99 * (len(times) - 1))]
    return (
        f"{name:<20} mean {mean * 1e3:6.3f} ms (x{mean / statistics.fmean(base):4.2f})  "
        f"median {median * 1e3:6.3f} ms (x{median / statistics.median(base):4.2f})  p99 {p99 * 1e3:6.3f} ms"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="per phase and round")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--readers", type=int, default=1, help="open event streams during the 'page' phase")
    ap.add_argument("--chromium", action="store_true", help="also open the page in headless Chromium")
    args = ap.parse_args()
    phases = ["without monitor", "monitor, no page", "monitor, page open"]
    # One loop per phase, each on the same take from the start, so that every phase steps the
    # same data in the same order; the rounds interleave them.
    total = args.seconds * args.rounds + 4.0
    loops = [Loop(total) for _ in phases]
    monitors = [None, MonitorView("127.0.0.1:0"), MonitorView("127.0.0.1:0")]
    hosts = [None] + [ViewHost([m], strict=True, show=Show(core=lp.core)) for m, lp in zip(monitors[1:], loops[1:])]
    for h in hosts[1:]:
        h.open()
    watched = monitors[2]
    address = watched.httpd.server_address[:2]
    results: dict[str, list[float]] = {p: [] for p in phases}
    delivered = [0]
    driver = None
    try:
        for lp, h in zip(loops, hosts):
            lp.run(1.0, h)  # warm up: people appear, numpy and the page's files are loaded
        for _ in range(args.rounds):
            # each phase: 2 s untimed (the page's phase needs them to connect), then timed
            loops[0].run(2.0, None)
            results[phases[0]] += loops[0].run(args.seconds, None)
            loops[1].run(2.0, hosts[1])
            results[phases[1]] += loops[1].run(args.seconds, hosts[1])
            stop = threading.Event()
            threads = [
                threading.Thread(target=reader, args=(address, stop, delivered), daemon=True)
                for _ in range(args.readers)
            ]
            for th in threads:
                th.start()
            if args.chromium:
                driver = open_chromium(f"http://{address[0]}:{address[1]}/")
            loops[2].run(2.0, hosts[2])  # not timed: the streams connect, Chromium finishes starting
            results[phases[2]] += loops[2].run(args.seconds, hosts[2])
            stop.set()
            if driver is not None:
                driver.quit()  # type: ignore[attr-defined]
                driver = None
    finally:
        if driver is not None:
            driver.quit()  # type: ignore[attr-defined]
        for h in hosts[1:]:
            h.close()
    base = results[phases[0]]
    print(
        f"fusion loop at {STEP_HZ:g} Hz, 3 simulated sensors, 2 dancers; {args.rounds} rounds of {args.seconds:g} s "
        f"per phase; page = {args.readers} event stream(s){' + headless Chromium' if args.chromium else ''}"
    )
    for p in phases:
        print(summary(p, results[p], base))
    own = loops[1].view_time + loops[2].view_time
    share = statistics.fmean(own) if own else 0.0
    print(
        f"the monitor's own work: mean {share * 1e3:.3f} ms a step "
        f"({share / statistics.fmean(base):.2f} of a step without it)"
    )
    print(
        f"snapshots published {monitors[1].published} + {monitors[2].published}, delivered to readers {delivered[0]}; "
        f"ratios against 'without monitor' in the same run"
    )


if __name__ == "__main__":
    main()
