"""Issue 22's rough edges, each as the composer meets it."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from kuatro.clock import VirtualClock
from kuatro.errors import PieceError
from kuatro.piece.api import Choreography, Piece, Section, above, markov, people_near, phrase, play, walk_to, when
from kuatro.piece.keys import ScriptedKeys
from kuatro.piece.loader import load_piece
from kuatro.piece.performance import Performance

from .conftest import body, frame


def test_people_near_with_text_says_metres_and_how_to_write_it() -> None:
    with pytest.raises(
        PieceError,
        match=r"people_near\(within\) must be a number of metres, got '1.0' \(write it without quotes: 1.0\)",
    ):
        people_near("1.0")


def test_no_message_carries_a_python_class_prefix(tmp_path: Path) -> None:
    script = tmp_path / "bad.py"
    script.write_text(
        "from kuatro.piece.api import *\npiece = Piece(title='x', sections=[Section('one')], "
        "choreography=Choreography([walk_to((1, 2), at='soon')]))\n"
    )
    with pytest.raises(PieceError) as e:
        load_piece(str(script))
    assert "ValueError" not in str(e.value) and f"{script}:2: " in str(e.value)
    script.write_text(
        "from kuatro.piece.api import *\npiece = Piece(title='x', sections=[Section('one')], tempo=nope)\n"
    )
    with pytest.raises(PieceError) as e:
        load_piece(str(script))
    # A slip of another kind is said in its own words, without the class name either.
    assert str(e.value) == f"{script}:2: name 'nope' is not defined (did you mean 'notes'?)"


def test_a_walk_off_the_stage_is_refused_when_the_piece_loads() -> None:
    with pytest.raises(PieceError, match=r"walk_to\(\(20, 0.5\)\) goes 20.0 m from the stage centre.*takes 25 s"):
        Piece(title="x", sections=[Section("one")], choreography=Choreography([walk_to((20, 0.5), at=1.0)]))


def test_markov_is_named_by_its_phrase_name_or_its_line() -> None:
    up = above("HandLeft", "Head", name="up")
    source = [phrase("D4 E4 F4 G4 A4 F4 D4")]
    piece = Piece(
        title="m",
        phrases={"wander": markov(source, notes=4)},
        sections=[Section("one", when(up, "wander", play(markov(source, notes=3))))],
    )
    events: list = []
    perf = Performance(piece, strict=True)
    perf.subscribe(lambda t, e, f: events.append((e, f)))
    perf.run(
        [frame(k / 30, {0: body(HandLeft=(-0.3, 1.95 if k > 10 else 0.9, 2.0))}) for k in range(1, 30)], VirtualClock(0)
    )
    names = [f["phrase"] for e, f in events if e == "trigger"]
    assert names[0] == "wander" and names[1].startswith("markov (line ")


def test_the_piece_modules_export_only_their_own_names() -> None:
    for module in ("score", "actions", "play", "controls", "sources", "zones", "where"):
        namespace: dict = {}
        exec(f"from kuatro.piece.{module} import *", namespace)
        assert "annotations" not in namespace and ("caller" not in namespace or module == "where"), module


def test_near_misses_name_the_person_and_the_section(caplog) -> None:
    reach = above("HandLeft", 1.9, hysteresis=0.5, name="reach")
    piece = Piece(title="n", phrases={"a": phrase("G3")}, sections=[Section("one", when(reach, "a"))])
    frames = []
    for k in range(1, 90):
        hand = 0.9 + 0.95 * np.sin(np.pi * (k / 30) / 3.0)
        frames.append(
            frame(k / 30, {4: body(HandLeft=(-0.3, hand, 2.0)), 7: body(x=1.5)}, new=(4, 7) if k == 1 else ())
        )
    events: list = []
    perf = Performance(piece)
    perf.subscribe(lambda t, e, f: events.append((e, f)))
    with caplog.at_level(logging.DEBUG, logger="kuatro.perform"):
        perf.run(frames, VirtualClock(0))
    (miss,) = [f for e, f in events if e == "near-miss"]
    assert miss["person"] == 4 and miss["section"] == "one"
    assert "in 'one': reach reached 9" in caplog.text and "(person 4)" in caplog.text


def test_a_transition_made_with_n_is_recorded_as_such() -> None:
    never = above("Head", 3.0, name="never")
    piece = Piece(
        title="k", phrases={"a": phrase("G3")}, sections=[Section("one", when(never, "a"), until=never), Section("two")]
    )
    events: list = []
    perf = Performance(piece, keys=ScriptedKeys({5: "n"}))
    perf.subscribe(lambda t, e, f: events.append((e, f)))
    perf.run([frame(k / 30, {0: body()}) for k in range(1, 20)], VirtualClock(0))
    (tr,) = [f for e, f in events if e == "transition"]
    assert tr["gesture"] == "key n" and tr["by_hand"] is True
