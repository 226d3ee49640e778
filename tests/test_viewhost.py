"""The view host's contract (kuatro/viewhost.py): show first, open before anything, one close,
guarded calls, strict mode for tests."""

from __future__ import annotations

import pytest

from kuatro.errors import ConfigError
from kuatro.scene import SceneFrame
from kuatro.sound import NoteEvent, SoundEvent
from kuatro.view import View
from kuatro.viewhost import Show, ViewHost


class Calls(View):
    """Remembers every call the host makes, in order."""

    name = "calls"
    accepts_sound = True

    def __init__(self, log: list[tuple[str, str]] | None = None, fail_in: str = "") -> None:
        super().__init__()
        self.log = log if log is not None else []
        self.fail_in = fail_in
        self.shown: Show | None = None

    def _record(self, what: str) -> None:
        self.log.append((self.name, what))
        if what == self.fail_in:
            raise RuntimeError(f"{self.name} broke in {what}")

    def open(self) -> None:
        self.shown = self.show
        self._record("open")

    def _update(self, frame: SceneFrame) -> None:
        self._record("update")

    def _play(self, event: object) -> None:
        self._record("play")

    def _tick(self, t: float) -> None:
        self._record("tick")

    def close(self) -> None:
        self._record("close")


class Quiet(Calls):
    name = "quiet"
    accepts_sound = False
    accepts_scene = False


NOTE = NoteEvent(t=0.0, pitch=60, velocity=80, duration_s=0.5)


def run_host(host: ViewHost) -> None:
    with host:
        host.update(SceneFrame.empty(0.0))
        host.play(NOTE)
        host.tick(0.0)


def test_show_is_set_then_open_then_calls_then_one_close():
    show = Show(calibration_path="room.yaml")
    view = Calls()
    host = ViewHost([view], show=show)
    run_host(host)
    host.close()  # a second close does nothing
    assert view.shown is show and show.views == [view]
    assert [what for _, what in view.log] == ["open", "update", "play", "tick", "close"]


def test_views_get_only_what_they_accept():
    log: list[tuple[str, str]] = []
    run_host(ViewHost([Quiet(log)]))
    assert [what for _, what in log] == ["open", "tick", "close"]


@pytest.mark.parametrize("fail_in", ["open", "update", "play", "tick"])
def test_a_failing_view_is_closed_once_and_disabled_while_the_others_go_on(fail_in, caplog):
    log: list[tuple[str, str]] = []
    broken, good = Calls(log, fail_in=fail_in), Quiet(log)
    broken.name = "broken"
    host = ViewHost([broken, good])
    run_host(host)
    host.tick(1.0)  # after close: nobody is called
    mine = [what for name, what in log if name == "broken"]
    assert mine[-1] == "close" and mine.count("close") == 1
    assert mine.index(fail_in) == len(mine) - 2  # nothing between the failure and its close
    assert [what for name, what in log if name == "quiet"] == ["open", "tick", "close"]
    assert host.failed == [broken]
    assert f"view broken failed in {fail_in}" in caplog.text


def test_strict_hosts_re_raise():
    host = ViewHost([Calls(fail_in="update")], strict=True)
    with pytest.raises(RuntimeError, match="broke in update"):
        run_host(host)


def test_a_view_that_cannot_open_its_port_stops_the_show_before_it_starts():
    log: list[tuple[str, str]] = []

    class NoPort(Calls):
        name = "noport"

        def open(self) -> None:
            raise ConfigError("views.noport: no such port")

    first = Calls(log)
    host = ViewHost([first, NoPort(log)])
    with pytest.raises(ConfigError, match="no such port"):
        host.open()
    assert log == [("calls", "open"), ("calls", "close")]


def test_a_view_added_to_an_open_host_is_opened_at_once():
    host = ViewHost()
    host.open()
    late = Calls()
    host.add(late)
    host.tick(0.0)
    host.close()
    assert [what for _, what in late.log] == ["open", "tick", "close"]


class Times(View):
    """Remembers the times the host hands it."""

    name = "times"
    accepts_sound = True

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[tuple[str, float]] = []

    def _update(self, frame: SceneFrame) -> None:
        self.seen.append(("update", frame.t))

    def _play(self, event: SoundEvent) -> None:
        self.seen.append(("play", event.t))

    def _tick(self, t: float) -> None:
        self.seen.append(("tick", t))


def test_views_get_show_time_from_t0():
    """Clock times in, show time out: ``t - show.t0`` for frames, events and ticks."""
    view = Times()
    t0 = 1_798_079_616.0  # a Unix time: as an OSC float32 it would be 1798079616.000000 for ever
    with ViewHost([view], strict=True, show=Show(t0=t0)) as host:
        host.update(SceneFrame.empty(t0 + 0.25))
        host.play(NoteEvent(t=t0 + 0.5, pitch=60, velocity=80, duration_s=0.5))
        host.tick(t0 + 0.75)
    assert view.seen == [("update", 0.25), ("play", 0.5), ("tick", 0.75)]


def test_without_t0_the_times_are_show_time_already():
    view = Times()
    with ViewHost([view], strict=True) as host:  # as under kuatro perform: performance time
        host.update(SceneFrame.empty(3.0))
        host.tick(3.0)
    assert view.seen == [("update", 3.0), ("tick", 3.0)]
