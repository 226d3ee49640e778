"""Shared fixtures: the real data of ../shared/data, loopback sockets."""

from __future__ import annotations

import importlib.util
import logging
import re
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


def shared_data(relative: str) -> Path:
    """A file of ../shared/data, or skip the test saying why. Only cross-checks against real
    recordings use it: a test of Kuatro's own behaviour makes its data (tests/kinect2_json.py,
    the simulator) so that it runs from a bare clone."""
    path = SHARED_DATA / relative
    if not path.exists():
        pytest.skip(
            f"cross-check against a real recording: {path} is absent (the real recordings live in "
            "../shared/data beside the checkout)"
        )
    return path


SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux; root may pass net.core.rmem_max


def write_doc_example(page: str, path: Path) -> Path:
    """The first ```python block of ``docs/PAGE``, saved at ``path`` as the page tells a reader."""
    code = re.findall(r"```python\n(.*?)```", (REPO / "docs" / page).read_text(), re.S)[0]
    path.write_text(code)
    return path


def import_file(path: Path) -> ModuleType:
    """The Python file at ``path`` imported as a module of its own (``STEM_doc_example``)."""
    spec = importlib.util.spec_from_file_location(f"{path.stem}_doc_example", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def deep_receive_buffer(sock: socket.socket, size: int = 64 << 20) -> None:
    """Give a test's receiving socket room for everything a ``--fast`` run sends at once.

    Under ``--fast`` a performance sends seconds of OSC in a burst; a reader thread starved of
    the CPU on a busy machine would otherwise lose datagrams in the kernel (the buffer counts a
    small datagram as about 1 KB, so the default cap of a few MB holds only a few thousand).
    Root (CI) may go past the cap; elsewhere the cap is what there is.
    """
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, size)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)


def wait_until_listening(proc: subprocess.Popen[str], what: str = "the server") -> str:
    """Read ``proc``'s stderr up to its "listening on" line and return that line. No time limit
    of its own: the first start after an install compiles the fusion kernel before it listens
    (tens of seconds on a loaded machine), and a guess of that time made these tests flaky. A
    process that exits first fails the test with its exit status and what it said."""
    assert proc.stderr is not None
    said: list[str] = []
    while "listening on" not in (line := proc.stderr.readline()):
        if not line:
            raise AssertionError(f"{what} exited ({proc.wait()}) before listening: {''.join(said)}")
        said.append(line)
    return line


#: Two joints of body 0 of client k1 as liblo's ``oscsend`` takes them: SpineBase at
#: (0.1, 0.9, 2.0) with confidence 1, Head at (0.1, 1.6, 2.0) with confidence 0.5.
LIBLO_JOINTS = (
    "/jointCoordinates",
    "sisffffsffff",
    "k1",
    "0",
    "SpineBase",
    "0.1",
    "0.9",
    "2.0",
    "1.0",
    "Head",
    "0.1",
    "1.6",
    "2.0",
    "0.5",
)


def oscsend(port: int, address: str, types: str, *args: str) -> None:
    """One message by liblo's ``oscsend`` to 127.0.0.1:PORT (from a new source port each time)."""
    subprocess.run(["oscsend", "127.0.0.1", str(port), address, types, *args], check=True)


def free_udp_port() -> int:
    """A loopback UDP port that was free a moment ago (for a peer that binds it itself)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_oscdump(port: int, out: Path) -> subprocess.Popen[bytes]:
    """liblo's ``oscdump -L PORT`` writing to the file ``out``, once it holds the port.

    Its output goes to a file, not a pipe: a pipe that nobody reads until the end fills after
    64 KB, oscdump blocks on it and stops reading its socket, and datagrams are lost.
    """
    with out.open("wb") as sink:  # the child holds its own descriptor of it
        dump = subprocess.Popen(["oscdump", "-L", str(port)], stdout=sink, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and dump.poll() is None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                return dump  # taken: oscdump is listening
        time.sleep(0.05)
    dump.kill()
    raise RuntimeError(f"oscdump did not start listening on port {port}")


def needs_fluidsynth() -> None:
    """Skip the calling test unless FluidSynth and a General MIDI soundfont are installed."""
    from kuatro.errors import KuatroError
    from kuatro.music import render as render_module

    if shutil.which("fluidsynth") is None:
        pytest.skip("fluidsynth is not installed (apt install fluidsynth)")
    try:
        render_module.find_soundfont()
    except KuatroError as e:
        pytest.skip(str(e))


def step_side_by_side(scene, cores, steps: int) -> Iterator[list]:
    """Every core fed the same simulated captures of ``scene`` and stepped together at 30 Hz:
    the list of their scene frames at each step ``k / 30`` for ``k`` in 1..steps-1."""
    from kuatro.clock import VirtualClock
    from kuatro.server.pipeline import TimeMerger
    from kuatro.sim import scene_sensors

    clock = VirtualClock(0.0)
    merger = TimeMerger([s.captures(clock) for s in scene_sensors(scene)])
    for k in range(1, steps):
        clock.sleep_until(k / 30)
        for capture in merger.pop_due(k / 30):
            for address, args in capture.messages:
                for core in cores:
                    core.receive(address, args, timetag=capture.timetag, arrival_t=capture.t)
        yield [core.step(k / 30) for core in cores]


class LogLines(logging.Handler):
    """Every log record as ``LEVEL message``, to compare what two runs said line by line."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(f"{record.levelname} {record.getMessage()}")


class UdpPeer:
    """A loopback UDP socket that collects OSC datagrams, as a view would."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.0)
        self.address = self.sock.getsockname()

    def messages(self, timeout: float = 0.0) -> list:
        from kuatro.wire.osc import decode_packet

        out = []
        self.sock.settimeout(timeout if timeout > 0 else 0.0)
        while True:
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, BlockingIOError):
                break
            out.extend(decode_packet(data))
            self.sock.settimeout(0.0)
        return out

    def close(self) -> None:
        self.sock.close()


class UdpListener:
    """A view on ``port`` that takes every datagram on a thread of its own, as it arrives
    (``received(data, now)``, now monotonic): for processes that send in their own time."""

    def __init__(self, port: int, *, buffer: int | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if buffer is not None:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, buffer)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def received(self, data: bytes, now: float) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, OSError):
                continue
            self.received(data, time.monotonic())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()


@pytest.fixture
def udp_peer():
    peer = UdpPeer()
    yield peer
    peer.close()
