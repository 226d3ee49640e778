"""Issue 11, on the command line: every mistake a careless operator makes is one clear line and
exit status 2 before any work starts, and nothing already on disk is lost.

Each case runs the real ``kuatro`` command in a subprocess."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kuatro.cli import main
from kuatro.wire.osc import encode_message
from kuatro.wire.take import TakeWriter, read_take

IDENTITY = "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]"


def kuatro(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "kuatro", *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def alias_bomb() -> str:
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi"):
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def calibration(matrix: str, extra: str = "") -> str:
    return f"reference: k1\nsensors:\n  k1: {{matrix: {IDENTITY}}}\n  k2: {{{extra}matrix: {matrix}}}\n"


FILES: dict[str, bytes | str] = {
    "latin1.yaml": "reference: k1\n# café\n".encode("latin-1"),
    "bomb.yaml": alias_bomb(),
    "scale.yaml": calibration("[[2,0,0,0],[0,2,0,0],[0,0,2,0],[0,0,0,1]]"),
    "mirror.yaml": calibration("[[-1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "method: kabsch, "),
    "huge.yaml": calibration("[[1e300,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]"),
    "nohost.yaml": "views:\n  - osc: {host: no.such.host.invalid, port: 9000}\n",
    "minus5.yaml": "views:\n  - osc: {host: 127.0.0.1, port: -5}\n",
    "port99999.yaml": "views:\n  - osc: {host: 127.0.0.1, port: 99999}\n",
    "listen.yaml": "listen: 127.0.0.1:-5\n",
    "targets.yaml": "view_targets: ['no.such.host.invalid:9000']\n",
    "grace.yaml": "grace_s: .nan\n",
}

# (argv, what the one line must say); {d} is the folder holding FILES and `adir`, a folder.
CASES = [
    (["server", "--calibration", "{d}/latin1.yaml"], "{d}/latin1.yaml:2: calibration file is not UTF-8 text"),
    (["server", "--config", "{d}/latin1.yaml"], "{d}/latin1.yaml:2: installation file is not UTF-8 text"),
    (
        ["perform", "liminal", "--fast", "--calibration", "{d}/latin1.yaml"],
        "latin1.yaml:2: calibration file is not UTF-8",
    ),
    (
        ["server", "--calibration", "{d}/bomb.yaml"],
        "{d}/bomb.yaml:2: not valid YAML: YAML aliases (*a) are not accepted",
    ),
    (["server", "--calibration", "{d}/scale.yaml"], "{d}/scale.yaml:4: sensors.k2: the matrix is not a rotation"),
    (["server", "--calibration", "{d}/mirror.yaml"], "{d}/mirror.yaml:4: sensors.k2: the matrix mirrors space"),
    (
        ["server", "--calibration", "{d}/huge.yaml"],
        "{d}/huge.yaml:4: sensors.k2: the matrix's rotation part holds 1e+300",
    ),
    (
        ["server", "--config", "{d}/nohost.yaml"],
        "{d}/nohost.yaml:2: views.osc: host no.such.host.invalid: cannot resolve",
    ),
    (
        ["server", "--config", "{d}/minus5.yaml"],
        "{d}/minus5.yaml:2: views.osc: port -5: expected a port from 1 to 65535",
    ),
    (["server", "--config", "{d}/port99999.yaml"], "views.osc: port 99999: expected a port from 1 to 65535"),
    (["server", "--config", "{d}/listen.yaml"], "{d}/listen.yaml:1: listen '127.0.0.1:-5'"),
    (["server", "--config", "{d}/targets.yaml"], "cannot resolve host 'no.such.host.invalid'"),
    (["server", "--config", "{d}/grace.yaml"], "grace_s: expected a positive number"),
    (
        ["client", "--sensor", "simulated", "--server", "no.such.host.invalid:7000"],
        "--server no.such.host.invalid:7000: cannot resolve host",
    ),
    (
        ["replay", "{d}/scale.yaml", "--server", "no.such.host.invalid:7000"],
        "--server no.such.host.invalid:7000: cannot resolve host",
    ),
    (["client", "--sensor", "simulated", "--server", "127.0.0.1:0"], "--server '127.0.0.1:0': port 0 out of range"),
    (["perform", "liminal", "--fast", "--seed", "-1"], "--seed -1: expected a whole number from 0"),
    (["client", "--sensor", "simulated", "--seed", "-1"], "'-1': expected a whole number from 0"),
    (["calibrate", "{d}/t.take.jsonl", "--out", "{d}/adir"], "--out {d}/adir: cannot write: is a folder"),
    (
        ["calibrate", "{d}/t.take.jsonl", "--out", "{d}/missing/c.yaml"],
        "--out {d}/missing/c.yaml: cannot write: folder",
    ),
    (
        ["calibrate", "{d}/t.take.jsonl", "--out", "{d}/c.yaml", "--plot", "{d}/adir"],
        "--plot {d}/adir: cannot write: is a folder",
    ),
    (["perform", "liminal", "--fast", "--audio", "{d}/adir"], "--audio {d}/adir: cannot write: is a folder"),
    (["perform", "liminal", "--fast", "--midi-file", "{d}/adir"], "--midi-file {d}/adir: cannot write: is a folder"),
    (
        ["perform", "liminal", "--fast", "--midi-file", "{d}/missing/m.mid"],
        "--midi-file {d}/missing/m.mid: cannot write: folder",
    ),
    (["perform", "liminal", "--fast", "--events", "{d}/adir"], "--events {d}/adir: cannot write: is a folder"),
    (["record", "--out", "{d}/adir", "--listen", "127.0.0.1:0"], "--out {d}/adir: cannot write: is a folder"),
    (["server", "--grace", "-1"], "argument --grace: '-1': expected a number > 0"),
    (["server", "--grace", "nan"], "argument --grace: 'nan': expected a number > 0"),
    (["server", "--duration", "-5"], "argument --duration: '-5': expected a number > 0"),
    (["server", "--duration", "nan"], "argument --duration: 'nan': expected a number > 0"),
    (["perform", "liminal", "--fast", "--duration", "-5"], "--duration -5.0: expected a positive number"),
    (["perform", "liminal", "--fast", "--duration", "nan"], "--duration nan: expected a positive number"),
    (["record", "--out", "{d}/x.take.jsonl", "--duration", "nan"], "expected a number > 0"),
    (["client", "--sensor", "simulated", "--duration", "-5"], "expected a number > 0"),
    (["server", "--view", "127.0.0.1:0"], "--view '127.0.0.1:0': port 0 out of range (expected 1 to 65535)"),
    (["perform", "liminal", "--fast", "--view", "127.0.0.1:0"], "--view '127.0.0.1:0': port 0 out of range"),
    (["server", "--view", "osc:127.0.0.1:99999"], "port 99999 out of range"),
    (["perform", "liminal", "--fast", "--osc-view", "127.0.0.1:99999"], "port 99999 out of range"),
    (["server", "--view", "no.such.host.invalid:9000"], "cannot resolve host 'no.such.host.invalid'"),
    (["server", "--listen", "127.0.0.1:70000"], "--listen '127.0.0.1:70000': port 70000 out of range"),
    (["server", "--key", ""], "--key: expected a secret word"),
]


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("trust")
    for name, content in FILES.items():
        (d / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    (d / "adir").mkdir()
    with TakeWriter(d / "t.take.jsonl") as w:
        w.write(0.0, "/registerDevice", ("k1", "kinect2"))
    return d


@pytest.mark.parametrize(("argv", "what"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_a_mistake_is_one_line_and_exit_2_before_any_work(folder: Path, argv: list[str], what: str) -> None:
    before = sorted(p.name for p in folder.iterdir())
    done = kuatro(*[a.format(d=folder) for a in argv], cwd=folder)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert what.format(d=folder) in lines[0]
    assert "Traceback" not in done.stderr
    assert sorted(p.name for p in folder.iterdir()) == before  # nothing written, nothing made


def test_calibrate_plot_without_matplotlib_says_which_extra(
    folder: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as after `pip install kuatro`
    status = main(
        ["calibrate", str(folder / "t.take.jsonl"), "--out", str(folder / "c.yaml"), "--plot", str(folder / "fit.png")]
    )
    assert status == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "kuatro: error: --plot needs matplotlib, which is not installed: pip install '.[plot]' in Kuatro's checkout "
        "(or pip install matplotlib)"
    ]
    assert not (folder / "c.yaml").exists()


def test_midi_port_without_rtmidi_says_which_extra(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "rtmidi", None)
    assert main(["perform", "liminal", "--fast", "--midi-port", "Synth"]) == 2
    assert (
        capsys.readouterr().err.strip()
        == "kuatro: error: --midi-port needs rtmidi, which is not installed: pip install '.[midi]' in Kuatro's "
        "checkout (or pip install python-rtmidi)"
    )


def test_audio_without_fluidsynth_says_how_to_install_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))  # no fluidsynth here
    assert main(["perform", "liminal", "--fast", "--audio", str(tmp_path / "a.wav")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fluidsynth" in err[0] and "apt install fluidsynth" in err[0]


def test_record_over_an_existing_take_keeps_it_until_the_new_one_is_complete(tmp_path: Path) -> None:
    path = tmp_path / "keep.take.jsonl"
    with TakeWriter(path, {"source": "yesterday"}) as w:
        for k in range(500):
            w.write(k / 30, "/lostUser", ("k1", k % 6))
    before = path.read_bytes()
    proc = subprocess.Popen(
        [sys.executable, "-m", "kuatro", "record", "--out", str(path), "--listen", "127.0.0.1:0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob("keep.take.jsonl.*.partial")):  # the new take is under way
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.05)
        assert path.read_bytes() == before  # untouched while recording
        proc.kill()  # a crash: no close
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert path.read_bytes() == before
    (partial,) = tmp_path.glob("keep.take.jsonl.*.partial")
    assert read_take(partial).header["format"] == "kuatro-take"  # the crashed recording reads

    # A run that receives nothing does not replace it either, and says so.
    done = kuatro("record", "--out", str(path), "--listen", "127.0.0.1:0", "--duration", "0.5")
    assert done.returncode == 0, done.stderr
    assert "exists: it is kept until this recording is complete" in done.stderr
    assert "is left as it was" in done.stdout and path.read_bytes() == before


def _started(proc: subprocess.Popen) -> int:
    """The port a `kuatro record` listens on, once it says it records."""
    deadline = time.monotonic() + 60
    while "recording on" not in (line := proc.stderr.readline()):
        assert time.monotonic() < deadline and line, "record did not start"
    return int(line.split("recording on ")[1].split()[0].rpartition(":")[2])


def test_a_stopped_recording_is_complete_and_an_empty_one_replaces_nothing(tmp_path: Path) -> None:
    path = tmp_path / "k.take.jsonl"
    path.write_text('{"format": "kuatro-take", "version": 1, "source": "old"}\n')
    argv = [sys.executable, "-m", "kuatro", "record", "--out", str(path), "--listen", "127.0.0.1:0"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _started(proc)
    proc.send_signal(signal.SIGINT)  # stopped at once: nothing recorded
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0 and "is left as it was" in out
    assert read_take(path).header["source"] == "old" and not list(tmp_path.glob("*.partial"))

    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    port = _started(proc)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    deadline = time.monotonic() + 60
    while not read_take(next(tmp_path.glob("k.take.jsonl.*.partial"))).scan().lines:
        sender.sendto(encode_message("/registerDevice", ["k1", "kinect2"]), ("127.0.0.1", port))
        assert time.monotonic() < deadline
        time.sleep(0.2)  # the take reaches the disk within a second
    sender.close()
    proc.send_signal(signal.SIGINT)  # Ctrl-C: how a recording is meant to end
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0 and "it replaces the previous take" in out
    assert read_take(path).header["source"].startswith("kuatro record")
    assert list(read_take(path))[0].address == "/registerDevice"
    assert not list(tmp_path.glob("*.partial"))
