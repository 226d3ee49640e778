"""The first start after an install compiles the fusion kernel for tens of seconds with the port
not open yet: it is said before it happens (issue 18), and only when Numba's cache is cold."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

import pytest

compiled = pytest.importorskip("kuatro.fusion.compiled")
if not compiled.AVAILABLE:
    pytest.skip("Numba is not installed (kuatro[fast]): nothing is compiled", allow_module_level=True)


def test_an_empty_numba_cache_is_cold_and_a_loaded_one_is_not(tmp_path):
    compiled.warm_up()  # in this process: loaded (or compiled) now, so the cache holds it
    assert compiled.cache_is_cold() is False
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}  # a fresh install's cache: empty
    out = subprocess.run(
        [sys.executable, "-c", "from kuatro.fusion.compiled import cache_is_cold; print(cache_is_cold())"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == "True"


def test_a_cold_start_says_so_before_compiling(monkeypatch, caplog):
    monkeypatch.setattr(compiled, "_warm", False)
    monkeypatch.setattr(compiled, "cache_is_cold", lambda: True)
    with caplog.at_level(logging.INFO, logger="kuatro.fusion.compiled"):
        compiled.warm_up()
    assert [r.getMessage() for r in caplog.records] == [
        "compiling the fusion kernel (first start after install, about 30 s)"
    ]


def test_a_warm_start_says_nothing(monkeypatch, caplog):
    compiled.warm_up()
    monkeypatch.setattr(compiled, "_warm", False)
    with caplog.at_level(logging.INFO, logger="kuatro.fusion.compiled"):
        compiled.warm_up()
    assert caplog.records == []
