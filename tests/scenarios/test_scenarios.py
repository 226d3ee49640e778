"""The installation builder's scenarios (issue 18), with the real commands as processes on
loopback: ``kuatro server`` with a calibration and a key, two ``kuatro client --sensor
simulated`` watching one dancer, and a view (a socket here). Each fault is made as a builder
meets it (kill -9, SIGSTOP/SIGCONT, restarts, a view started after the server, a second client
with the same id) and the test asserts what the builder expects: output resumes within 3 s,
ids continue, no ghost (one dancer: one id), one log line per event. No fixed sleeps: every wait
is for a condition, with a deadline."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from conftest import UdpListener, free_udp_port
from kuatro.sim.sensor import SimulatedSensor
from kuatro.wire.osc import decode_packet, encode_message

pytestmark = pytest.mark.slow

KEY = "gallery-key"
SEED = 7
MINIMAL = Path(__file__).resolve().parents[2] / "examples" / "minimal_piece.py"


class Collector(UdpListener):
    """A view: every message received, with its arrival (monotonic)."""

    def __init__(self, port: int) -> None:
        self.got: list[tuple[float, object]] = []
        super().__init__(port)

    def received(self, data: bytes, now: float) -> None:
        self.got.extend((now, m) for m in decode_packet(data))

    def joints_since(self, t: float) -> list[tuple[float, int]]:
        return [(at, m.args[0]) for at, m in list(self.got) if at >= t and m.address == "/jointCoordinates"]


def wait_for(condition, timeout: float, what: str) -> float:
    """Poll ``condition`` until true; returns when (monotonic). Fails with ``what`` at the deadline."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout:g} s: {what}"
        time.sleep(0.05)
    return time.monotonic()


