"""The log of an unattended show (issue 18): every line has its ISO time; ``--log-file`` keeps
the log in a rotating file."""

from __future__ import annotations

import datetime
import logging
import re
import subprocess
import sys

from kuatro.cli import main
from kuatro.support.logs import IsoFormatter, log_format

ISO = r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}[+-]\d\d:\d\d"


def test_a_line_carries_its_local_iso_time_with_the_offset():
    record = logging.LogRecord("kuatro.server.server", logging.INFO, __file__, 1, "listening on %s", ("x",), None)
    record.created = datetime.datetime(2026, 12, 24, 10, 0, 0, 123000, tzinfo=datetime.UTC).timestamp()
    line = IsoFormatter(log_format(debug=False)).format(record)
    assert re.fullmatch(ISO + " kuatro: listening on x", line)
    stamp = datetime.datetime.fromisoformat(line.split(" ")[0])
    assert stamp == datetime.datetime(2026, 12, 24, 10, 0, 0, 123000, tzinfo=datetime.UTC)


def test_every_line_of_a_real_run_on_stderr_starts_with_its_time(tmp_path):
    argv = [
        "--no-entry-points",
        "perform",
        "liminal",
        "--fast",
        "--duration",
        "1",
        "--midi-file",
        str(tmp_path / "x.mid"),
    ]
    run = subprocess.run([sys.executable, "-m", "kuatro", *argv], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    lines = run.stderr.splitlines()
    assert len(lines) >= 5 and all(re.match(ISO + " kuatro: ", line) for line in lines), lines


def test_log_file_gets_the_same_lines_and_is_closed_after_the_run(tmp_path):
    path = tmp_path / "logs" / "show.log"
    midi = tmp_path / "show.mid"
    argv = ["--no-entry-points", "--log-file", str(path), "perform", "liminal", "--fast", "--duration", "2"]
    assert main([*argv, "--midi-file", str(midi)]) == 0
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines and all(re.match(ISO + " kuatro: ", line) for line in lines)
    assert any("section 1/5: I. Threshold" in line for line in lines)
    assert not any(getattr(h, "baseFilename", None) == str(path) for h in logging.getLogger().handlers)


def test_a_log_file_that_cannot_be_written_is_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    assert main(["--no-entry-points", "--log-file", str(tmp_path / "file" / "x.log"), "pieces"]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith(f"kuatro: error: --log-file {tmp_path / 'file' / 'x.log'}: cannot write")
        and err.count("\n") == 1
    )
