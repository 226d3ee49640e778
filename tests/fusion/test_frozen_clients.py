"""The frozen-client split (issue 18): both clients SIGSTOPped and resumed; once in four tries
the dancer became two persons 1 cm apart for 37 s and more. The mechanism, reproduced here
without processes: a resumed client catches up on the frames it missed (old stamps, old
positions, faster than real time) while the other is already current; the dancer has moved more
than the match gate in between, so the late one's track starts a second person, follows it as
it catches up, and keeps it (the existing assignment wins unless another person is 0.3 m
closer): nothing joined two persons seen by different sensors once their bodies were one again."""

from __future__ import annotations

import numpy as np

from bodies import body_at, joints
from kuatro.fusion.core import FusionCore

A, B = "127.0.0.1:5000", "127.0.0.1:5001"


def send(core: FusionCore, cid: str, sender: str, x: float, stamp: float, arrival: float) -> None:
    address, args = joints(cid, 0, body_at(x, 2.0) + (0.01 if cid == "b" else 0.0))  # 1 cm apart
    core.receive(address, args, timetag=stamp, arrival_t=arrival, sender=sender)


def run(freeze_s: float, catch_up: bool, b_later_s: float = 0.0) -> list[int]:
    """People counts per step after the resume. ``catch_up``: b replays its missed frames from
    where it stopped at twice real time, once it resumes ``b_later_s`` after a."""
    core = FusionCore()
    for cid, sender in (("a", A), ("b", B)):
        core.receive("/registerDevice", (cid, "kinect2"), timetag=None, arrival_t=0.0, sender=sender)
    t, x = 0.0, 0.0
    for _ in range(60):  # 2 s walking at 0.6 m/s
        t += 1 / 30
        x += 0.02
        send(core, "a", A, x, t + 100.0, t)  # each client has its own clock
        send(core, "b", B, x, t - 50.0, t + 0.002)
        core.step(t + 0.004)
    assert len(core.identity.persons) == 1
    before_x, before_t = x, t
    t += freeze_s  # both frozen; the dancer goes on walking
    x += 0.6 * freeze_s
    counts = []
    bx, bt = before_x, before_t
    resume_b = t + b_later_s
    for _ in range(240):
        t += 1 / 30
        x += 0.02
        if t >= resume_b:
            if catch_up and bx < x:
                for _ in range(2):  # two missed frames a step, with their own stamps
                    bx, bt = bx + 0.02, bt + 1 / 30
                    send(core, "b", B, bx, bt - 50.0, t + 0.002)
            else:
                bx = x
                send(core, "b", B, x, t - 50.0, t + 0.002)
        send(core, "a", A, x, t + 100.0, t)
        counts.append(len(core.step(t + 0.004).user_ids))
    return counts


def test_frozen_clients_resumed_make_one_person_again():
    for freeze_s in (0.5, 1.5, 3.0):
        for catch_up in (False, True):
            for b_later_s in (0.0, 1.5):
                counts = run(freeze_s, catch_up, b_later_s)
                assert counts[-60:] == [1] * 60, (freeze_s, catch_up, b_later_s, counts)


def test_two_people_each_seen_by_one_sensor_only_stay_two():
    """The join is for one body seen by two sensors: two dancers close together whom one
    sensor sees both of stay two."""
    core = FusionCore()
    for cid, sender in (("a", A), ("b", B)):
        core.receive("/registerDevice", (cid, "kinect2"), timetag=None, arrival_t=0.0, sender=sender)
    t = 0.0
    for _ in range(60):
        t += 1 / 30
        for user, x in ((0, 0.0), (1, 0.12)):  # a hug: 12 cm apart
            for cid, sender in (("a", A), ("b", B)):
                address, args = joints(cid, user, body_at(x, 2.0))
                core.receive(address, args, timetag=t, arrival_t=t, sender=sender)
        frame = core.step(t + 0.004)
    assert len(frame.user_ids) == 2 and np.isfinite(frame.positions).all()
