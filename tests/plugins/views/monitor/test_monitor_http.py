"""The monitor without a browser: /api/state, the event stream, the calibration controls, the key
and input validation, against a real HTTP server on loopback fed by a replayed two-sensor take."""

from __future__ import annotations

import http.client
import json
import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kuatro.calibration.file import load_calibration
from kuatro.errors import ConfigError
from kuatro.fusion.core import FusionCore
from kuatro.plugins.views.monitor import MonitorView
from kuatro.plugins.views.monitor.state import client_state
from kuatro.viewhost import Show, ViewHost
from monitor_harness import LiveShow


@pytest.fixture(scope="module")
def show(tmp_path_factory):
    with LiveShow(60.0, speed=8.0, tmp_path=tmp_path_factory.mktemp("monitor")) as s:
        s.wait_until(22.0)
        yield s


def test_state_shows_both_clients_receiving_with_their_rates(show):
    status, state = show.request("GET", "/api/state")
    assert status == 200
    assert {c["id"] for c in state["clients"]} == {"sim0", "sim1"}
    for c in state["clients"]:
        assert c["state"] == "receiving"
        assert 25.0 <= c["fps"] <= 35.0  # the simulator's 30 fps
        assert 0.0 <= c["last_frame_age_s"] < 0.5
        assert c["loss"] is not None and c["loss"] < 0.2
        assert set(c) >= {"id", "type", "state", "fps", "last_frame_age_s", "rms_m"}
    assert state["headline"]["online"] == 2 and state["headline"]["registered"] == 2
    assert state["people"] and all(len(p["position"]) == 3 for p in state["people"])
    assert state["piece"] is None  # a server, not a performance
    assert isinstance(state["views"], list) and isinstance(state["calibration"], dict)
    # each sensor's view of the dancer, in the output frame, 25 joints (null where unseen)
    views = state["skeletons"]["sensors"]
    assert {v["client"] for v in views} == {"sim0", "sim1"}
    assert all(len(v["joints"]) == 25 for v in views)
    assert len(state["bones"]) == 24


def test_event_stream_sends_new_snapshots_at_a_throttled_rate(show):
    conn = http.client.HTTPConnection(*show.address, timeout=10)
    conn.request("GET", "/events")
    response = conn.getresponse()
    assert response.status == 200
    assert response.getheader("Content-Type") == "text/event-stream"
    snapshots = []
    t_first = None
    while len(snapshots) < 6:
        line = response.fp.readline()
        if line.startswith(b"data: "):
            state = json.loads(line[6:])
            snapshots.append(state)
            t_first = state["t"] if t_first is None else t_first
    conn.close()
    times = [s["t"] for s in snapshots]
    assert times == sorted(times) and len(set(times)) == len(times)
    # at most 10 snapshots a second of the show's clock (the default hz)
    gaps = [b - a for a, b in zip(times[1:], times[2:])]
    assert min(gaps) >= 0.1 - 1e-6


def test_a_closed_reader_does_not_stop_the_loop(show):
    sock = socket.create_connection(show.address)
    sock.sendall(b"GET /events HTTP/1.1\r\nHost: x\r\n\r\n")
    sock.close()  # gone before reading anything
    before = show.t
    show.wait_until(before + 1.0, timeout=20)
    assert show.request("GET", "/api/state")[0] == 200


def test_a_reader_that_never_reads_does_not_slow_the_loop(show):
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(show.address)
    sock.sendall(b"GET /events HTTP/1.1\r\nHost: x\r\n\r\n")
    try:
        published = show.monitor.published
        show.wait_until(show.t + 3.0, timeout=30)  # its buffers fill after a few snapshots
        assert show.monitor.published >= published + 20  # the loop went on, publishing
        assert show.request("GET", "/api/state")[0] == 200
    finally:
        sock.close()


def test_calibrate_then_accept_writes_the_file_and_uses_it(show, tmp_path):
    status, answer = show.request("POST", "/api/calibrate", {"seconds": 15})
    assert status == 200, answer
    by_id = {s["id"]: s for s in answer["sensors"]}
    assert set(by_id) == {"sim0", "sim1"}
    moved = next(s for s in by_id.values() if not s["reference"])
    # uncalibrated sensors disagree by metres; the fit brings them within centimetres
    assert moved["before_rms_m"] > 0.5 and moved["after_rms_m"] < 0.1
    status, state = show.request("GET", "/api/state")
    assert state["calibration"]["proposal"]["reference"] == answer["reference"]
    status, saved = show.request("POST", "/api/calibration/save", {})
    assert status == 200, saved
    cal = load_calibration(saved["saved"])
    assert set(cal.sensors) == {"sim0", "sim1"} and cal.stage is not None
    # the core uses it from the next frame: the two views of the dancer fuse into one person
    show.wait_until(show.t + 3.0)
    status, state = show.request("GET", "/api/state")
    assert state["calibration"]["proposal"] is None and state["calibration"]["saved"]["path"] == saved["saved"]
    assert state["calibration"]["stage"] is True and state["stage"]["floor"] is True
    assert len(state["people"]) == 1
    assert show.core.calibration.sensors[moved["id"]].method == "kabsch"
    # nothing left to save or discard
    assert show.request("POST", "/api/calibration/save", {})[0] == 409
    assert show.request("POST", "/api/calibration/discard", {})[0] == 409


