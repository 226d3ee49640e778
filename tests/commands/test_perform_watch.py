"""``--watch`` mid-section, in real time (issue 22): a script edited while its section plays is
heard within one cue, its gestures keep their state, the change is said in one line, and a
broken edit keeps the running version."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from pathlib import Path

from kuatro.clock import RealClock
from kuatro.commands.perform import _Watcher
from kuatro.piece.loader import load_piece
from kuatro.piece.performance import Performance
from kuatro.scene import SceneFrame

from ..piece.conftest import body, frame

SCRIPT = """\
from kuatro.piece.api import *
up = above("HandLeft", "Head", refractory_s=0, name="up")
piece = Piece(title="Live", phrases={"a": phrase("C4")}, sections=[
    Section("one", when(up, play("a", quantise=None)), until=Transition(timeout_s=60)),
])
"""
HZ = 30.0
CUE_S = 0.4  # the hand goes up every 0.4 s: one cue


def _save(path: Path, text: str) -> None:
    path.write_text(text)
    st = path.stat()
    os.utime(path, ns=(st.st_mtime_ns + 10**9, st.st_mtime_ns + 10**9))  # a new mtime, whatever the clock


def test_an_edit_mid_section_is_heard_within_one_cue(tmp_path: Path, caplog) -> None:
    path = tmp_path / "live.py"
    path.write_text(SCRIPT)
    events: list[tuple[float, str, dict]] = []
    perf = Performance(load_piece(str(path)), reload=_Watcher(path), strict=True)
    perf.subscribe(lambda t, e, f: events.append((t, e, f)))
    clock = RealClock()
    edits: dict[str, float] = {}

    def frames() -> Iterator[SceneFrame]:
        t0 = clock.now()
        for k in range(1, int(3.6 * HZ) + 1):
            t = k / HZ
            clock.sleep_until(t0 + t)
            if k == int(1.2 * HZ):  # a broken save first: the running version plays on
                _save(path, SCRIPT.replace('phrase("C4")', 'phrase("C4"'))
                edits["broken"] = t
            if k == int(2.0 * HZ):  # then the composer's fix: the phrase is now E4
                _save(path, SCRIPT.replace('phrase("C4")', 'phrase("E4")'))
                edits["fixed"] = t
            hand = (-0.3, 1.95, 2.0) if (t % CUE_S) < CUE_S / 2 else (-0.3, 0.9, 2.0)
            yield frame(t0 + t, {0: body(HandLeft=hand)}, new=(0,) if k == 1 else ())

    with caplog.at_level(logging.INFO):
        perf.run(frames(), clock)
    notes = [(t, f["pitch"]) for t, e, f in events if e == "note"]
    assert notes and all(p == 60 for t, p in notes if t < edits["fixed"])  # C4 through the broken save
    after = [p for t, p in notes if t > edits["fixed"]]
    # Within one cue of the fix: at most the cue under way when it was saved is the old phrase.
    assert after and after.count(60) <= 1 and after[-1] == 64 and set(after[1:]) == {64}
    assert "not reloading, the script is broken" in caplog.text
    (edit,) = [f for _, e, f in events if e == "edit"]
    assert edit["section"] == "one" and edit["changed"] == ["phrases a"]
    assert "--watch: 'one' now plays the edit" in caplog.text and "phrases a" in caplog.text
    # The gesture kept its state: no extra firing at the swap, one per cue throughout.
    triggers = [t for t, e, f in events if e == "trigger"]
    gaps = [b - a for a, b in zip(triggers, triggers[1:])]
    assert all(abs(g - CUE_S) < 2.5 / HZ for g in gaps), gaps


def test_an_edit_swaps_cue_actions_mappings_and_loops_and_keeps_the_gestures(tmp_path: Path) -> None:
    from kuatro.clock import VirtualClock
    from kuatro.sound import ControlEvent, NoteEvent

    from ..piece.test_performance import Recorder

    first = SCRIPT.replace(
        'Section("one", when(up, play("a", quantise=None))',
        'Section("one", loop(phrase("D2*2"), name="bass"), when(up, play("a", quantise=None))',
    )
    second = SCRIPT.replace(
        'phrases={"a": phrase("C4")}',
        'phrases={"a": phrase("C4"), "b": phrase("G4")}, '
        'controls=[control(cc=74, source=height("HandLeft"), range=(0.8, 2.0), smooth_s=0, name="reach")]',
    ).replace('when(up, play("a", quantise=None))', 'when(up, play("b", quantise=None))')
    path = tmp_path / "live.py"
    path.write_text(first)
    edited = tmp_path / "edited.py"
    edited.write_text(second)
    swap = {"at": 1.0}
    perf_holder: list[Performance] = []

    def reload():  # type: ignore[no-untyped-def]
        if perf_holder and perf_holder[0].status.t >= swap["at"] and "done" not in swap:
            swap["done"] = 1.0
            return load_piece(str(edited))
        return None

    events: list[tuple[float, str, dict]] = []
    rec = Recorder()
    perf = Performance(load_piece(str(path)), reload=reload, views=[rec], strict=True)
    perf_holder.append(perf)
    perf.subscribe(lambda t, e, f: events.append((t, e, f)))
    gesture = perf.piece.sections[0].cues[0].gesture

    def frames() -> Iterator[SceneFrame]:
        for k in range(1, int(3.0 * HZ) + 1):
            t = k / HZ
            hand = (-0.3, 1.95, 2.0) if (t % CUE_S) < CUE_S / 2 else (-0.3, 0.9, 2.0)
            yield frame(t, {0: body(HandLeft=hand)}, new=(0,) if k == 1 else ())

    perf.run(frames(), VirtualClock(0.0))
    (edit,) = [f for _, e, f in events if e == "edit"]
    assert (
        "cue 1 (up) → b" in edit["changed"] and "mappings reach" in edit["changed"] and "loops none" in edit["changed"]
    )
    assert perf.section is not None and perf.section.cues[0].gesture is gesture  # the running gesture, kept
    t_edit = next(t for t, e, _ in events if e == "edit")
    notes = [e for e in rec.played if isinstance(e, NoteEvent)]
    assert {n.pitch for n in notes if n.t > t_edit + CUE_S} == {67}  # G4 only, and the loop stopped
    assert any(n.pitch == 38 for n in notes if n.t < t_edit)
    assert any(isinstance(e, ControlEvent) and e.control == 74 and e.t > t_edit for e in rec.played)