class Show:
    """One installation on loopback: its files, its processes, its view."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.port = free_udp_port()
        self.view_port = free_udp_port()
        self.calibration = tmp / "room.yaml"
        SimulatedSensor("sensors=2,index=0,dancers=1", seed=SEED).scene.true_calibration("sim0").save(self.calibration)
        self.start = time.time() + 2.0  # the scene's time 0, the same for every client (and restart)
        self.log = tmp / "server.log"
        self.server_proc: subprocess.Popen | None = None
        self.clients: dict[str, subprocess.Popen] = {}
        self.view: Collector | None = None
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    def server(self, *extra: str) -> None:
        mark = self.log.read_text().count("listening on") if self.log.exists() else 0
        with open(self.log, "a") as err:
            self.server_proc = subprocess.Popen(
                [sys.executable, "-m", "kuatro", "server", "--listen", f"127.0.0.1:{self.port}"]
                + ["--calibration", str(self.calibration), "--key", KEY, "--view", f"127.0.0.1:{self.view_port}"]
                + list(extra),
                stderr=err,
                env=self.env,
            )
        wait_for(lambda: self.text().count("listening on") > mark, 120, "the server listens")

    def client(self, index: int, name: str | None = None, client_id: str | None = None) -> None:
        argv = [sys.executable, "-m", "kuatro", "client", "--server", f"127.0.0.1:{self.port}", "--key", KEY]
        argv += ["--sensor", f"simulated:sensors=2,index={index},dancers=1,start={self.start}", "--seed", str(SEED)]
        if client_id is not None:
            argv += ["--id", client_id]
        name = name or f"sim{index}"
        with open(self.tmp / f"client-{name}.log", "a") as err:
            self.clients[name] = subprocess.Popen(argv, stderr=err, stdout=subprocess.DEVNULL, env=self.env)

    def client_log(self, name: str) -> str:
        path = self.tmp / f"client-{name}.log"
        return path.read_text() if path.exists() else ""

    def open_view(self) -> Collector:
        self.view = Collector(self.view_port)
        return self.view

    def text(self) -> str:
        return self.log.read_text() if self.log.exists() else ""

    def count(self, line: str) -> int:
        return self.text().count(line)

    def streaming(self, since: float) -> float:
        """When the view got a skeleton after ``since`` (waits up to 3 s: the builder's limit)."""
        assert self.view is not None
        return wait_for(lambda: self.view.joints_since(since), 3.0, "output resumes")

    def people(self, seconds: float = 1.0) -> set[int]:
        """The ids the view heard in the last ``seconds``."""
        assert self.view is not None
        return {pid for _, pid in self.view.joints_since(time.monotonic() - seconds)}

    def one_dancer(self, within: float = 3.0) -> None:
        wait_for(lambda: len(self.people()) == 1, within, f"one id for the one dancer (heard {self.people()})")

    def kill_server(self, sig: int = signal.SIGKILL) -> None:
        assert self.server_proc is not None
        self.server_proc.send_signal(sig)
        self.server_proc.wait(10)

    def close(self) -> None:
        for proc in [*self.clients.values(), self.server_proc]:
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.kill()
                proc.wait(10)
        if self.view is not None:
            self.view.close()


@pytest.fixture
def show(tmp_path: Path):
    s = Show(tmp_path)
    yield s
    s.close()


def both_seen(show: Show) -> None:
    """Both clients registered, and the view hears the dancer as one person."""
    for cid in ("sim0", "sim1"):
        wait_for(lambda cid=cid: f"client '{cid}' ('simulated') registered" in show.text(), 30, f"{cid} registers")
    wait_for(lambda: show.view.joints_since(0), 30, "the first skeletons reach the view")
    show.one_dancer(10)


def running(show: Show) -> None:
    """Server, both clients, the view: the dancer is seen as one person."""
    show.open_view()
    show.server()
    show.client(0)
    show.client(1)
    both_seen(show)
    settled = time.monotonic()
    wait_for(lambda: time.monotonic() - settled > 1.0, 2, "a second of the show")


def test_server_restart_output_resumes_ids_continue(show: Show):
    running(show)
    before = max(show.people(2.0))
    show.kill_server()
    killed = time.monotonic()
    show.server()
    listening = time.monotonic()
    resumed = show.streaming(killed)
    show.one_dancer()
    after = min(show.people())
    assert before < after <= before + 17  # ids continue: no repeat, no jump of 4096
    assert resumed - listening < 3.0  # the clients re-register by themselves within 2 s
    for cid in ("sim0", "sim1"):  # each run, once
        wait_for(
            lambda cid=cid: show.count(f"client '{cid}' ('simulated') registered") == 2, 3, f"{cid} registers again"
        )
    # Each client saw the server go and come back, and said so once each way: meanwhile every
    # frame it sent registered it, so the new server knew it from its first frame.
    server = f"server 127.0.0.1:{show.port}"
    for cid in ("sim0", "sim1"):
        wait_for(lambda cid=cid: f"{server} reachable again" in show.client_log(cid), 3, f"{cid} says it is back")
        assert show.client_log(cid).count(f"{server} unreachable (nothing listens there); retrying") == 1
        assert show.client_log(cid).count(f"{server} reachable again after") == 1


def test_client_kill_and_restart_no_ghost(show: Show):
    running(show)
    pid = next(iter(show.people()))
    show.clients["sim1"].kill()
    show.clients["sim1"].wait(10)
    wait_for(lambda: show.count("client 'sim1' silent for 1 s") == 1, 5, "silence logged")
    show.client(1)
    wait_for(lambda: show.count("client 'sim1' now registered from") == 1, 20, "the restart logged")
    show.one_dancer()
    assert show.people() == {pid}  # the other sensor kept seeing the dancer: the same id
    assert show.count("client 'sim1' silent for 1 s") == 1
    assert show.count("client 'sim1' sending again") <= 1


def test_a_second_client_with_the_same_id_is_refused_and_makes_no_ghost(show: Show):
    running(show)
    show.client(0, name="copy", client_id="sim1")  # a copy-pasted launch line: sim0's view, sim1's id
    wait_for(lambda: "sends from two addresses at once" in show.text(), 20, "the duplicate logged")
    t = time.monotonic()
    wait_for(lambda: time.monotonic() - t > 2.0, 3, "two seconds of both")
    assert len(show.people(2.0)) == 1  # no ghost
    assert show.count("sends from two addresses at once") == 1


def test_both_clients_frozen_and_resumed_make_one_person(show: Show):
    running(show)
    for proc in show.clients.values():
        proc.send_signal(signal.SIGSTOP)
    wait_for(lambda: show.count("silent for 1 s") == 2, 5, "both silences logged")
    t = time.monotonic()
    wait_for(lambda: time.monotonic() - t > 2.0, 3, "frozen a while")
    for proc in show.clients.values():
        proc.send_signal(signal.SIGCONT)
    resumed = time.monotonic()
    show.streaming(resumed)
    show.one_dancer()
    t = time.monotonic()
    wait_for(lambda: time.monotonic() - t > 3.0, 4, "three seconds after")
    assert len(show.people(2.0)) == 1  # and it stays one
    assert show.count("sending again after") == 2


def test_a_view_started_after_the_server_gets_the_stream(show: Show):
    show.server()
    show.client(0)
    show.client(1)
    wait_for(lambda: "unreachable; retrying" in show.text(), 30, "the unreachable view logged")
    view = show.open_view()  # boot order: the receiver comes up last
    opened = time.monotonic()
    got = wait_for(lambda: view.joints_since(opened), 9.0, "the view gets the stream")
    assert got - opened < 9.0  # at most the longest wait between tries (8 s)
    wait_for(lambda: "reachable again" in show.text(), 3, "the change logged")
    assert any(m.address == "/newUser" for _, m in view.got)  # it learns who is there
    assert show.count(f"view 127.0.0.1:{show.view_port} unreachable; retrying") == 1
    assert show.count(f"view 127.0.0.1:{show.view_port} reachable again") == 1


def test_a_view_registered_with_the_key_is_remembered_across_a_server_restart(show: Show):
    running(show)
    other = Collector(free_udp_port())
    try:
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sender.sendto(
            encode_message("/registerView", ["127.0.0.1", other.sock.getsockname()[1], KEY]), ("127.0.0.1", show.port)
        )
        sender.close()
        wait_for(lambda: other.joints_since(0), 3, "the registered view hears the stream")
        show.kill_server(signal.SIGTERM)
        stopped = time.monotonic()
        show.server()
        wait_for(lambda: other.joints_since(stopped), 30, "the remembered view hears the restarted server")
        assert any(at >= stopped and m.address == "/newUser" for at, m in list(other.got))
    finally:
        other.close()


# --------------------------------------------------------------------------- a performance


def perform(show: Show, *extra: str) -> subprocess.Popen:
    """``kuatro perform`` taking the real clients (``--listen`` with the key and the room's
    calibration), its scene to the view: the commands a builder runs for a show with sensors on
    other machines. Its log goes where the server's would (the same lines: the same core)."""
    argv = [sys.executable, "-m", "kuatro", "perform", str(MINIMAL), "--sound", "off", "--duration", "300"]
    argv += ["--listen", f"127.0.0.1:{show.port}", "--key", KEY, "--calibration", str(show.calibration)]
    argv += ["--view", f"osc:127.0.0.1:{show.view_port}", "--midi-file", str(show.tmp / "show.mid"), *extra]
    with open(show.log, "a") as err:
        proc = subprocess.Popen(argv, stderr=err, stdout=subprocess.PIPE, text=True, env=show.env)
    show.server_proc = proc  # stopped with the rest if the test fails
    wait_for(lambda: "performing Minimal" in show.text(), 120, "the performance starts")
    return proc


def test_a_performance_with_a_client_away_goes_on_and_names_the_outage(show: Show):
    show.open_view()
    proc = perform(show, "--events", str(show.tmp / "show.jsonl"))
    show.client(0)
    show.client(1)
    both_seen(show)
    (pid,) = show.people()
    show.clients["sim1"].kill()  # one sensor's machine goes down
    show.clients["sim1"].wait(10)
    away = time.monotonic()
    wait_for(lambda: show.count("client 'sim1' silent for 1 s") == 1, 5, "the silence logged")
    wait_for(lambda: time.monotonic() - away > 3.0, 4, "three seconds away")
    show.client(1)  # and comes back
    wait_for(lambda: show.count("client 'sim1' sending again after") == 1, 20, "its return logged")
    back = time.monotonic()
    show.one_dancer()
    wait_for(lambda: time.monotonic() - back > 2.0, 3, "two seconds back")
    heard = [at for at, _ in show.view.joints_since(away)]
    assert max(b - a for a, b in zip(heard, heard[1:])) < 0.5  # the other sensor carried the show
    assert {p for _, p in show.view.joints_since(away)} == {pid}  # her id throughout: no ghost
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert "because it was stopped by SIGTERM" in out
    lines = [line for line in out.splitlines() if "client 'sim1' silent from" in line]
    assert len(lines) == 1 and "to the end" not in lines[0], out
    seconds = float(lines[0].rsplit("(", 1)[1].split(" s)")[0])
    assert 3.0 <= seconds < 30.0
    assert "client 'sim0' silent" not in out
    # No input at all only before the clients' first skeleton (they start after the performance).
    assert [line for line in out.splitlines() if "no input from" in line and "from the start" not in line] == []
    events = [json.loads(line) for line in (show.tmp / "show.jsonl").read_text().splitlines()]
    assert [e["client"] for e in events if e["event"] == "outage" and e["client"]] == ["sim1"]


# --------------------------------------------------------------------------- file failures


def perform_offline(tmp: Path, events: Path, **popen: object) -> tuple[int, str, str]:
    """``kuatro perform liminal`` on its own simulated dancers (``--fast``), its events to
    ``events``: 30 s of the piece write about 44 kB of them."""
    argv = [sys.executable, "-m", "kuatro", "perform", "liminal", "--fast", "--duration", "30", "--sound", "off"]
    argv += ["--events", str(events), "--midi-file", str(tmp / "show.mid")]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=os.environ, **popen)
    return done.returncode, done.stdout, done.stderr


