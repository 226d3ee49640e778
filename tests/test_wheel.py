"""Built-in plugins and pieces work from an installed wheel, not only from the checkout."""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

import mido
import pytest

from conftest import REPO


def _build_isolation() -> list[str]:
    """Build with the running environment's setuptools when it is recent enough (77, as pyproject
    asks; offline and quick); otherwise let pip make an isolated build environment (it may need
    the index)."""
    try:
        import setuptools
    except ImportError:
        return []
    major = int(setuptools.__version__.split(".")[0])
    return ["--no-build-isolation"] if major >= 77 else []


def _dependency_paths() -> list[str]:
    """The directories the running interpreter imports installed packages from (a venv's
    site-packages, the system's, Debian's dist-packages, the user site), whichever it is."""
    return [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages") and Path(p).is_dir()]


@pytest.mark.slow
def test_the_wheel_carries_plugins_and_pieces(tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", *_build_isolation(), "-q", "-w", str(wheels), str(REPO)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if build.returncode != 0:
        pytest.fail(f"building the wheel failed:\n{build.stderr[-2000:]}")
    (wheel,) = wheels.glob("kuatro-*.whl")
    env_dir = tmp_path / "venv"
    # A fresh venv that sees the dependencies wherever the running interpreter finds them (a
    # .pth appends those directories to its sys.path, after its own site-packages), and kuatro
    # only from the wheel: a directory named in a .pth is not scanned for .pth files itself, so
    # the checkout's editable install (a .pth and a finder there) stays inactive, and running
    # outside the checkout with -I keeps the working directory off the path.
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    own_site = subprocess.run(
        [str(python), "-I", "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    Path(own_site, "_kuatro_test_dependencies.pth").write_text("".join(f"{p}\n" for p in _dependency_paths()))
    install = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if install.returncode != 0:
        pytest.fail(f"installing the wheel failed:\n{install.stderr[-2000:]}")
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}

    def run(*args: str) -> str:
        out = subprocess.run(
            [str(python), "-I", *args], capture_output=True, text=True, cwd=outside, env=env, timeout=120
        )
        assert out.returncode == 0, out.stderr
        return out.stdout

    where = run("-c", "import kuatro, kuatro.plugins, kuatro.pieces; print(kuatro.__file__, kuatro.pieces.__file__)")
    assert str(env_dir) in where, f"kuatro was not imported from the wheel: {where}"
    plugins = run("-m", "kuatro", "plugins")
    for row in ("sensor simulated", "sensor replay", "sensor kinect2", "view osc", "view midi", "calibration kabsch"):
        assert row in plugins
    assert "liminal" in run("-m", "kuatro", "pieces")
    assert Path(where.split()[1]).parent.joinpath("liminal.py").exists()
    # The reference piece plays from the wheel: its Sarabande ships as notation, not as a file.
    midi = outside / "liminal.mid"
    run(
        "-m", "kuatro", "--no-entry-points", "perform", "liminal", "--fast", "--duration", "6", "--midi-file", str(midi)
    )
    pitches = {m.note for m in mido.MidiFile(midi) if m.type == "note_on" and m.velocity > 0}
    assert {43, 50, 59} <= pitches  # G2 D3 B3: the Sarabande's opening chord
    assert "view monitor" in plugins
    # the monitor's page is package data: served from the wheel by a real server on loopback
    page = run(
        "-c",
        "\n".join(
            [
                "import http.client",
                "from kuatro.fusion.core import FusionCore",
                "from kuatro.plugins.views.monitor import MonitorView",
                "from kuatro.viewhost import Show, ViewHost",
                "view = MonitorView('127.0.0.1:0')",
                "with ViewHost([view], strict=True, show=Show(core=FusionCore())):",
                "    for path in ('/', '/static/monitor.js', '/static/monitor.css'):",
                "        conn = http.client.HTTPConnection(*view.httpd.server_address[:2], timeout=10)",
                "        conn.request('GET', path)",
                "        r = conn.getresponse()",
                "        print(path, r.status, len(r.read()))",
            ]
        ),
    )
    for path in ("/", "/static/monitor.js", "/static/monitor.css"):
        line = next(ln for ln in page.splitlines() if ln.startswith(path + " "))
        status, size = line.split()[1:]
        assert status == "200" and int(size) > 500, line
