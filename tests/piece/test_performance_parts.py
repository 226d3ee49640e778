"""The performance's seams: ``subscribe`` (CONTRACTS item 2), the piece package standing without
the simulator, and no import cycles inside it."""

from __future__ import annotations

import ast
from pathlib import Path

from kuatro.clock import VirtualClock
from kuatro.piece.performance import Performance

from .test_performance import frames, make_piece

PIECE_DIR = Path(__file__).resolve().parents[2] / "kuatro" / "piece"


def test_a_subscriber_hears_every_event_until_it_unsubscribes() -> None:
    perf = Performance(make_piece(), seed=1, strict=True)
    heard: list[str] = []
    later: list[str] = []

    def listener(t: float, event: str, fields: dict) -> None:
        heard.append(event)
        if event == "section" and fields["section"] == "two":
            unsubscribe()  # from inside a call: this event is heard, the next ones are not
            unsubscribe()  # idempotent

    unsubscribe = perf.subscribe(listener)
    perf.subscribe(lambda t, e, f: later.append(e))
    perf.run(frames(), VirtualClock(100.0))
    assert heard[0] == "start" and heard[-1] == "section" and heard.count("section") == 2
    assert later[-1] == "end" and len(later) > len(heard)
    assert listener not in perf.listeners


def test_the_piece_package_never_imports_the_simulator() -> None:
    found = []
    for path in sorted(PIECE_DIR.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            found += [f"{path.name}: {n}" for n in names if n == "kuatro.sim" or n.startswith("kuatro.sim.")]
    assert found == []


def test_the_choreography_is_still_offered_to_a_piece_script() -> None:
    # through the kuatro.vocabulary entry point, not an import of the simulator
    from kuatro.piece import api

    assert {"Choreography", "raise_hand", "in_section", "choreography"} <= set(api.__all__)
