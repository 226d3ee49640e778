"""The end summary's first line for every way a performance ends, and its outage lines."""

from __future__ import annotations

import pytest

from kuatro.errors import ConfigError
from kuatro.piece.summary import Stopped, error_words, stop_words, summarise


def first_line(reason: str, why: str | None = None, outages: tuple[str, ...] = ()) -> list[str]:
    return summarise("Piece", reason, 70.0, 3, [("I", 0.0, "")], ["I"], why=why, outages=outages).splitlines()


@pytest.mark.parametrize(
    ("reason", "words"),
    [
        ("piece", "the last section ended"),
        ("duration", "--duration was reached"),
        ("frames", "the choreography (or the sensors) ended"),
        ("interrupted", "it was interrupted (Ctrl-C)"),
        ("error", "of an error"),
    ],
)
def test_each_reason_in_words(reason: str, words: str):
    assert first_line(reason)[0] == f"Piece: ended at 70.0 s because {words}; 3 notes."


def test_what_the_run_knows_better_replaces_the_words():
    line = first_line("frames", why="the choreography ended (the simulated dancers stopped)")[0]
    assert "because the choreography ended (the simulated dancers stopped);" in line


def test_a_signal_and_an_error_are_named():
    assert stop_words(KeyboardInterrupt()) == "it was interrupted (Ctrl-C)"
    assert stop_words(Stopped("SIGTERM")) == "it was stopped by SIGTERM"
    assert error_words(ConfigError("--events x: cannot write")) == "of an error: --events x: cannot write"
    assert error_words(RuntimeError("the camera fell\nmore")) == "of an error: RuntimeError: the camera fell"
    assert error_words(MemoryError()) == "of an error: MemoryError"


def test_outages_come_after_the_sections():
    lines = first_line("duration", outages=("  no input from 12.3 s to 15.8 s (3.5 s)",))
    assert lines[-2:] == ["  every section played", "  no input from 12.3 s to 15.8 s (3.5 s)"]
