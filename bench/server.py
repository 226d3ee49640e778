"""Server throughput, CPU and latency, as ratios against baselines measured in the same run
(issue 10's Targets table).

    python bench/server.py            # full run (a few minutes)
    python bench/server.py --quick
    python bench/server.py --baseline /tmp/base   # and a checkout of an earlier commit, in the same run
    python bench/server.py --only latency --mode synchronised --baseline /tmp/base   # the bursts case

Every target runs in its own process (bench/_relay.py) and is fed the same packets by this one:
8 clients × 6 users, each skeleton a 25-joint ``/jointCoordinates`` in a bundle stamped with its
capture time (SPEC §2).

1. Throughput: the highest input rate with no loss, bisected (each rate gets ``--tries`` tries;
   a try counts only if the sender achieved 97 % of the rate). The ceiling is a raw socket
   that also parses every packet with numpy. Kuatro passes only if it counted every message as
   good *and* a view registered with ``/registerView`` received every user at 90 % of the
   sensors' frame rate (the rate ÷ 48, up to ``VIEW_HZ`` = 120 Hz) — dropping output under
   load is loss.
2. CPU per input message at one common rate, from /proc/PID/stat (utime + stime of the target
   process over the run).
3. Latency at the realistic load, 8 sensors × 6 users × 30 fps = 1,440 msgs/s, each sensor's
   frame one bundle, sent staggered across the frame period or in synchronised bursts: from the
   *last* sensor's datagram of an instant leaving to the first view datagram that carries it,
   against a bare relay (a raw socket forwarding every datagram) in the same run. The view
   blocks in ``recv`` on its own thread, stamping each datagram as it arrives. The relay and
   Kuatro run in alternating blocks (each a fresh server, its first 15 instants left out), so
   that on a shared machine both see the same load; ``--phases`` also prints where the
   server's time goes in each data step (bench/_relay.py ``TimedServer``), and how many data
   steps took only part of an instant's skeletons (an instant split in two steps: its last
   sensor's frame waits for a whole step more, the usual cause of the p99 on a loaded machine).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _relay import JOINTS, joints_message, osc_bundle, osc_message  # noqa: E402

SENSORS, USERS, FPS = 8, 6, 30.0
# A view must get every user at the sensors' frame rate, up to this: the server's output cap
# of old (max_output_hz 120), four times a Kinect's 30 fps. The same bar for every version.
VIEW_HZ = 120.0
CLK_TCK = os.sysconf("SC_CLK_TCK")
MARK = SENSORS - 1  # joint index whose confidence carries the last sensor's frame number
#: The Kuatro targets and the tree each runs from: this one, and with ``--baseline TREE`` another
#: checkout (a commit before a change) measured in the same run.
TREES: dict[str, Path] = {"kuatro": HERE.parent}
#: latency: whether each body's skeleton comes with its two ``/handState`` (``--form client``)
FORM = {"client": False}


def cpu_s(pid: int) -> float:
    """utime + stime of a process, seconds (/proc/PID/stat fields 14 and 15)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