def assert_the_show_went_on(status: int, out: str, err: str, events: Path, why: str) -> None:
    """Exit 0, the whole summary, one log line for the failure, the events up to it kept."""
    assert status == 0, err
    assert "because --duration was reached" in out  # the show ran to its end
    failed = [line for line in err.splitlines() if f"--events {events}: cannot write at" in line]
    assert len(failed) == 1, err
    assert why in failed[0] and "the show goes on without it" in failed[0]
    kept = Path(failed[0].rsplit(" kept in ", 1)[1])
    lines = kept.read_bytes().decode().splitlines()
    assert len(lines) > 10
    for line in lines[:-1]:  # whole events, up to the one the disk cut short
        json.loads(line)
    assert json.loads(lines[0])["event"] == "start"


@contextlib.contextmanager
def small_tmpfs(tmp_path: Path) -> Iterator[Path]:
    """A 16 kB tmpfs at ``tmp_path/disk`` for the test's length (skips where mounting is not
    permitted): a disk that fills up."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.decode().strip() or 'not permitted'})")
    try:
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_events_on_a_small_tmpfs_that_fills_up(tmp_path: Path):
    with small_tmpfs(tmp_path) as disk:
        events = disk / "show.jsonl"
        status, out, err = perform_offline(tmp_path, events)
        assert_the_show_went_on(status, out, err, events, "No space left on device")
        assert not events.exists()  # nothing half-written under the name itself


def test_events_on_a_file_system_that_fails_writes(tmp_path: Path):
    """The stand-in for a full disk anywhere (no mount needed): the process may not write a
    file past 16 kB (RLIMIT_FSIZE: EFBIG, "File too large"; Python ignores SIGXFSZ)."""
    import resource

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (16 * 1024, 16 * 1024))

    events = tmp_path / "show.jsonl"
    status, out, err = perform_offline(tmp_path, events, preexec_fn=small_files)
    assert_the_show_went_on(status, out, err, events, "File too large")


def test_a_take_recorded_to_a_small_tmpfs_that_fills_up(tmp_path: Path):
    """``kuatro record`` on a disk that fills: a recording cannot go on without one, so it ends
    with one line naming the problem (exit 2, no traceback), leaves the take's name alone and
    keeps what it recorded (the show it records is other processes, and goes on)."""
    with small_tmpfs(tmp_path) as disk:
        take = disk / "take.jsonl"
        argv = [sys.executable, "-m", "kuatro", "record", "--sensor", "simulated", "--fast", "--duration", "5"]
        done = subprocess.run([*argv, "--out", str(take)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, done.stderr
        assert "Traceback" not in done.stderr
        assert f"{take}: cannot write: No space left on device" in done.stderr.splitlines()[-1]
        assert not take.exists()
        (kept,) = disk.glob("take.jsonl.*.partial")
        assert json.loads(kept.read_text().splitlines()[0])["format"]  # the header: it reads as a take
