"""What the lights cost per frame, against the fusion step of the same run.

    python bench/lights.py [--sensors 4] [--dancers 6] [--seconds 6] [--seed 1]

A simulated performance of ``dancers`` people seen by ``sensors`` sensors (30 frames a second)
goes through ``FusionCore.step``; every fused frame then drives the lights path on a virtual
clock: ``mappings`` (24 of them: each dancer's two hands' heights, their speed and contraction,
as dmx channels) → ``artnet`` view, and four full universes (4 × 512 channels) rewritten every
frame from the people's positions with ``Universes.set_many`` (one vectorised write per
universe). Packets go to a loopback socket nobody reads. Printed: median and p90 µs per frame
of each part, the ratio to the fusion step, and the packets per second each universe got.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from fusion import simulate  # noqa: E402
from kuatro.fusion.core import FusionCore  # noqa: E402
from kuatro.piece.mappings import MappingSpec, MappingView, build_mappings  # noqa: E402
from kuatro.piece.where import Where  # noqa: E402
from kuatro.plugins.views.lights.artnet import ArtNetView  # noqa: E402
from kuatro.viewhost import Show, ViewHost  # noqa: E402

UNIVERSES = 4


def mapping_specs(dancers: int) -> list[MappingSpec]:
    sources = [
        "height(HandLeft, who={w})",
        "height(HandRight, who={w})",
        "speed(HandRight, who={w})",
        "contraction(who={w})",
    ]
    specs = []
    for w in range(dancers):
        for k, text in enumerate(sources):
            channel = 1 + 4 * w + k
            specs.append(
                MappingSpec(
                    {"source": text.format(w=w), "range": [0.0, 2.0], "dmx": channel, "universe": 0},
                    Where("bench", channel),
                )
            )
    return specs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sensors", type=int, default=4)
    ap.add_argument("--dancers", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    scene, steps = simulate(args.sensors, args.dancers, args.seconds, args.seed)
    core = FusionCore(scene.true_calibration("sim0"))
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    port = sink.getsockname()[1]
    mapper = MappingView(build_mappings(mapping_specs(args.dancers)))
    lights = ArtNetView(f"target=127.0.0.1:{port},universes={'+'.join(str(u) for u in range(UNIVERSES))}")
    from kuatro.clock import VirtualClock

    host = ViewHost([mapper, lights], strict=True, show=Show(clock=VirtualClock(0.0)))
    mapper.emit = host.play
    times: dict[str, list[float]] = {"fusion step": [], "mappings → artnet": [], "4 full universes": []}
    with host:
        for u in range(UNIVERSES):
            lights.universes.add(u, 512)
        for t, messages, _ in steps:
            for address, a, timetag, arrival in messages:
                core.receive_message(address, a, timetag=timetag, arrival_t=arrival)
            t0 = time.perf_counter()
            frame = core.step(t)
            t1 = time.perf_counter()
            host.update(frame)
            t2 = time.perf_counter()
            # every channel of every universe from the people's joints: (people, 25, 3) → 2048 bytes
            flat = np.nan_to_num(frame.positions.reshape(-1)) * 60.0 + 128.0
            data = np.resize(flat, UNIVERSES * 512) if flat.size else np.zeros(UNIVERSES * 512)
            for u in range(UNIVERSES):
                lights.universes.set_many(u, 1, data[u * 512 : (u + 1) * 512])
            host.tick(t)
            t3 = time.perf_counter()
            if t > 1.0:
                times["fusion step"].append(t1 - t0)
                times["mappings → artnet"].append(t2 - t1)
                times["4 full universes"].append(t3 - t2)
    sink.close()
    duration = steps[-1][0] - steps[0][0]
    fusion = float(np.median(times["fusion step"]))
    print(
        f"{args.sensors} sensors × {args.dancers} dancers, {len(times['fusion step'])} frames at 30/s, "
        f"{len(mapper.controls)} mappings, {UNIVERSES} universes × 512"
    )
    print(f"| {'part':<18} | {'median µs':>9} | {'p90 µs':>7} | {'÷ fusion step':>13} |")
    print(f"|{'-' * 20}|{'-' * 11}|{'-' * 9}|{'-' * 15}|")
    for name, ts in times.items():
        m = float(np.median(ts))
        print(f"| {name:<18} | {m * 1e6:>9.0f} | {np.percentile(ts, 90) * 1e6:>7.0f} | {m / fusion:>13.2f} |")
    rates = {u: n / duration for u, n in sorted(lights.packets.items())}
    print(
        "packets/s per universe:",
        ", ".join(f"{u}: {r:.1f}" for u, r in rates.items()),
        f"(within 1…44: {all(1 <= r <= 44 for r in rates.values())})",
    )


if __name__ == "__main__":
    main()
