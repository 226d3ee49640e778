"""The targets of bench/server.py, each in its own process, and the OSC bytes they are fed.

    python bench/_relay.py KIND [VIEW_PORT] [--phases]

KIND is ``ceiling`` (a raw socket that parses every packet with numpy: the floor for any Python
server), ``relay`` (a raw socket that forwards every datagram to the view untouched: the
latency baseline), ``python-osc`` (python-osc's own blocking server) or ``kuatro`` (the real
``FusionServer``, views registering with ``/registerView``).

The process serves one run per ``run`` line on stdin: it opens a fresh target on a free port,
prints the port, serves until the next line, then prints its counts as one JSON line. The
parent reads this process's CPU time from /proc between the two lines. One process serves many
runs so that start-up (imports, the compiled fusion) is paid once.

The packets are encoded here, independently of Kuatro's own encoder, so that the bench does not
measure Kuatro against itself.
"""

from __future__ import annotations

import json
import math
import socket
import struct
import sys
import threading

NTP_UNIX_OFFSET_S = 2_208_988_800
JOINTS = (
    "SpineBase",
    "SpineMid",
    "Neck",
    "Head",
    "ShoulderLeft",
    "ElbowLeft",
    "WristLeft",
    "HandLeft",
    "ShoulderRight",
    "ElbowRight",
    "WristRight",
    "HandRight",
    "HipLeft",
    "KneeLeft",
    "AnkleLeft",
    "FootLeft",
    "HipRight",
    "KneeRight",
    "AnkleRight",
    "FootRight",
    "SpineShoulder",
    "HandTipLeft",
    "ThumbLeft",
    "HandTipRight",
    "ThumbRight",
)


# ------------------------------------------------------------------ OSC bytes


def osc_string(s: str) -> bytes:
    b = s.encode() + b"\x00"
    return b + b"\x00" * (-len(b) % 4)


def osc_message(address: str, args: list[object]) -> bytes:
    tags, data = ",", []
    for a in args:
        if isinstance(a, str):
            tags += "s"
            data.append(osc_string(a))
        elif isinstance(a, int):
            tags += "i"
            data.append(struct.pack(">i", a))
        else:
            tags += "f"
            data.append(struct.pack(">f", float(a)))
    return osc_string(address) + osc_string(tags) + b"".join(data)


def ntp(t: float) -> bytes:
    seconds = int(t)
    return struct.pack(">II", seconds + NTP_UNIX_OFFSET_S, int((t - seconds) * 2**32) & 0xFFFFFFFF)


def osc_bundle(t: float, messages: list[bytes]) -> bytes:
    return b"#bundle\x00" + ntp(t) + b"".join(struct.pack(">i", len(m)) + m for m in messages)


def joints_message(client_id: str, user: int, xyz: object, conf: object) -> bytes:
    """A client's ``/jointCoordinates`` with all 25 joints (SPEC §2)."""
    args: list[object] = [client_id, user]
    for j, name in enumerate(JOINTS):
        args += [name, float(xyz[j][0]), float(xyz[j][1]), float(xyz[j][2]), float(conf[j])]  # type: ignore[index]
    return osc_message("/jointCoordinates", args)


# ------------------------------------------------------------------ targets

_BUNDLE = b"#bundle\x00"
_JOINTS_ADDRESS = osc_string("/jointCoordinates")


