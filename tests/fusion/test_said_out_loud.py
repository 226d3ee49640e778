"""Identity said out loud, and the log of an unattended show (issue 18): a client id the
calibration does not name (with a did-you-mean), calibration entries that never register, one id
from two addresses, a same-host sender on another port (SPEC §9), and one line per state change."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from bodies import body_at, joints
from kuatro.calibration.file import CalibrationSet, SensorCalibration
from kuatro.fusion.core import REGISTER_GRACE_S, SILENT_S, FusionCore

A, B = "127.0.0.1:5000", "127.0.0.1:5001"


def calibration(*ids: str) -> CalibrationSet:
    return CalibrationSet(reference=ids[0], sensors={i: SensorCalibration(np.eye(4)) for i in ids[1:]})


def register(core: FusionCore, cid: str, t: float, sender: str = A) -> None:
    core.receive("/registerDevice", (cid, "kinect2"), timetag=None, arrival_t=t, sender=sender)


def frame(core: FusionCore, cid: str, t: float, sender: str = A, x: float = 0.0, user: int = 0) -> None:
    address, args = joints(cid, user, body_at(x, 2.0))
    core.receive(address, args, timetag=t, arrival_t=t, sender=sender)


def lines(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records]


def test_a_client_id_not_in_the_calibration_is_named_with_a_did_you_mean(caplog):
    core = FusionCore(calibration("left", "right"))
    with caplog.at_level(logging.INFO, logger="kuatro.fusion.core"):
        register(core, "rigth", 0.0)
        register(core, "left", 0.0, B)
    warned = [line for line in lines(caplog) if "not in the calibration" in line]
    assert len(warned) == 1 and "'rigth'" in warned[0] and "did you mean 'right'?" in warned[0]


def test_no_calibration_means_no_warning(caplog):
    core = FusionCore()
    with caplog.at_level(logging.WARNING, logger="kuatro.fusion.core"):
        register(core, "left", 0.0)
        for k in range(200):
            core.step(k * 0.05)
    assert not any("calibration" in line for line in lines(caplog))


def test_calibration_entries_that_never_register_are_named_once_after_the_grace(caplog):
    core = FusionCore(calibration("sim0", "sim1"))
    with caplog.at_level(logging.WARNING, logger="kuatro.fusion.core"):
        register(core, "sim0", 0.0)
        t = 0.0
        while t < REGISTER_GRACE_S - 0.2:
            frame(core, "sim0", t)
            core.step(t)
            t += 1 / 30
        assert not any("not registered" in line for line in lines(caplog))
        while t < REGISTER_GRACE_S + 3:
            frame(core, "sim0", t)
            core.step(t)
            t += 1 / 30
    missing = [line for line in lines(caplog) if "not registered" in line]
    assert len(missing) == 1 and "'sim1'" in missing[0] and "'sim0'" not in missing[0]


def test_one_id_from_two_addresses_the_second_is_refused_until_the_first_is_silent(caplog):
    core = FusionCore()
    t = 0.0
    register(core, "left", t, A)
    with caplog.at_level(logging.INFO, logger="kuatro.fusion.core"):
        for k in range(60):  # both stream: a copy-pasted launch script
            t = k / 30
            if k == 10:
                register(core, "left", t, B)
            frame(core, "left", t, A, x=0.0)
            if k >= 10:
                frame(core, "left", t + 0.001, B, x=0.02)
                if k % 15 == 0:
                    register(core, "left", t, B)  # it re-registers, as clients do
            core.step(t + 0.002)
        assert core.clients["left"].sender == A
        assert core.stats.bad["wrong-sender"] >= 45 and core.stats.bad["client-id-taken"] >= 2
        assert len(core.identity.persons) == 1  # no ghost
        twice = [line for line in lines(caplog) if "two addresses at once" in line]
        assert len(twice) == 1 and f"{B} refused until {A} has been silent" in twice[0]
        for k in range(60, 90):  # the first process is stopped: the second may take over
            t = k / 30
            register(core, "left", t, B)
            frame(core, "left", t + 0.001, B, x=0.02)
            core.step(t + 0.002)
    assert core.clients["left"].sender == B


def test_a_restarted_client_takes_over_at_once():
    core = FusionCore()
    register(core, "left", 0.0, A)
    frame(core, "left", 0.0, A)
    register(core, "left", 0.05, B)  # the old process is gone: it never sends again
    frame(core, "left", 0.06, B, x=0.01)
    assert core.stats.bad == {} and core.clients["left"].frames == 2


def test_a_same_host_sender_on_another_port_cannot_feed_a_streaming_client(caplog):
    core = FusionCore()
    register(core, "left", 0.0, A)
    for k in range(30):
        t = k / 30
        frame(core, "left", t, A)
        if k >= 2:  # the client streams (one message from a port is no stream: liblo's oscsend)
            frame(core, "left", t + 0.001, "127.0.0.1:6666", x=1.5, user=7)  # another port, same host
        core.step(t + 0.002)
    assert core.stats.bad["wrong-sender"] == 28
    assert list(core.tracks) == [("left", 0)] and len(core.identity.persons) == 1


def test_one_line_per_state_change_silent_back_and_people(caplog):
    core = FusionCore()
    register(core, "left", 0.0, A)
    with caplog.at_level(logging.INFO, logger="kuatro.fusion.core"):
        t = 0.0
        for k in range(300):  # 10 s: data, 3 s of silence, data again
            t = k / 30
            if not 3.0 <= t < 6.0:
                frame(core, "left", t, A)
                if t < 3.0:
                    frame(core, "left", t, A, x=1.5, user=1)
            core.step(t + 0.002)
    got = lines(caplog)
    assert sum(f"client 'left' silent for {SILENT_S:g} s" in line for line in got) == 1
    assert sum("client 'left' sending again after 3.0 s" in line for line in got) == 1
    people = [line for line in got if line.startswith("people:")]
    assert people[0] == "people: 2 (was 0)" and "people: 0" in " ".join(people) and people[-1].startswith("people: 1")
    assert len(people) <= 4
