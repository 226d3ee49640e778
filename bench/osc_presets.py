"""Encoding cost of the ``osc`` view's presets per frame of 6 people, as ratios against the §2
encoder (``SceneEncoder``, the view's default) and against building the same messages one by
one with python-osc's ``OscMessageBuilder``, all measured in the same run.

    python bench/osc_presets.py [--frames 300]

Encoding only (no sockets): the figure says what a preset adds to a frame before the datagrams
go to the kernel.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pythonosc.osc_message_builder import OscMessageBuilder  # noqa: E402

from kuatro.plugins.views.osc import OscView  # noqa: E402
from kuatro.scene import SceneFrame  # noqa: E402
from kuatro.wire.scene import SceneEncoder  # noqa: E402

PRESETS = ("wekinator", "touchdesigner", "kinectv2-osc", "osceleton")


def frames(n: int, people: int = 6) -> list[SceneFrame]:
    rng = np.random.default_rng(0)
    base = rng.normal(size=(people, 25, 3))
    out = []
    for k in range(n):
        pos = base + 0.01 * k
        out.append(
            SceneFrame(
                t=k / 30,
                user_ids=np.arange(people),
                positions=pos,
                confidence=np.ones((people, 25)),
                hands=np.zeros((people, 2), dtype=np.int8),
                new_users=tuple(range(people)) if k == 0 else (),
                new_user_centres=((0.0, 0.0, 0.0),) * people if k == 0 else (),
            )
        )
    return out


def timed(encode, fs: list[SceneFrame]) -> tuple[float, int]:
    encode(fs[0])  # warm the caches (tables, layouts)
    t0 = time.perf_counter()
    count = 0
    for f in fs:
        count += len(encode(f))
    return (time.perf_counter() - t0) / len(fs), count // len(fs)


def python_osc_like(preset: str):
    """The same datagrams built one message at a time with python-osc (typed floats)."""
    view = OscView(f"127.0.0.1:9,preset={preset}")
    encoder = view._encoders[0]

    def encode(f: SceneFrame) -> list[bytes]:
        out = []
        for data in encoder.encode(f):
            from pythonosc.osc_message import OscMessage

            m = OscMessage(data)
            b = OscMessageBuilder(m.address)
            for v in m.params:
                b.add_arg(v, "f" if isinstance(v, float) else "i" if isinstance(v, int) else "s")
            out.append(b.build().dgram)
        return out

    return encode


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    args = ap.parse_args()
    fs = frames(args.frames)
    base_s, base_n = timed(SceneEncoder().encode, fs)
    print(f"6 people, {args.frames} frames; baseline: the §2 encoder {base_s * 1e6:.0f} µs/frame ({base_n} datagrams)")
    for preset in PRESETS:
        enc = OscView(f"127.0.0.1:9,preset={preset}")._encoders[0]
        s, n = timed(enc.encode, frames(args.frames))
        # python-osc's figure includes decoding Kuatro's bytes first; it is an upper bound of
        # what building them one by one costs, so only its order of magnitude matters.
        p, _ = timed(python_osc_like(preset), frames(min(args.frames, 60)))
        print(
            f"{preset:14s} {s * 1e6:7.0f} µs/frame  {n:4d} datagrams  {s / base_s:5.2f}× the §2 encoder  "
            f"(one by one via python-osc: {p / s:5.1f}× slower)"
        )


if __name__ == "__main__":
    main()