def test_discard_keeps_the_calibration_in_use(show):
    before = show.core.calibration
    status, _ = show.request("POST", "/api/calibrate", {"seconds": 10})
    assert status == 200
    status, answer = show.request("POST", "/api/calibration/discard")
    assert status == 200 and answer == {"discarded": True}
    assert show.core.calibration is before
    assert show.request("GET", "/api/state")[1]["calibration"]["proposal"] is None


def test_live_recalibration_turns_on_and_off(show):
    status, answer = show.request("POST", "/api/recalibration", {"enabled": True})
    assert status == 200 and answer == {"live_recalibration": True}
    assert show.core.monitor is not None
    status, answer = show.request("POST", "/api/recalibration", {"enabled": False})
    assert status == 200 and answer == {"live_recalibration": False}
    assert show.core.monitor is None


@pytest.mark.parametrize(
    "body, status",
    [
        ({"seconds": 0}, 422),
        ({"seconds": 100000}, 422),
        ({"seconds": -5}, 422),
        ({"seconds": "20"}, 400),
        ({"seconds": True}, 400),
        ({"seconds": None}, 400),
        ({}, 400),
        ({"seconds": 5, "method": "ga"}, 400),
        ([20], 400),
        ("20", 400),
    ],
)
def test_calibrate_rejects_bad_bodies(show, body, status):
    code, answer = show.request("POST", "/api/calibrate", body)
    assert code == status and isinstance(answer["error"], str) and answer["error"]


@pytest.mark.parametrize(
    "raw, headers, status",
    [
        (b"{not json", {}, 400),
        (b'{"seconds": NaN}', {}, 400),
        (b"\xff\xfe", {}, 400),
        (b"x" * 5000, {}, 413),
        (b'{"seconds": 5}', {"Content-Type": "text/html"}, 415),
        (b"[" * 2000 + b"]" * 2000, {}, 400),
    ],
)
def test_bad_raw_bodies_get_json_errors(show, raw, headers, status):
    code, answer = show.request("POST", "/api/calibrate", raw=raw, headers=headers)
    assert code == status and "error" in answer


def test_unknown_paths_and_methods(show):
    assert show.request("GET", "/api/nothing")[0] == 404
    assert show.request("GET", "/static/../../etc/passwd")[0] == 404
    assert show.request("POST", "/api/state", {})[0] == 405
    assert show.request("GET", "/api/calibrate")[0] == 405
    assert show.request("DELETE", "/api/state")[0] == 405
    assert show.request("POST", "/api/recalibration", {"enabled": "yes"})[0] == 400
    assert show.request("POST", "/api/calibration/save", {"x": 1})[0] == 400
    status, page = show.request("GET", "/")
    assert status == 200 and b"<canvas" in page and b"__KEY_QUERY__" not in page
    assert show.request("GET", "/static/monitor.js")[0] == 200


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.recursive(
        st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | st.text(max_size=20),
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
        max_leaves=12,
    )
)
def test_no_json_body_crashes_the_monitor(show, body):
    for path in ("/api/calibrate", "/api/recalibration", "/api/calibration/discard"):
        code, answer = show.request("POST", path, raw=json.dumps(body).encode())
        assert code < 500, (path, body, answer)
        if code >= 400:
            assert answer["error"]
        elif path == "/api/calibrate":  # a valid request: wait is over, drop what it made
            show.request("POST", "/api/calibration/discard")
    assert not show.errors


def test_client_states():
    assert client_state(0.2, 5.0) == "receiving"
    assert client_state(1.5, 5.0) == "silent"
    assert client_state(5.0, 5.0) == "gone"
    assert client_state(float("inf"), 5.0) == "gone"


