"""Built-in plugins and pieces work from an installed wheel, not only from the checkout."""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from conftest import REPO


@pytest.mark.slow
def test_the_wheel_carries_plugins_and_pieces(tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(REPO)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    if build.returncode != 0:
        pytest.fail(f"building the wheel failed:\n{build.stderr[-2000:]}")
    (wheel,) = wheels.glob("kuatro-*.whl")
    env_dir = tmp_path / "venv"
    # The dependencies come from this interpreter's site-packages; kuatro itself only from the
    # wheel (the checkout's editable install is hidden by running outside it with -I).
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    if install.returncode != 0:
        pytest.fail(f"installing the wheel failed:\n{install.stderr[-2000:]}")
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}

    def run(*args: str) -> str:
        out = subprocess.run([str(python), "-I", *args], capture_output=True, text=True, cwd=outside, env=env, timeout=120)
        assert out.returncode == 0, out.stderr
        return out.stdout

    where = run("-c", "import kuatro, kuatro.plugins, kuatro.pieces; print(kuatro.__file__, kuatro.pieces.__file__)")
    assert str(env_dir) in where, f"kuatro was not imported from the wheel: {where}"
    plugins = run("-m", "kuatro", "plugins")
    for row in ("sensor simulated", "sensor replay", "sensor kinect2", "view osc", "view midi", "calibration kabsch"):
        assert row in plugins
    assert "liminal" in run("-m", "kuatro", "pieces")
    assert Path(where.split()[1]).parent.joinpath("liminal.py").exists()
