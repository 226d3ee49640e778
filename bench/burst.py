"""In-process CPU of the server's intake per synchronised burst (issue 19), as ratios in one run.

    python bench/burst.py                      # this checkout
    python bench/burst.py --baseline /tmp/base # and a checkout of an earlier commit, in the same run
    python bench/burst.py --gap-ms 30          # a show's pace: the server sleeps between instants

A burst is what 8 sensors send at one instant: each sensor's frame one bundle of 6 bodies, in
``kuatro client``'s layout (``wire.client.ClientEncoder``: each body's ``/jointCoordinates``,
then its left and right ``/handState``), or skeletons only (``--form skeletons``, bench/server.py's
form). Each tree runs in its own process (the same packets, built here with bench/_relay.py):
the datagrams go into a ``FusionServer``'s input as its socket reader puts them (into its buffer,
then a copy of it to ``_input.add``),
then ``_take_input`` hands them to the core, then the core steps. Thread CPU time
(``time.thread_time``) of the intake (add + take) and of the whole (with the step), per burst:
the median of ``--repeats`` rounds of ``--bursts`` bursts, the rounds of the trees alternating.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

_CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
sys.path.insert(1, sys.argv[2])
import numpy as np
from _relay import joints_message, osc_bundle
from kuatro.server.server import FusionServer
from kuatro.wire.osc import encode_message

form, bursts, gap = sys.argv[3], int(sys.argv[4]), float(sys.argv[5])
SENSORS, USERS = 8, 6
rng = np.random.default_rng(0)
body = rng.normal(scale=0.3, size=(USERS, 25, 3)) + np.array([[[u * 1.5, 1.0, 2.5]] for u in range(USERS)])
states = ("open", "closed", "lasso", "unknown")
from kuatro.fusion.core import FusionCore
srv = FusionServer(FusionCore(), ("127.0.0.1", 0))
senders = [f"127.0.0.1:{9000 + s}" for s in range(SENSORS)]
for s in range(SENSORS):
    srv._input.add(encode_message("/registerDevice", [f"k{s}", "bench"]), 0.0, senders[s])
srv._take_input()


def burst(frame):
    stamp = 1000.0 + frame / 30
    out = []
    for s in range(SENSORS):
        elements = []
        for u in range(USERS):
            elements.append(joints_message(f"k{s}", u, body[u] + 0.001 * frame, np.ones(25)))
            if form == "client":
                for hand in ("left", "right"):
                    elements.append(encode_message("/handState", [f"k{s}", u, hand, states[(frame + u) % 4]]))
        out.append(osc_bundle(stamp, elements))
    return stamp, out


frames = [burst(k) for k in range(bursts + 20)]
buf = bytearray(65536)
view = memoryview(buf)
intake, whole = [], []
clock = time.thread_time
for k, (stamp, datagrams) in enumerate(frames):
    arrival = stamp + 0.002
    if gap:
        time.sleep(gap)  # as a show's server sleeps between instants: its caches go cold
    t0 = clock()
    for s, data in enumerate(datagrams):
        # (as the socket reader takes each: into its buffer, then a copy of it, warm in the cache)
        size = len(data)
        buf[:size] = data
        srv._input.add(bytes(view[:size]), arrival, senders[s])
    srv._take_input()
    t1 = clock()
    srv.core.step(arrival + 0.0005)
    t2 = clock()
    if k >= 20:  # warm-up: the tracks and the persons made
        intake.append(t1 - t0)
        whole.append(t2 - t0)
bad = dict(srv.core.stats.bad)
assert not bad, bad
srv.close()
print(json.dumps({"intake": sum(intake) / len(intake), "whole": sum(whole) / len(whole)}))
"""


def measure(tree: Path, form: str, bursts: int, gap_s: float = 0.0) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(tree), str(HERE), form, str(bursts), str(gap_s)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, help="also measure the Kuatro of this checkout (a commit before a change)")
    ap.add_argument("--form", choices=("client", "skeletons"), default="client", help="the bundles' layout")
    ap.add_argument("--bursts", type=int, default=300, help="bursts per round")
    ap.add_argument("--repeats", type=int, default=5, help="rounds per tree, alternating")
    ap.add_argument(
        "--gap-ms",
        type=float,
        default=0.0,
        help="sleep this long before each burst (30: a show's instants, caches cold as on stage; default: back to back)",
    )
    args = ap.parse_args()
    trees = {"kuatro": HERE.parent}
    if args.baseline is not None:
        trees["baseline"] = args.baseline.resolve()
    got: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
    for _ in range(args.repeats):
        for name, tree in trees.items():
            got[name].append(measure(tree, args.form, args.bursts, args.gap_ms / 1e3))
    gap = f", {args.gap_ms:g} ms between bursts" if args.gap_ms else ""
    print(
        f"== 8 sensors × 6 bodies, {args.form} bundles{gap}: thread CPU per burst (median of {args.repeats} rounds) =="
    )
    med: dict[str, dict[str, float]] = {}
    for name in trees:
        med[name] = {part: sorted(r[part] for r in got[name])[len(got[name]) // 2] for part in ("intake", "whole")}
        intake, whole = med[name]["intake"] * 1e6, med[name]["whole"] * 1e6
        print(f"{name:>9}: intake {intake:7.1f} µs   with the step {whole:7.1f} µs")
    if "baseline" in med:
        for part in ("intake", "whole"):
            print(f"{part:>9}: {med['kuatro'][part] / med['baseline'][part]:.2f} × the baseline")


if __name__ == "__main__":
    main()
