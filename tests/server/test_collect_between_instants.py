"""The server collects the cyclic collector's young generation after a step, before the collector
itself would (in the middle of the next burst), and the generation it would have collected: the
older ones are collected as often as before (issue 19)."""

from __future__ import annotations

import gc
from collections.abc import Iterator

import pytest

from kuatro.server import server as server_module


@pytest.fixture
def collections() -> Iterator[list[int]]:
    """The generations collected from now on, with thresholds of 1000, 10, 10."""
    before = gc.get_threshold()
    seen: list[int] = []

    def note(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            seen.append(info["generation"])

    gc.set_threshold(1000, 10, 10)
    gc.collect()
    gc.callbacks.append(note)
    seen.clear()
    try:
        yield seen
    finally:
        gc.callbacks.remove(note)
        gc.set_threshold(*before)


def _allocate(n: int) -> list[list[int]]:
    return [[] for _ in range(n)]


def test_the_young_generation_is_collected_once_half_full(collections: list[int]) -> None:
    collect = server_module._early_collector()
    kept = _allocate(300)
    collect()
    assert collections == []  # (300 of 1000: not yet)
    kept += _allocate(300)
    collect()
    assert collections == [0]
    assert gc.get_count()[0] < 100
    collect()
    assert collections == [0]  # (nothing new since)
    del kept


def test_the_older_generations_are_collected_when_the_collector_would(collections: list[int]) -> None:
    collect = server_module._early_collector()
    kept = []
    for _ in range(11):  # eleven young collections: the middle generation's count is past its 10
        kept += _allocate(600)
        collect()
    assert collections == [0] * 11
    kept += _allocate(600)
    collect()
    assert collections[-1] == 1
    for _ in range(12 * 12):  # (eleven middle collections, each after eleven young ones, and some)
        kept += _allocate(600)
        collect()
    assert 2 in collections  # (and the oldest once its count is past its threshold)
    del kept


def test_a_disabled_collector_is_left_alone(collections: list[int]) -> None:
    collect = server_module._early_collector()
    gc.disable()
    try:
        kept = _allocate(800)
        collect()
        assert collections == []
        del kept
    finally:
        gc.enable()