class Target:
    """One target process, serving one run at a time."""

    def __init__(self, kind: str, view_port: int | None = None, *, phases: bool = False) -> None:
        cmd = (
            [sys.executable, str(HERE / "_relay.py"), "kuatro" if kind in TREES else kind]
            + ([str(view_port)] if view_port else [])
            + (["--phases"] if phases else [])
        )
        env = dict(os.environ, PYTHONPATH=str(TREES.get(kind, HERE.parent)))
        self.kind = kind
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        assert self.proc.stdout is not None and self.proc.stdin is not None
        if self.proc.stdout.readline().strip() != "ready":
            raise RuntimeError(f"{kind}: target did not start")

    def begin(self) -> int:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write("run\n")
        self.proc.stdin.flush()
        return int(self.proc.stdout.readline())

    def end(self) -> dict[str, int]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write("stop\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait()


def bodies(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(scale=0.3, size=(USERS, 25, 3)) + np.array([[[u * 1.5, 1.0, 2.5]] for u in range(USERS)])


# ------------------------------------------------------------------ the view


def joint_users(data: bytes) -> list[tuple[int, float]]:
    """(user id, confidence of joint MARK) of each Server→View ``/jointCoordinates`` in a
    datagram (a message, or a bundle of them)."""
    if data.startswith(b"#bundle\x00"):
        out, at = [], 16
        while at + 4 <= len(data):
            size = struct.unpack_from(">i", data, at)[0]
            out += joint_users(data[at + 4 : at + 4 + size])
            at += 4 + size
        return out
    if not data.startswith(b"/jointCoordinates\x00"):
        return []
    tags_at = 20
    tags_end = data.index(b"\x00", tags_at)
    tags = data[tags_at + 1 : tags_end].decode()
    at = tags_at + ((tags_end - tags_at) // 4 + 1) * 4
    if tags.startswith("s"):  # a client's message, relayed: the client id first
        at = data.index(b"\x00", at)
        at += 4 - at % 4
        tags = tags[1:]
    user = struct.unpack_from(">i", data, at)[0]
    if tags != "i" + "sffff" * 25:
        return [(user, float("nan"))]
    at += 4
    conf = float("nan")
    for j, name in enumerate(JOINTS):
        at += (len(name) // 4 + 1) * 4
        if j == MARK:
            conf = struct.unpack_from(">f", data, at + 12)[0]
        at += 16
    return [(user, conf)]


class View:
    """A view socket that stamps each datagram as it arrives, on its own thread."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.got: list[tuple[float, bytes]] = []
        self.running = False
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self.got = []
        self.running = True
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        got, recv, clock = self.got, self.sock.recv, time.perf_counter
        while self.running:
            try:
                data = recv(65536)
            except TimeoutError:
                continue
            got.append((clock(), data))

    def stop(self) -> list[tuple[float, bytes]]:
        self.running = False
        assert self._thread is not None
        self._thread.join()
        return self.got


# ------------------------------------------------------------------ throughput


@dataclass
class Try:
    rate: float
    sent: int
    achieved: float
    counts: dict[str, int]
    cpu_s: float
    user_frames: dict[int, int] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def received(self) -> int:
        return self.counts["messages"] - self.counts.get("setup", 0)

    def lossless(self, kind: str) -> bool:
        if self.received < self.sent or self.counts.get("bad", 0):
            return False
        if kind not in TREES:
            return True
        # The view must have kept receiving every user at the sensors' rate (or the cap).
        need = 0.9 * self.seconds * min(self.rate / (SENSORS * USERS), VIEW_HZ)
        return len(self.user_frames) >= USERS and min(self.user_frames.values()) >= need

    @property
    def sender_ok(self) -> bool:
        return self.achieved >= 0.97 * self.rate


def register(kind: str, port: int, clients: list[socket.socket], view: View | None) -> int:
    """The registrations a target needs; returns how many messages they are."""
    if kind not in TREES:
        return 0
    for s, c in enumerate(clients):
        c.sendto(osc_message("/registerDevice", [f"k{s}", "bench"]), ("127.0.0.1", port))
    n = len(clients)
    if view is not None:
        view.sock.sendto(osc_message("/registerView", ["127.0.0.1", view.port]), ("127.0.0.1", port))
        n += 1
    time.sleep(0.2)
    return n


def feed(target: Target, rate: float, seconds: float, view: View | None) -> Try:
    """Send ``rate`` msgs/s for ``seconds``, one skeleton per datagram, round-robin over the
    8 × 6 tracks, paced in 1 ms batches (a sleep per datagram is far too coarse)."""
    port = target.begin()
    clients = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(SENSORS)]
    for c in clients:
        c.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
    if view is not None:
        view.start()
    setup = register(target.kind, port, clients, view)
    b = bodies()
    conf = np.ones(25)
    # Each track's message, bundled per send with a fresh timetag: the frame's capture time.
    msgs = [[joints_message(f"k{s}", u, b[u], conf) for u in range(USERS)] for s in range(SENSORS)]
    heads = [[struct.pack(">i", len(m)) + m for m in row] for row in msgs]
    addr = ("127.0.0.1", port)
    n = int(rate * seconds)
    cpu0 = cpu_s(target.proc.pid)
    t0 = time.perf_counter()
    wall0 = time.time()
    i = 0
    per = SENSORS * USERS
    sends = [c.sendto for c in clients]
    while i < n:
        now = time.perf_counter() - t0
        due = min(n, int(now * rate) + 1)
        while i < due:
            track = i % per
            s, u = divmod(track, USERS)
            t = wall0 + (i // per) * per / rate
            sec = int(t)
            tt = struct.pack(">II", sec + 2_208_988_800, int((t - sec) * 2**32))
            try:
                sends[s](b"#bundle\x00" + tt + heads[s][u], addr)
            except BlockingIOError:
                continue
            i += 1
        time.sleep(0.001)
    elapsed = time.perf_counter() - t0
    time.sleep(0.3)  # let the target drain
    cpu1 = cpu_s(target.proc.pid)
    user_frames: dict[int, int] = {}
    if view is not None:
        for _, data in view.stop():
            for user, _c in joint_users(data):
                user_frames[user] = user_frames.get(user, 0) + 1
    counts = target.end()
    counts["setup"] = setup
    for c in clients:
        c.close()
    return Try(rate, n, n / elapsed, counts, cpu1 - cpu0, user_frames, seconds)


def max_rate(kind: str, seconds: float, tries: int, lo: float = 2000.0, top: float = 640_000.0) -> tuple[float, str]:
    """The highest lossless rate, to within 5 %: doubling until a rate fails (every try), then
    bisecting. Returns the rate and a note (``sender-limited`` when the sender could not go
    faster than the target)."""
    view = View() if kind in TREES else None
    target = Target(kind)
    note = ""

    def passes(rate: float) -> bool | None:
        nonlocal note
        for _ in range(tries):
            t = feed(target, rate, seconds, view)
            if not t.sender_ok:
                note = f"sender-limited at {t.achieved:.0f} msgs/s"
                return None
            if t.lossless(kind):
                return True
        return False

    try:
        good, bad = 0.0, None
        rate = lo
        while rate <= top:
            ok = passes(rate)
            if ok is None:
                return good, note
            if not ok:
                bad = rate
                break
            good, rate = rate, rate * 2
        if bad is None:
            return good, "top of the range"
        while bad - good > 0.05 * bad:
            mid = (good + bad) / 2 if good else bad / 2
            ok = passes(mid)
            if ok is None:
                return good, note
            if ok:
                good = mid
            else:
                bad = mid
            if mid < lo / 4:
                break
        return good, note
    finally:
        target.close()


def cpu_per_message(kind: str, rate: float, seconds: float) -> float:
    """CPU seconds per input message at ``rate``, best of two runs (the other engineers' load
    only ever adds)."""
    view = View() if kind in TREES else None
    target = Target(kind)
    try:
        best = float("inf")
        for _ in range(2):
            t = feed(target, rate, seconds, view)
            best = min(best, t.cpu_s / max(t.received, 1))
        return best
    finally:
        target.close()


# ------------------------------------------------------------------ latency


def latency_run(target: Target, view: View, seconds: float, synchronised: bool) -> tuple[np.ndarray, dict]:
    """One run against ``target``: ms from the last sensor's datagram of each instant leaving
    to the first view datagram that carries its frame number (the confidence of joint MARK,
    which only the last sensor reports above 0.01; fusion keeps the best confidence), and the
    target's counts."""
    kind = target.kind
    port = target.begin()
    clients = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(SENSORS)]
    view.start()
    register(kind, port, clients, view)
    b = bodies(1)
    period = 1.0 / FPS
    sent_at: dict[int, float] = {}
    start = time.perf_counter()
    frame = 0
    addr = ("127.0.0.1", port)
    while time.perf_counter() - start < seconds:
        marker = frame % 900
        base = start + frame * period
        # Every sensor's bundle encoded before the first leaves, so that a burst is a burst.
        stamp = time.time()
        datagrams = []
        for s in range(SENSORS):
            conf = np.ones(25)
            conf[MARK] = (marker + 50) / 1000.0 if s == SENSORS - 1 else 0.01
            elements = []
            for u in range(USERS):
                elements.append(joints_message(f"k{s}", u, b[u], conf))
                if FORM["client"]:  # kuatro client's layout: each body's skeleton, then its hands
                    elements += [osc_message("/handState", [f"k{s}", u, hand, "open"]) for hand in ("left", "right")]
            datagrams.append(osc_bundle(stamp, elements))
        for s, data in enumerate(datagrams):
            when = base if synchronised else base + s * period / SENSORS
            delay = when - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            leaves = time.perf_counter()
            clients[s].sendto(data, addr)
        sent_at[frame] = leaves  # the last sensor's datagram
        frame += 1
        delay = start + frame * period - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    time.sleep(0.2)
    got = view.stop()
    counts = target.end()
    for c in clients:
        c.close()
    seen: dict[int, float] = {}
    for t, data in got:
        for user, c in joint_users(data):
            if user != 0 and kind in TREES:
                continue
            if not np.isfinite(c) or c < 0.04:
                continue
            marker = round(c * 1000) - 50
            seen.setdefault(marker, t)
    lat = []
    for k, t_sent in sent_at.items():
        if k < 15:  # warm-up: a fresh server and the first persons
            continue
        t = seen.get(k % 900)
        if t is not None and t >= t_sent - 1e-4 and t - t_sent < 0.5:
            lat.append(t - t_sent)
    return np.array(lat) * 1e3, counts


def latency(
    seconds: float, synchronised: bool, blocks: int, phases: bool = False
) -> tuple[dict[str, np.ndarray], list[dict]]:
    """The relay's and Kuatro's latencies (ms), measured in ``blocks`` alternating runs of
    ``seconds / blocks`` each (the one that goes first alternating too), so that both see the
    same load from the rest of the machine rather than one of them a quiet minute and the other
    a busy one. Returns both, and Kuatro's per-run phase timings (``--phases``)."""
    kinds = ("relay", *TREES)
    views = {kind: View() for kind in kinds}
    targets = {kind: Target(kind, views[kind].port if kind == "relay" else None, phases=phases) for kind in kinds}
    out: dict[str, list[np.ndarray]] = {kind: [] for kind in kinds}
    timings = []
    try:
        for block in range(blocks):
            for kind in kinds[block % len(kinds) :] + kinds[: block % len(kinds)]:  # each goes first in turn
                lat, counts = latency_run(targets[kind], views[kind], seconds / blocks, synchronised)
                out[kind].append(lat)
                if "phases" in counts and kind == "kuatro":
                    timings.append({**counts["phases"], "taken": counts["taken"]})
    finally:
        for target in targets.values():
            target.close()
    return {kind: np.concatenate(x) for kind, x in out.items()}, timings


# ------------------------------------------------------------------ main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--tries", type=int, default=2, help="tries per rate before it counts as lossy")
    ap.add_argument("--python-osc", action="store_true", help="also bisect python-osc's own server")
    ap.add_argument("--cpu-rate", type=float, default=20_000.0, help="the common rate for CPU per message")
    ap.add_argument("--only", choices=("throughput", "cpu", "latency"), action="append", help="run only these parts")
    ap.add_argument(
        "--phases", action="store_true", help="latency: also time the server's steps inside it, phase by phase"
    )
    ap.add_argument(
        "--mode",
        choices=("staggered", "synchronised"),
        action="append",
        help="latency: only these ways of sending an instant's frames (synchronised: the bursts case)",
    )
    ap.add_argument(
        "--latency-seconds", type=float, help="latency: seconds per mode and target (default 12, --quick 4)"
    )
    ap.add_argument("--blocks", type=int, help="latency: alternating runs per mode (default 4, --quick 2)")
    ap.add_argument("--baseline", type=Path, help="also measure the Kuatro of this checkout (a commit before a change)")
    ap.add_argument(
        "--form",
        choices=("skeletons", "client"),
        default="skeletons",
        help="latency: a sensor's bundle of skeletons, or kuatro client's (each skeleton, then its two /handState)",
    )
    args = ap.parse_args()
    FORM["client"] = args.form == "client"
    if args.baseline is not None:
        TREES["baseline"] = args.baseline.resolve()
    parts = set(args.only or ("throughput", "cpu", "latency"))
    seconds = 1.0 if args.quick else 2.0
    lat_seconds = args.latency_seconds or (4.0 if args.quick else 12.0)
    print(
        f"== throughput: 8 clients × 6 users, highest lossless rate ({args.tries} tries a rate, {seconds:g} s each) =="
    )
    rates: dict[str, float] = {}
    for kind in () if "throughput" not in parts else ("ceiling", *(("python-osc",) if args.python_osc else ()), *TREES):
        r, note = max_rate(kind, seconds, args.tries)
        rates[kind] = r
        print(
            f"{kind:>11}: {r:>8.0f} msgs/s  ({r / rates['ceiling']:.2f} × ceiling){'  ' + note if note else ''}",
            flush=True,
        )
    print(f"== CPU per input message at {args.cpu_rate:.0f} msgs/s (utime + stime from /proc) ==")
    cpu = {}
    for kind in ("ceiling", *TREES) if "cpu" in parts else ():
        cpu[kind] = cpu_per_message(kind, args.cpu_rate, max(seconds, 3.0))
        print(f"{kind:>11}: {cpu[kind] * 1e6:6.2f} µs/msg  ({cpu[kind] / cpu['ceiling']:.2f} × ceiling)", flush=True)
    blocks = args.blocks or (2 if args.quick else 4)
    print(
        f"== latency at {SENSORS} × {USERS} × {FPS:g} fps = {SENSORS * USERS * FPS:.0f} msgs/s: "
        "last sensor's datagram → view "
        f"(relay and kuatro alternating, {blocks} runs of {lat_seconds / blocks:g} s each) =="
    )
    lat: dict[tuple[str, bool], np.ndarray] = {}
    modes = [m == "synchronised" for m in args.mode or ("staggered", "synchronised")]
    for synchronised in modes if "latency" in parts else ():
        both, timings = latency(lat_seconds, synchronised, blocks, args.phases)
        mode = "synchronised" if synchronised else "staggered"
        for kind in ("relay", *TREES):
            x = lat[kind, synchronised] = both[kind]
            print(
                f"{kind:>11} {mode:>12}: p50 {np.percentile(x, 50):6.2f} ms  "
                f"p99 {np.percentile(x, 99):6.2f} ms  ({len(x)} instants)",
                flush=True,
            )
        for phase in timings[0] if timings else ():
            x = np.concatenate([t[phase] for t in timings])
            if phase == "taken":  # an instant's frames stepped in two steps or more (the tail's usual cause)
                print(
                    f"{'':>11} {'':>12}  {'split instants':>18}: {int((x < SENSORS * USERS).sum())} of "
                    f"{len(x)} data steps took part of an instant's {SENSORS * USERS} skeletons"
                )
                continue
            print(
                f"{'':>11} {'':>12}  {phase:>18}: p50 {np.percentile(x, 50):6.3f} ms  "
                f"p99 {np.percentile(x, 99):6.3f} ms  ({len(x)} steps)"
            )
    for name in TREES:
        print(f"== issue 10 targets (ratios in this run): {name} ({TREES[name]}) ==")
        if "throughput" in parts:
            share = rates[name] / max(rates["ceiling"], 1.0)
            print(
                f"lossless input, view fed:  {rates[name]:.0f} msgs/s = {share:.0%} of the ceiling's "
                f"{rates['ceiling']:.0f}  (target ≥ 60 %, ≥ 90 k where the ceiling allows)"
            )
        if "cpu" in parts:
            print(
                f"CPU per input message:     {cpu[name] * 1e6:.2f} µs = {cpu[name] / cpu['ceiling']:.2f} × "
                f"the ceiling's {cpu['ceiling'] * 1e6:.2f} µs  (target ≤ 3×)"
            )
        for synchronised, limit in ((m, 2.0 if m else 1.0) for m in modes) if "latency" in parts else ():
            k99, r99 = np.percentile(lat[name, synchronised], 99), np.percentile(lat["relay", synchronised], 99)
            mode = "synchronised" if synchronised else "staggered"
            print(
                f"latency p99 over relay, {mode:>12}: {k99 - r99:+.2f} ms ({k99:.2f} vs {r99:.2f} ms, "
                f"{k99 / max(r99, 1e-6):.1f}×)  (target ≤ {limit:g} ms)"
            )


if __name__ == "__main__":
    main()
