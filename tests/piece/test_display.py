"""The live display (issues 20 and 22): planned length and progress, 80×24 with the stick
figures dropping out first, triggers oldest first, numbered cues, tempo and mappings, clamped
closeness bars; a key with no cue says so."""

from __future__ import annotations

import io
import logging
from collections.abc import Iterator

import numpy as np
from rich.console import Console

from kuatro.clock import VirtualClock
from kuatro.piece.api import Piece, Section, Transition, above, control, height, phrase, play, when
from kuatro.piece.display import LiveDisplay, bar, percent
from kuatro.piece.keys import ScriptedKeys
from kuatro.piece.performance import Performance
from kuatro.scene import SceneFrame

from .conftest import body, frame


def piece() -> Piece:
    left = above("HandLeft", "Head", name="left-up", refractory_s=0.3)
    right = above("HandRight", "Head", name="right-up", refractory_s=0.3)
    cc = control(cc=74, source=height("HandLeft"), range=(0.8, 2.0), smooth_s=0.0, name="brightness")
    return Piece(
        title="Display",
        tempo=90,
        phrases={"a": phrase("G3"), "b": phrase("D4")},
        sections=[
            Section(
                "one",
                when(left, play("a", quantise=None)),
                when(right, play("b", quantise=None)),
                until=Transition(timeout_s=30),
                controls=[cc],
            ),
            Section("two", until=Transition(timeout_s=30)),
        ],
    )


def frames(seconds: float = 6.0) -> Iterator[SceneFrame]:
    for k in range(1, int(seconds * 30) + 1):
        t = k / 30
        moved = {}
        if int(t) % 2 == 1:  # the left hand up every other second, the right one at 2.5 s
            moved["HandLeft"] = (-0.3, 1.95, 2.0)
        if 2.5 <= t < 2.8:
            moved["HandRight"] = (0.3, 1.95, 2.0)
        yield frame(t, {0: body(**moved), 1: body(x=1.5)}, new=(0, 1) if k == 1 else ())


def render(perf: Performance, width: int = 80, height: int = 24, debug: bool = True) -> list[str]:
    out = io.StringIO()
    Console(file=out, width=width, height=height).print(LiveDisplay(perf, debug=debug))
    return out.getvalue().rstrip("\n").split("\n")


def test_it_fits_80_by_24_and_the_stick_figures_drop_out_first() -> None:
    perf = Performance(piece(), keys=ScriptedKeys({}))
    perf.run(frames(), VirtualClock(0.0))
    tall = render(perf, height=200)
    assert any("from above" in line for line in tall)  # with room, the stage is drawn
    small = render(perf)
    assert len(small) <= 24 and all(len(line) <= 80 for line in small)
    text = "\n".join(small)
    assert "from above" not in text  # the figures went first …
    assert "how close each gesture is" in text and "left-up" in text  # … the rest stayed
    assert "of ≈1:00.0 planned" in text  # the two timeouts: the planned length, and a bar
    assert "tempo 90 bpm" in text and "brightness" in text
    assert "[1] left-up → a" in text and "[2] right-up → b" in text and "[n] at 30 s" in text


def test_triggers_are_listed_oldest_first() -> None:
    perf = Performance(piece())
    perf.run(frames(), VirtualClock(0.0))
    lines = [line for line in render(perf, height=200) if line[:1].isdigit() and ":" in line[:5]]
    times = [line.split()[0] for line in lines]
    assert len(times) >= 3 and times == sorted(times)
    assert any("right-up" in line for line in lines)


def test_closeness_is_clamped_and_its_bar_stays_in_its_row() -> None:
    assert percent(-19.07) == "0%" and percent(3.2) == "100%" and percent(float("nan")) == "0%"
    assert bar(-19.07) == "·" * 10 and bar(1.7) == "█" * 10 and len(bar(0.55)) == 10


def test_a_key_with_no_cue_says_so(caplog) -> None:
    perf = Performance(piece(), keys=ScriptedKeys({5: "9", 8: "2"}), strict=True)
    events: list[tuple[str, dict]] = []
    perf.subscribe(lambda t, e, f: events.append((e, f)))
    with caplog.at_level(logging.WARNING, logger="kuatro.perform"):
        perf.run(frames(1.0), VirtualClock(0.0))
    assert "key 9: section 'one' has no cue 9 (its cues are 1–2)" in caplog.text
    (by_key,) = [f for e, f in events if e == "trigger" and f.get("by_hand")]
    assert by_key["gesture"] == "right-up"
    assert "right-up (key)" in "\n".join(render(perf, height=200))


def test_no_plan_no_progress_bar() -> None:
    free = Piece(
        title="Free", phrases={"a": phrase("G3")}, sections=[Section("only", when(above("HandLeft", "Head"), "a"))]
    )
    perf = Performance(free)
    perf.run([frame(k / 30, {0: body()}) for k in range(1, 10)], VirtualClock(0.0))
    text = "\n".join(render(perf, height=200))
    assert "planned" not in text and "0:00.3" in text
    assert np.isfinite(perf.status.tempo)


def test_what_lasts_is_shown_held_notes_and_loops() -> None:
    from kuatro.piece.api import hold, loop

    left = above("HandLeft", "Head", name="left-up")
    lasting = Piece(
        title="Lasting",
        tempo=120,
        phrases={"drone": phrase("D2"), "ost": phrase("D3 A3")},
        sections=[Section("one", loop("ost"), when(left, hold("drone")))],
    )
    perf = Performance(lasting)
    hands = [frame(k / 30, {0: body(HandLeft=(-0.3, 1.95, 2.0) if k > 10 else (-0.3, 0.9, 2.0))}) for k in range(1, 40)]
    perf.run(hands, VirtualClock(0.0))
    assert perf.status.voices == ["drone (held)", "ost (loop)"]
    assert "drone (held)  ost (loop)" in "\n".join(render(perf, height=200))