class Ceiling:
    """A raw socket that parses what it receives as cheaply as numpy allows: the header checked,
    client id, user and timetag read, the 25 × 4 big-endian floats gathered at offsets cached
    per packet layout and checked finite, the newest datagram of each track kept."""

    def __init__(self, sock: socket.socket) -> None:
        import numpy as np

        self.np = np
        self.sock = sock
        self.buf = bytearray(65536)
        self.view = memoryview(self.buf)
        self.layouts: dict[tuple[int, int], object] = {}
        self.tracks: dict[tuple[bytes, int], object] = {}
        self.messages = self.bad = 0

    def layout(self, n: int, at: int) -> object:
        """Word indices of the floats of a bundle of one 25-joint message whose arguments start
        at byte ``at`` (after the client id and user)."""
        np = self.np
        words, pos = [], at
        for name in JOINTS:
            pos += len(osc_string(name))
            words.append(np.arange(pos // 4, pos // 4 + 4))
            pos += 16
        if pos != n:
            return None
        return np.concatenate(words)

    def handle(self, n: int) -> None:
        np, buf = self.np, self.buf
        self.messages += 1
        if n < 48 or not buf.startswith(_BUNDLE) or not buf.startswith(_JOINTS_ADDRESS, 20):
            self.bad += 1
            return
        tag_at = 20 + len(_JOINTS_ADDRESS)
        id_at = tag_at + 132  # ",si" + "sffff" × 25, NUL, padded
        end = buf.find(b"\x00", id_at)
        at = id_at + ((end - id_at) // 4 + 1) * 4
        client = bytes(buf[id_at:end])
        user = int.from_bytes(buf[at : at + 4], "big")
        timetag = int.from_bytes(buf[8:16], "big")
        key = (n, at + 4)
        idx = self.layouts.get(key)
        if idx is None:
            idx = self.layouts[key] = self.layout(n, at + 4)
        if idx is None:
            self.bad += 1
            return
        values = np.frombuffer(buf, dtype=">f4", count=n // 4)[idx]  # type: ignore[index]
        if not math.isfinite(values.sum()):  # NaN or ±inf anywhere makes the sum so
            self.bad += 1
            return
        self.tracks[(client, user)] = (timetag, values)


def serve_raw(kind: str, view: tuple[str, int] | None, stop: threading.Event) -> dict[str, int]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    print(sock.getsockname()[1], flush=True)
    ceiling = Ceiling(sock) if kind == "ceiling" else None
    buf = bytearray(65536)
    n_msgs = 0
    while not stop.is_set():
        try:
            if ceiling is not None:
                ceiling.handle(sock.recv_into(ceiling.buf))
                continue
            n = sock.recv_into(buf)
        except TimeoutError:
            continue
        n_msgs += 1
        if view is not None:
            sock.sendto(buf[:n], view)
    sock.close()
    if ceiling is not None:
        return {"messages": ceiling.messages, "bad": ceiling.bad}
    return {"messages": n_msgs}


def serve_python_osc(stop: threading.Event) -> dict[str, int]:
    from pythonosc.dispatcher import Dispatcher
    from pythonosc.osc_server import BlockingOSCUDPServer

    count = [0]
    dispatcher = Dispatcher(strict_timing=False)

    def handler(address: str, *args: object) -> None:
        count[0] += 1

    dispatcher.set_default_handler(handler)
    server = BlockingOSCUDPServer(("127.0.0.1", 0), dispatcher)
    server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    server.timeout = 0.05
    print(server.server_address[1], flush=True)
    while not stop.is_set():
        server.handle_request()
    server.server_close()
    return {"messages": count[0]}


def timed_server_class() -> type:
    """``FusionServer`` with each data step timed phase by phase (``--phases``): handing the
    input to the core once the step is due (and, apart, while the server still waited for the
    instant's other sensors), the fusion step, encoding and sending, and the newest datagram's
    read to the frame sent. perf_counter around the real methods; nothing else changes."""
    from time import perf_counter

    from kuatro.server.server import FusionServer

    class TimedServer(FusionServer):
        def __init__(self, *args: object, **kwargs: object) -> None:
            super().__init__(*args, **kwargs)  # type: ignore[arg-type]
            self.phases: dict[str, list[float]] = {
                "input → core": [],
                "(earlier, waiting)": [],
                "fusion step": [],
                "encode + send": [],
                "last read → sent": [],
            }
            self._input_s = self._early_s = self._send_s = 0.0
            self._read_at = self._stepped_at = 0.0
            self.taken: list[int] = []  # skeletons each data step took in (an instant split: fewer)
            self._taken = 0  # skeletons taken in since the last step

        def _read(self, *args: object) -> int:
            n = super()._read(*args)  # type: ignore[arg-type]
            if n:
                self._read_at = perf_counter()
            return n

        def _take_input(self) -> int:
            early = self.clock.now() < self._due(1.0 / self.max_output_hz)  # while the step is not due yet
            t = perf_counter()
            taken = 0
            try:
                taken = super()._take_input()
                return taken
            finally:
                self._taken += taken
                if early:
                    self._early_s += perf_counter() - t
                else:
                    self._input_s += perf_counter() - t

        def send_frame(self, frame: object) -> None:
            t = perf_counter()
            super().send_frame(frame)  # type: ignore[arg-type]
            self._send_s = perf_counter() - t

        def step(self) -> object:
            data = self.trigger.has_data and self._read_at > self._stepped_at
            t = perf_counter()
            before = self._input_s
            frame = super().step()
            done = perf_counter()
            if data:
                self.taken.append(self._taken)
                in_step = self._input_s - before
                self.phases["input → core"].append(self._input_s * 1e3)
                self.phases["(earlier, waiting)"].append(self._early_s * 1e3)
                self.phases["fusion step"].append((done - t - in_step - self._send_s) * 1e3)
                self.phases["encode + send"].append(self._send_s * 1e3)
                self.phases["last read → sent"].append((done - self._read_at) * 1e3)
            self._input_s = self._early_s = 0.0
            self._taken = 0
            self._stepped_at = done
            return frame

    return TimedServer


class KuatroTarget:
    def __init__(self, phases: bool = False) -> None:
        from kuatro.fusion.core import FusionCore  # imported once: the compiled fusion loads here
        from kuatro.server.server import FusionServer

        FusionCore()
        self.phases = phases
        self.server_class = timed_server_class() if phases else FusionServer

    def serve(self, stop: threading.Event) -> dict[str, object]:
        from kuatro.fusion.core import FusionCore

        # One bundle per view per step, as an installation tuned for speed sets it (view_bundles).
        server = self.server_class(FusionCore(), ("127.0.0.1", 0), view_bundles=True)
        print(server.address[1], flush=True)
        threading.Thread(target=lambda: (stop.wait(), server.stop()), daemon=True).start()
        try:
            server.serve()
        finally:
            server.close()
        stats = server.core.stats
        out: dict[str, object] = {
            "messages": stats.messages,
            "bad": sum(stats.bad.values()),
            "frames_out": stats.frames_out,
        }
        if self.phases:
            out["phases"] = {k: v[15:] for k, v in server.phases.items()}  # past the warm-up
            out["taken"] = server.taken[15:]
        return out


def _stop_on_next_line(stop: threading.Event) -> None:
    sys.stdin.readline()
    stop.set()


def main() -> None:
    args = [a for a in sys.argv[1:] if a != "--phases"]
    kind = args[0]
    view = ("127.0.0.1", int(args[1])) if len(args) > 1 else None
    kuatro = KuatroTarget("--phases" in sys.argv) if kind == "kuatro" else None
    print("ready", flush=True)
    for line in sys.stdin:
        if line.strip() != "run":
            break
        stop = threading.Event()
        threading.Thread(target=_stop_on_next_line, args=(stop,), daemon=True).start()
        if kuatro is not None:
            out = kuatro.serve(stop)
        elif kind == "python-osc":
            out = serve_python_osc(stop)
        else:
            out = serve_raw(kind, view, stop)
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
