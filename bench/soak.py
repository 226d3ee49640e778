"""Soak: the fusion server for a long run at 8 sensors × 6 users × 30 fps, with a hostile sender
beside it (issue 11, SPEC.md §9). Prints figures; asserts nothing.

    python bench/soak.py                 # 10 minutes
    python bench/soak.py --minutes 2

- The server (``FusionServer`` with an installation key, in this process) listens on loopback
  and sends the scene to two views (separate processes that count what they receive).
- The real sensors (one process): 8 clients, each registered with the key from 127.0.0.1, each
  sending one bundle of 6 skeletons per frame at 30 fps.
- The hostile sender (one process, from 127.0.0.2, and forged 127.0.0.9 sources when raw
  sockets are permitted): junk bytes, registrations without the key or with a wrong one, fake
  clients, data under the real clients' ids, 65,000-character ids, /registerView floods towards
  a third party, and 20 bodies per fake sensor, at ``--hostile-rate`` datagrams per second.

Figures: the server's RSS (from /proc) over time and its growth after the warm-up; per real
client the frames sent and the frames the server accepted (lost = sent − accepted); per view
the frames per second it received (median and lowest one-second window), against the sensors'
30 fps measured in the same run; the hostile datagrams sent and the bad input counted.

With restarts (issue 18: weeks unattended), the commands a builder runs, as processes:

    python bench/soak.py --minutes 10 --restart-every 120

``kuatro server`` (calibration, key, ``--view``), two ``kuatro client --sensor simulated`` on one
dancer, and a view (a socket in this process). Every ``--restart-every`` seconds one of them is
restarted in turn — the server (kill -9), one client (kill -9), the view (closed, reopened a
second later) — and the figures are, per restart, the seconds of output the view lost (from the
fault, or the view's reopening, to its next skeleton, less one normal frame gap), whether the
dancer's id was kept (client, view) or continued (server: a new id just past the old one), the
ghost seconds (one-second windows in which the view heard two ids that each had most of its
frames: one dancer is one id), and the server's RSS slope per run of the server.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import socket
import struct
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kuatro.fusion.core import FusionCore  # noqa: E402
from kuatro.server.server import FusionServer  # noqa: E402
from kuatro.testing.frames import standing_at  # noqa: E402
from kuatro.wire.osc import encode_bundle, encode_message  # noqa: E402
from kuatro.wire.protocol import client_joint_message  # noqa: E402

KEY = "soak-key"
SENSORS = 8
USERS = 6
FPS = 30.0


def rss_mb(pid: int | str = "self") -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def kernel_drops(port: int) -> int | None:
    """Datagrams the kernel dropped for a full receive buffer on the UDP socket bound to ``port``
    (the last column of /proc/net/udp)."""
    try:
        with open("/proc/net/udp") as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                if int(fields[1].split(":")[1], 16) == port:
                    return int(fields[-1])
    except (OSError, ValueError, IndexError):
        pass
    return None


# ----------------------------------------------------------------------------- processes


def real_sensors(port: int, seconds: float, out: mp.Queue) -> None:
    """8 clients × 6 bodies at 30 fps; puts {client: frames sent} when done."""
    socks = []
    for _ in range(SENSORS):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    to = ("127.0.0.1", port)
    ones = np.ones(25)
    sent = Counter()
    start = time.monotonic()
    frame = 0
    last_register = -1e9
    while True:
        t = start + frame / FPS
        now = time.monotonic()
        if t - start >= seconds:
            break
        if t > now:
            time.sleep(t - now)
        phase = frame / FPS * 0.3
        bodies = [standing_at(2.0 * np.cos(phase + u), 3.0 + 2.0 * np.sin(phase + u)) for u in range(USERS)]
        register = t - last_register >= 2.0
        if register:
            last_register = t
        for k, s in enumerate(socks):
            cid = f"k{k + 1}"
            elements = [encode_message("/registerDevice", [cid, "kinect2", KEY])] if register else []
            for u, body in enumerate(bodies):
                address, args = client_joint_message(cid, u, body, ones)
                elements.append(encode_message(address, list(args)))
            try:
                s.sendto(encode_bundle(time.time(), elements), to)
                sent[cid] += 1
            except OSError:
                pass
        frame += 1
    out.put(dict(sent))


def _spoofer():
    try:
        return socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW)
    except PermissionError:
        return None


def _forged(raw: socket.socket, source: str, port: int, payload: bytes) -> None:
    udp = struct.pack("!HHHH", 40000, port, 8 + len(payload), 0) + payload
    ip = struct.pack(
        "!BBHHHBBH4s4s",
        0x45,
        0,
        20 + len(udp),
        0,
        0,
        64,
        socket.IPPROTO_UDP,
        0,
        socket.inet_aton(source),
        socket.inet_aton("127.0.0.1"),
    )
    raw.sendto(ip + udp, ("127.0.0.1", 0))


def hostile(port: int, delay: float, seconds: float, rate: float, out: mp.Queue) -> None:
    """Everything a stranger on the network might send, from ``delay`` on; puts the datagrams
    sent by kind."""
    time.sleep(delay)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.2", 0))
    raw = _spoofer()
    to = ("127.0.0.1", port)
    rng = np.random.default_rng(11)
    body = standing_at(0.0, 2.0)
    ones = np.ones(25)

    def joint(cid: str, u: int) -> bytes:
        address, args = client_joint_message(cid, u, body, ones)
        return encode_message(address, list(args))

    kinds = [
        ("junk", lambda n: rng.bytes(int(rng.integers(1, 600)))),
        ("register-no-key", lambda n: encode_message("/registerDevice", [f"fake{n % 5000}", "kinect2"])),
        ("register-wrong-key", lambda n: encode_message("/registerDevice", [f"fake{n % 5000}", "kinect2", "guess"])),
        ("data-under-real-id", lambda n: joint(f"k{n % SENSORS + 1}", n % 64)),
        ("long-id", lambda n: encode_message("/registerDevice", ["x" * 65_000, "kinect2", KEY])),
        ("register-view-third-party", lambda n: encode_message("/registerView", ["127.0.0.3", 9000 + n % 1000])),
        ("many-bodies", lambda n: joint(f"fake{n % 64}", n % 20)),
        ("nan", lambda n: encode_message("/jointCoordinates", ["k1", 0, "Head", float("nan"), 0.0, 0.0, 1.0])),
    ]
    sent = Counter()
    start = time.monotonic()
    n = 0
    while time.monotonic() - start < seconds:
        due = start + n / rate
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        name, make = kinds[n % len(kinds)]
        data = make(n)
        try:
            if raw is not None and n % 10 == 0:  # a forged source too
                _forged(raw, "127.0.0.9", port, data[:1400])
                sent[name + " (forged 127.0.0.9)"] += 1
            else:
                s.sendto(data, to)
                sent[name] += 1
        except OSError:
            pass
        n += 1
    out.put(dict(sent))


def view(port_q: mp.Queue, stop: mp.Event, out: mp.Queue) -> None:
    """Counts /jointCoordinates per one-second window; puts the list of counts."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    s.bind(("127.0.0.1", 0))
    port_q.put(s.getsockname()[1])
    s.settimeout(0.2)
    windows: Counter[int] = Counter()
    start = None
    while not stop.is_set():
        try:
            data = s.recv(65536)
        except TimeoutError:
            continue
        if data.startswith(b"/jointCoordinates\x00"):
            now = time.monotonic()
            start = start if start is not None else now
            windows[int(now - start)] += 1
    out.put([windows[k] for k in range(max(windows) + 1)] if windows else [])