def test_a_silent_client_turns_silent_then_gone(tmp_path):
    with LiveShow(30.0, speed=8.0, tmp_path=tmp_path, options={"gone_s": 3.0}) as s:
        s.wait_until(4.0)
        s.silenced.add("sim1")
        stopped = s.t
        s.wait_until(stopped + 1.6)
        states = {c["id"]: c["state"] for c in s.request("GET", "/api/state")[1]["clients"]}
        assert states == {"sim0": "receiving", "sim1": "silent"}
        s.wait_until(stopped + 3.6)
        state = s.request("GET", "/api/state")[1]
        assert {c["id"]: c["state"] for c in state["clients"]} == {"sim0": "receiving", "sim1": "gone"}
        assert state["headline"]["online"] == 1 and state["headline"]["registered"] == 2


# ------------------------------------------------------------------ the key


def test_key_is_required_for_every_request(tmp_path):
    with LiveShow(10.0, speed=8.0, tmp_path=tmp_path, options={"key": "s3cret"}) as s:
        s.wait_until(1.0)
        for method, path in [
            ("GET", "/"),
            ("GET", "/api/state"),
            ("GET", "/events"),
            ("GET", "/static/monitor.js"),
            ("POST", "/api/calibrate"),
            ("POST", "/api/calibration/save"),
        ]:
            code, answer = s.request(method, path, {"seconds": 5} if method == "POST" else None)
            assert code == 401 and "key" in answer["error"]
            code, _ = s.request(method, path + "?key=wrong", {"seconds": 5} if method == "POST" else None)
            assert code == 401
        assert s.request("GET", "/api/state", headers={"X-Kuatro-Key": "s3cret"})[0] == 200
        assert s.request("GET", "/api/state?key=s3cret")[0] == 200
        assert s.request("GET", "/api/state", headers={"Authorization": "Bearer s3cret"})[0] == 200
        status, page = s.request("GET", "/?key=s3cret")
        assert status == 200 and b'monitor.js?key=s3cret"' in page
        code, answer = s.request("POST", "/api/calibration/discard", {}, headers={"X-Kuatro-Key": "s3cret"})
        assert code == 409  # authorised; nothing to discard


def test_beyond_loopback_needs_a_key():
    host = ViewHost([MonitorView("0.0.0.0:0")], strict=True, show=Show(core=FusionCore()))
    with pytest.raises(ConfigError, match="beyond loopback.*key"):
        host.open()
    view = MonitorView("0.0.0.0:0,key=abc")
    with ViewHost([view], strict=True, show=Show(core=FusionCore())):
        assert view.httpd is not None


def test_bad_options_are_config_errors():
    for argument in ("127.0.0.1:99999", "8080,hz=100", "8080,history_s=1", "8080,colour=red", "nope"):
        with pytest.raises(ConfigError):
            MonitorView(argument)


def test_a_port_in_use_is_a_clear_error():
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    try:
        host = ViewHost([MonitorView(str(port))], strict=True, show=Show(core=FusionCore()))
        with pytest.raises(ConfigError, match="cannot listen"):
            host.open()
    finally:
        busy.close()


def test_closing_ends_open_streams():
    view = MonitorView("0")
    host = ViewHost([view], strict=True, show=Show(core=FusionCore()))
    host.open()
    conn = http.client.HTTPConnection(*view.httpd.server_address[:2], timeout=5)
    conn.request("GET", "/events")
    response = conn.getresponse()
    assert response.fp.readline().startswith(b"retry")
    t0 = time.monotonic()
    host.close()
    while response.fp.readline():
        pass  # the stream ends instead of hanging
    assert time.monotonic() - t0 < 5
    conn.close()


def test_a_number_that_is_not_finite_is_sent_as_null():
    from kuatro.plugins.views.monitor.http import encode_state

    assert json.loads(encode_state({"a": [1.0, float("nan")], "b": {"c": float("inf")}, "d": "NaN"})) == {
        "a": [1.0, None],
        "b": {"c": None},
        "d": "NaN",
    }


def test_an_unknown_calibration_method_is_a_config_error():
    from kuatro.registry import load_plugins

    hook = load_plugins(entry_points=False).pm.hook
    host = ViewHost([MonitorView("0,method=nosuch")], strict=True, show=Show(core=FusionCore(), hook=hook))
    with pytest.raises(ConfigError, match="views.monitor.method: no calibration method 'nosuch' .*kabsch"):
        host.open()


def test_without_plugins_calibrate_says_why():
    view = MonitorView("0")
    with ViewHost([view], strict=True, show=Show(core=FusionCore())):
        future = view.hub.ask("calibrate", {"seconds": 5.0})  # what POST /api/calibrate asks
        view.tick(0.0)  # the loop services the request
        status, body = future.result(timeout=5)
    assert status == 409 and "no plugins" in body["error"]
