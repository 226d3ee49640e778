"""What a performance went without (issue 18): a sensor away for a while, then every sensor, on
the in-process pipeline with the real fusion core and a virtual clock. The end summary and the
events name each outage as the server's log tells it."""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from kuatro.bodyframe import BodyFrame
from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.piece.loader import load_piece_file
from kuatro.piece.outages import Outage
from kuatro.piece.performance import Performance
from kuatro.sensor import Sensor
from kuatro.server.pipeline import Pipeline
from kuatro.sim.sensor import SimulatedSensor
from kuatro.view import Show

MINIMAL = Path(__file__).resolve().parents[2] / "examples" / "minimal_piece.py"


class Away(Sensor):
    """A simulated sensor whose client sends nothing from ``gone`` to ``back`` (clock seconds):
    unplugged, frozen or restarting, as far as the fusion can tell."""

    name = "away"

    def __init__(self, inner: SimulatedSensor, gone: float, back: float) -> None:
        super().__init__(client_id=inner.client_id)
        self.inner, self.gone, self.back = inner, gone, back

    def device_type(self, client_id: str) -> str:
        return self.inner.device_type(client_id)

    def _frames(self, clock) -> Iterator[BodyFrame]:
        for frame in self.inner.frames(clock):
            if not self.gone <= frame.t < self.back:
                yield frame


class Empty(Away):
    """A simulated sensor that sees nobody from ``gone`` to ``back``: the dancer left every
    sensor's view (each sensor says she is lost)."""

    def _frames(self, clock) -> Iterator[BodyFrame]:
        for frame in self.inner.frames(clock):
            if self.gone <= frame.t < self.back:
                frame = replace(
                    frame,
                    ids=frame.ids[:0],
                    positions=frame.positions[:0],
                    confidence=frame.confidence[:0],
                    hands=frame.hands[:0],
                    parts=None if frame.parts is None else frame.parts[:0],
                )
            yield frame


def perform(
    away: dict[int, tuple[float, float]], seconds: float = 9.0, kind: type[Away] = Away
) -> tuple[Performance, list]:
    sensors = [SimulatedSensor(f"sensors=2,index={i},dancers=1", seed=7) for i in (0, 1)]
    core = FusionCore(sensors[0].scene.true_calibration("sim0"))
    feeds = [kind(s, *away[i]) if i in away else s for i, s in enumerate(sensors)]
    events: list = []
    clock = VirtualClock(0.0)
    performance = Performance(
        load_piece_file(MINIMAL), listeners=[lambda t, e, f: events.append((t, e, f))], show=Show(core=core)
    )
    performance.run(Pipeline(core, feeds, clock).frames(seconds), clock, duration_s=seconds)
    return performance, [(t, f) for t, e, f in events if e == "outage"]


def spans(summary: str, what: str) -> list[tuple[float, float, float]]:
    pattern = rf"{re.escape(what)} from ([\d.]+) s to ([\d.]+) s \(([\d.]+) s\)"
    return [tuple(map(float, m)) for m in re.findall(pattern, summary)]


def test_a_client_away_for_three_seconds_is_named_with_its_silence():
    performance, events = perform({1: (3.0, 6.0)})
    (start, end, seconds), *more = spans(performance.summary, "client 'sim1' silent")
    assert not more
    assert start == pytest.approx(3.0, abs=0.1) and end == pytest.approx(6.0, abs=0.1)
    assert seconds == pytest.approx(3.0, abs=0.1)
    assert "no input" not in performance.summary  # the other sensor saw the dancer throughout
    (t, fields), *_ = events
    assert fields["client"] == "sim1" and fields["to_end"] is False
    assert fields["from"] == pytest.approx(3.0, abs=0.1) and fields["to"] == pytest.approx(6.0, abs=0.1)
    assert t >= fields["to"]  # said when it ended: the events stay in time order


def test_every_sensor_away_is_no_input_and_each_client_silent():
    performance, events = perform({0: (3.0, 5.0), 1: (3.0, 5.0)})
    ((start, end, seconds),) = spans(performance.summary, "no input")
    assert start == pytest.approx(3.0, abs=0.1) and end == pytest.approx(5.0, abs=0.1)
    assert seconds == pytest.approx(2.0, abs=0.1)
    for cid in ("sim0", "sim1"):
        assert len(spans(performance.summary, f"client '{cid}' silent")) == 1
    assert sorted(str(f["client"]) for _, f in events) == ["None", "sim0", "sim1"]


def test_a_client_that_never_comes_back_is_silent_to_the_end():
    performance, events = perform({1: (6.0, 99.0)})
    assert re.search(r"client 'sim1' silent from 6\.0 s to the end \(3\.0 s\)", performance.summary)
    assert [f["to_end"] for _, f in events] == [True]


def test_a_short_gap_is_no_outage():
    performance, events = perform({0: (3.0, 3.5), 1: (3.0, 3.5)})
    assert events == []
    assert "no input" not in performance.summary and "silent" not in performance.summary


def test_a_dancer_out_of_every_sensors_view_is_no_input_outage():
    """Her sensors said she was lost: no body went unheard, so no "no input"; each client sent
    no skeleton meanwhile, which the summary says as the server's log does ("silent")."""
    performance, events = perform({0: (3.0, 6.0), 1: (3.0, 6.0)}, kind=Empty)
    assert "no input" not in performance.summary
    assert sorted(str(f["client"]) for _, f in events) == ["sim0", "sim1"]


def test_an_outage_to_the_end_spans_the_frames_and_is_said_at_the_end():
    """The notes ring out after the last frame: that is no outage, but the event that says the
    outage comes at the performance's end, after every event before it."""
    from types import SimpleNamespace

    from kuatro.piece.outages import Outages

    core = SimpleNamespace(stats=SimpleNamespace(frames_in=0), tracks={("a", 0): 0}, clients={})
    said: list[tuple[float, dict]] = []
    outages = Outages(core, lambda t, event, **fields: said.append((t, fields)), lambda t: t)
    for k in range(1, 31):  # input for 1 s, then none for 3 s of frames with the body still held
        core.stats.frames_in += k <= 10
        outages.update(k / 10)
    outages.finish(7.0)  # 4 s of ringing out after the last frame
    ((t, fields),) = said
    assert t == 7.0 and fields["from"] == 1.0 and fields["to"] == 3.0 and fields["to_end"] is True


def test_the_words_of_an_outage():
    assert Outage(12.3, 15.8).words() == "no input from 12.3 s to 15.8 s (3.5 s)"
    assert Outage(0.0, 1.9).words() == "no input from the start to 1.9 s (1.9 s)"
    assert Outage(1.0, 4.0, "sim1", to_end=True).words() == "client 'sim1' silent from 1.0 s to the end (3.0 s)"