# ----------------------------------------------------------------------------------- run


class _View:
    """A view in this process: the arrival (monotonic) and user id of every skeleton."""

    def __init__(self, port: int) -> None:
        import threading

        from kuatro.wire.osc import decode_packet

        self.port, self.got, self._decode = port, [], decode_packet
        self._stop = threading.Event()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, OSError):
                continue
            now = time.monotonic()
            for m in self._decode(data):
                if m.address == "/jointCoordinates":
                    self.got.append((now, int(m.args[0])))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()


def restart_soak(minutes: float, every: float) -> None:
    """The restart soak (module doc): the real commands as processes, a fault every ``every`` s."""
    import subprocess
    import tempfile

    from kuatro.sim.sensor import SimulatedSensor

    def free_port() -> int:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    tmp = Path(tempfile.mkdtemp(prefix="kuatro-soak-"))
    # The commands as installed: pip compiles the bytecode at install. A tree without it (an
    # editable install under PYTHONDONTWRITEBYTECODE=1) compiles ~150 modules from source at
    # every start: 0.8 s of each server restart on this bench's machine, not Kuatro's own cost.
    import compileall

    root = Path(__file__).resolve().parents[1]
    for package in ("kuatro", "plugins"):
        compileall.compile_dir(root / package, quiet=1)
    calibration = tmp / "room.yaml"
    SimulatedSensor("sensors=2,index=0,dancers=1", seed=7).scene.true_calibration("sim0").save(calibration)
    port, view_port = free_port(), free_port()
    log_path = tmp / "server.log"
    start_at = time.time() + 3.0
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs: dict[str, subprocess.Popen] = {}

    def server() -> None:
        mark = log_path.read_text().count("listening on") if log_path.exists() else 0
        with open(log_path, "a") as err:
            procs["server"] = subprocess.Popen(
                [sys.executable, "-m", "kuatro", "server", "--listen", f"127.0.0.1:{port}", "--key", KEY]
                + ["--calibration", str(calibration), "--view", f"127.0.0.1:{view_port}"],
                stderr=err,
                env=env,
            )
        while log_path.read_text().count("listening on") <= mark:
            time.sleep(0.05)

    def client(i: int) -> None:
        procs[f"sim{i}"] = subprocess.Popen(
            [sys.executable, "-m", "kuatro", "client", "--server", f"127.0.0.1:{port}", "--key", KEY, "--seed", "7"]
            + ["--sensor", f"simulated:sensors=2,index={i},dancers=1,start={start_at}"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )

    def kill(name: str) -> None:
        procs[name].kill()
        procs[name].wait(10)

    def next_skeleton(view: _View, since: float, limit: float = 30.0) -> float:
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            after = [t for t, _ in view.got if t > since]
            if after:
                return after[0]
            time.sleep(0.02)
        return math.inf

    views = [_View(view_port)]
    rss: list[list[tuple[float, float]]] = [[]]
    events: list[dict] = []
    print(
        f"restart soak: {minutes:g} min, a restart every {every:g} s (server, a client, the view in turn); "
        f"files in {tmp}",
        flush=True,
    )
    try:
        server()
        client(0)
        client(1)
        t0 = time.monotonic()
        next_skeleton(views[-1], 0.0, 60.0)
        end = t0 + minutes * 60
        k = 0
        while time.monotonic() < end:
            due = t0 + (k + 1) * every
            while time.monotonic() < min(due, end):
                rss[-1].append((time.monotonic(), rss_mb(procs["server"].pid)))
                time.sleep(1.0)
            if time.monotonic() >= end:
                break
            what = ("server", "client", "view")[k % 3]
            view = views[-1]
            ids_before = {i for t, i in view.got if t > time.monotonic() - 1.0}
            fault = time.monotonic()
            if what == "server":
                kill("server")
                server()
                rss.append([])
            elif what == "client":
                kill("sim1")
                client(1)
            else:
                view.close()
                time.sleep(1.0)
                views.append(_View(view_port))
                fault = time.monotonic()  # the view's own reopening: from here it waits for the server's retry
            first = next_skeleton(views[-1], fault)
            time.sleep(3.0)
            ids_after = {i for t, i in views[-1].got if t > time.monotonic() - 1.0}
            events.append(
                {"what": what, "lost_s": max(0.0, first - fault - 1 / FPS), "before": ids_before, "after": ids_after}
            )
            e = events[-1]
            print(
                f"  restart {k + 1} ({what}): output lost {e['lost_s']:.2f} s; ids {sorted(ids_before)} -> "
                f"{sorted(ids_after)}",
                flush=True,
            )
            k += 1
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        for view in views:
            if not view._stop.is_set():
                view.close()
    # Ghost seconds: windows in which two ids each had at least a third of a second's frames.
    got = sorted(x for view in views for x in view.got)
    ghosts = 0
    if got:
        first_t, last_t = got[0][0], got[-1][0]
        counts: dict[int, Counter] = {}
        for t, pid in got:
            counts.setdefault(int(t - first_t), Counter())[pid] += 1
        ghosts = sum(1 for c in counts.values() if sum(n >= FPS / 3 for n in c.values()) >= 2)
        print(f"\nview heard {len(got)} skeletons over {last_t - first_t:.0f} s")
    for what in ("server", "client", "view"):
        lost = [e["lost_s"] for e in events if e["what"] == what]
        if lost:
            print(
                f"{what} restarts: {len(lost)}; output lost per restart: mean {np.mean(lost):.2f} s, max "
                f"{max(lost):.2f} s"
            )
    kept = [e["before"] == e["after"] and len(e["after"]) == 1 for e in events if e["what"] != "server"]
    cont = [
        len(e["after"]) == 1 and len(e["before"]) == 1 and 0 < min(e["after"]) - max(e["before"]) <= 17
        for e in events
        if e["what"] == "server"
    ]
    print(
        f"ids kept across client/view restarts: {sum(kept)} of {len(kept)}; "
        f"continued (+1..+17) across server restarts: {sum(cont)} of {len(cont)}"
    )
    print(f"ghost seconds (two ids, one dancer): {ghosts}")
    for i, run in enumerate(rss):
        if len(run) > 10:
            t, m = np.array(run).T
            print(
                f"server run {i + 1}: RSS {m[0]:.1f} -> {m[-1]:.1f} MB, slope {np.polyfit(t, m, 1)[0] * 60:+.2f} "
                "MB/min "
                f"over {t[-1] - t[0]:.0f} s"
            )
    log = log_path.read_text()
    for line in ("unreachable; retrying", "reachable again", "silent for 1 s", "now registered from", "people:"):
        print(f"server log lines with {line!r}: {log.count(line)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--hostile-rate", type=float, default=2000.0, help="hostile datagrams per second")
    parser.add_argument("--views", type=int, default=2)
    parser.add_argument(
        "--restart-every",
        type=float,
        metavar="SECONDS",
        help="the restart soak: the commands as processes (module doc)",
    )
    args = parser.parse_args()
    if args.restart_every:
        restart_soak(args.minutes, args.restart_every)
        return
    seconds = args.minutes * 60
    # The baseline: the same load without the hostile sender, first, in the same run (a shared
    # machine's own slowness is in both phases; the ratio is the hostile sender's effect).
    baseline_s = min(60.0, seconds / 4)
    ctx = mp.get_context("fork")
    results: mp.Queue = ctx.Queue()

    stop_views = ctx.Event()
    view_ports: mp.Queue = ctx.Queue()
    view_out: mp.Queue = ctx.Queue()
    views = [ctx.Process(target=view, args=(view_ports, stop_views, view_out)) for _ in range(args.views)]
    for p in views:
        p.start()
    targets = [("127.0.0.1", view_ports.get(timeout=30)) for _ in views]

    server = FusionServer(FusionCore(grace_s=1.0), ("127.0.0.1", 0), views=targets, key=KEY)
    port = server.address[1]
    sensors = ctx.Process(target=real_sensors, args=(port, seconds, results))
    enemy_out: mp.Queue = ctx.Queue()
    enemy = ctx.Process(target=hostile, args=(port, baseline_s, seconds - baseline_s, args.hostile_rate, enemy_out))
    print(
        f"soak: {args.minutes:g} min, {SENSORS} sensors x {USERS} users x {FPS:g} fps, hostile {args.hostile_rate:g} "
        "datagrams/s, "
        f"{args.views} views, server pid {os.getpid()}",
        flush=True,
    )
    sensors.start()
    enemy.start()
    samples: list[tuple[float, float]] = []
    start = time.monotonic()
    steps = 0
    at_boundary: dict[str, int] | None = None

    def count(frame) -> None:
        nonlocal steps
        steps += 1

    try:
        while sensors.is_alive() or enemy.is_alive():
            server.serve(
                duration_s=min(5.0, max(0.1, baseline_s - (time.monotonic() - start))) if at_boundary is None else 5.0,
                on_frame=count,
            )
            t = time.monotonic() - start
            if at_boundary is None and t >= baseline_s:
                at_boundary = {cid: c.frames for cid, c in server.core.clients.items()}
                boundary_t, boundary_steps = t, steps
            samples.append((t, rss_mb()))
            if len(samples) % 12 == 0:
                print(
                    f"  t={t:6.0f} s  RSS {samples[-1][1]:6.1f} MB  people {len(server.core.identity.persons)}  "
                    f"bad {sum(server.core.stats.bad.values())}",
                    flush=True,
                )
        server.serve(duration_s=1.0, on_frame=count)  # what is still in flight
    finally:
        sent = results.get(timeout=30)
        hostile_sent = enemy_out.get(timeout=30)
        sensors.join()
        enemy.join()
        time.sleep(0.5)
        stop_views.set()
        view_rates = [view_out.get(timeout=30) for _ in views]
        for p in views:
            p.join()
        stats = server.core.stats
        accepted = {cid: c.frames for cid, c in server.core.clients.items()}
        drops = kernel_drops(port)
        server.close()

    elapsed = time.monotonic() - start
    warm = [m for t, m in samples if t >= min(60.0, seconds / 5)]
    times = [t for t, _ in samples if t >= min(60.0, seconds / 5)]
    slope = float(np.polyfit(times, warm, 1)[0]) * 60 if len(warm) > 2 else float("nan")
    print(f"\nran {elapsed:.0f} s; server steps {steps} ({steps / elapsed:.1f}/s)")
    print(
        f"memory: RSS after warm-up {warm[0]:.1f} MB, max {max(warm):.1f} MB, end {warm[-1]:.1f} MB; "
        f"growth {warm[-1] - warm[0]:+.1f} MB ({slope:+.2f} MB/min by least squares)"
    )
    total_sent = sum(sent.values())
    accepted_total = sum(accepted.get(c, 0) for c in sent)
    print(
        f"real frames: sent {total_sent} bundles ({total_sent * USERS} skeletons); accepted {accepted_total} "
        "skeletons; "
        f"lost {total_sent * USERS - accepted_total} ({(1 - accepted_total / max(1, total_sent * USERS)) * 100:.3f} %)"
    )
    print(
        f"  of the skeletons not accepted, dropped as late (older than the body's newest): {stats.late}; "
        f"datagrams (real or hostile) the kernel dropped for a full receive buffer: {drops}"
    )
    assert at_boundary is not None
    expected_base = SENSORS * USERS * int(boundary_t * FPS)  # the sender keeps a fixed 30 fps schedule
    base_acc = sum(at_boundary.values())
    hostile_acc = accepted_total - base_acc
    expected_hostile = total_sent * USERS - expected_base
    print(
        f"  baseline phase ({boundary_t:.0f} s, no hostile sender): accepted {base_acc} of about {expected_base} "
        "skeletons "
        f"({base_acc / max(1, expected_base) * 100:.2f} %); server steps {boundary_steps / boundary_t:.1f}/s"
    )
    print(
        f"  hostile phase ({elapsed - boundary_t:.0f} s): accepted {hostile_acc} of about {expected_hostile} "
        f"({hostile_acc / max(1, expected_hostile) * 100:.2f} %); server steps "
        f"{(steps - boundary_steps) / (elapsed - boundary_t):.1f}/s"
    )
    for cid in sorted(sent):
        print(f"  {cid}: sent {sent[cid]} frames, accepted {accepted.get(cid, 0) / USERS:.0f}")
    sensor_rate = total_sent / SENSORS / seconds
    b = int(boundary_t)
    for i, windows in enumerate(view_rates):
        fps = np.array(windows, dtype=float) / USERS
        base, rest = fps[3 : b - 1], fps[b + 2 : int(seconds) - 2]  # not the edges of the phases
        if len(base) and len(rest):
            print(
                f"view {i + 1}: frames/s baseline median {np.median(base):.1f} (lowest 1-s window {base.min():.1f}); "
                f"hostile median {np.median(rest):.1f} (lowest {rest.min():.1f}); "
                f"hostile/baseline {np.median(rest) / np.median(base):.2f}; median/sensor rate ({sensor_rate:.1f}/s) "
                f"{np.median(base) / sensor_rate:.2f} and {np.median(rest) / sensor_rate:.2f}"
            )
        else:
            print(f"view {i + 1}: too few windows ({len(fps)})")
    print(
        f"hostile datagrams sent: {sum(hostile_sent.values())} "
        f"({', '.join(f'{k} {v}' for k, v in sorted(hostile_sent.items()))})"
    )
    print(
        f"bad input counted: {sum(stats.bad.values())} ({', '.join(f'{k} {v}' for k, v in sorted(stats.bad.items()))})"
    )
    print(f"clients registered at the end: {sorted(accepted)}")


if __name__ == "__main__":
    main()
