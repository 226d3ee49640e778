"""The plugin seam (kuatro/faces.py): the real core, server and performance have every member
their faces promise, nested faces included; views get show time from 0 under a server, so no OSC
message carries a Unix time as float32; a performance's subscription ends when asked."""

from __future__ import annotations

import inspect
import socket
from typing import Any

import numpy as np
import pytest

import kuatro
from bodies import STANDING, joints
from kuatro import faces
from kuatro.clock import VirtualClock
from kuatro.fusion.core import FusionCore
from kuatro.piece.api import Piece, Section, Transition, above, phrase, play, when
from kuatro.piece.performance import Performance, Trigger
from kuatro.plugins.views.osc import OscView
from kuatro.scene import SceneFrame
from kuatro.server.server import FusionServer
from kuatro.view import Show
from kuatro.viewhost import ViewHost
from kuatro.wire.osc import decode_packet

EPOCH = 1_798_079_616.0  # a Unix time: as a float32 it is 1798079616.0, whatever the fraction


def members(face: type) -> list[str]:
    """The names a Protocol promises (its properties and methods)."""
    return sorted(
        name
        for name, value in vars(face).items()
        if not name.startswith("_") and (isinstance(value, property) or inspect.isfunction(value))
    )


def assert_has(obj: Any, face: type) -> None:
    missing = [name for name in members(face) if not hasattr(obj, name)]
    assert not missing, f"{type(obj).__name__} lacks {face.__name__}'s {missing}"


def test_every_face_promises_something_and_is_exported():
    protocols = [v for v in vars(faces).values() if isinstance(v, type) and v.__module__ == faces.__name__]
    assert all(getattr(face, "_is_protocol", False) for face in protocols)
    assert len(protocols) == 13
    for face in protocols:
        assert members(face), face
        assert getattr(kuatro, face.__name__) is face  # the public face exports each


def live_core(clock: VirtualClock) -> FusionCore:
    core = FusionCore()
    core.receive("/registerDevice", ("k1", "test"), timetag=None, arrival_t=clock.now(), sender="127.0.0.1:9")
    core.receive(
        *joints("k1", 3, STANDING + (0.0, 0.0, 2.0)), timetag=None, arrival_t=clock.now(), sender="127.0.0.1:9"
    )
    return core


def test_the_core_has_what_its_face_promises():
    clock = VirtualClock(10.0)
    core = live_core(clock)
    core.step(clock.now())
    assert_has(core, faces.CoreFace)
    assert_has(core.stats, faces.StatsFace)
    assert_has(core.identity, faces.IdentityFace)
    assert core.clients and core.tracks and core.identity.persons
    for client in core.clients.values():
        assert_has(client, faces.ClientFace)
    for track in core.tracks.values():
        assert_has(track, faces.TrackFace)
    for person in core.identity.persons.values():
        assert_has(person, faces.PersonFace)


def test_live_recalibration_is_a_switch_that_keeps_the_drift_monitor():
    """CONTRACTS 1: False stashes the drift monitor, True restores it (starting over against the
    calibration in use); reading says whether one is active."""

    class Drift:
        def __init__(self) -> None:
            self.used: list[object] = []

        def observe(self, *args: object) -> None: ...
        def weight(self, client_id: str) -> float:
            return 1.0

        def poll(self, t: float) -> list[object]:
            return []

        def use(self, calibration: object) -> None:
            self.used.append(calibration)

    drift = Drift()
    core = FusionCore(monitor=drift)
    assert core.live_recalibration
    core.live_recalibration = False
    assert not core.live_recalibration and core.monitor is None
    core.live_recalibration = False  # already off: nothing changes
    core.live_recalibration = True
    assert core.monitor is drift and drift.used == [core.calibration]
    bare = FusionCore()
    assert not bare.live_recalibration
    bare.live_recalibration = True  # a core that never had one starts one
    assert bare.live_recalibration


def study() -> Piece:
    hand_up = above("HandLeft", "Head", name="left-hand-rises")
    return Piece(
        title="Study",
        tempo=120,
        phrases={"call": phrase("G3 B3 D4")},
        sections=[Section("one", when(hand_up, play("call")), until=Transition(timeout_s=1.5))],
    )


def test_the_performance_has_what_its_face_promises_and_a_subscription_ends():
    performance = Performance(study())
    assert_has(performance, faces.PerformanceFace)
    assert_has(performance.piece, faces.PieceFace)
    assert_has(performance.status, faces.StatusFace)
    for section in performance.piece.sections:
        assert_has(section, faces.SectionFace)
    assert_has(Trigger(0.0, "one", "g", "call", None, None, 1.0), faces.TriggerFace)
    everything: list[str] = []
    once: list[str] = []

    def first_only(t: float, event: str, fields: dict[str, Any]) -> None:
        once.append(event)
        unsubscribe()
        unsubscribe()  # idempotent

    unsubscribe = performance.subscribe(first_only)
    performance.subscribe(lambda t, event, fields: everything.append(event))
    clock = VirtualClock(0.0)
    stage = [
        SceneFrame(
            t=k / 30,
            user_ids=np.array([0]),
            positions=(STANDING + (0.0, 0.0, 2.0))[None],
            confidence=np.ones((1, 25)),
            hands=np.zeros((1, 2), dtype=np.int8),
        )
        for k in range(1, 90)
    ]
    performance.run(stage, clock)
    assert "section" in everything and len(everything) > 1
    assert once == everything[:1]


def test_a_server_shows_its_views_time_from_zero_and_osc_carries_no_unix_time():
    """CONTRACTS 3: under a server on a clock at a Unix time, a view's ``{t:f}`` is seconds since
    the server started (a float32 of a Unix time would repeat one value for two minutes)."""
    clock = VirtualClock(EPOCH)
    core = live_core(clock)
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(5.0)
    view = OscView(
        None, {"host": "127.0.0.1", "port": receiver.getsockname()[1], "templates": ["/people/{user} {t:f}"]}
    )
    server = FusionServer(core, ("127.0.0.1", 0), clock=clock, host=ViewHost([view], strict=True))
    try:
        assert_has(server, faces.ServerFace)
        assert view.show is not None and view.show.t0 == EPOCH and view.show.server is server
        seen = []
        for _ in range(3):
            clock.advance(0.25)
            core.receive(
                *joints("k1", 3, STANDING + (0.0, 0.0, 2.0)), timetag=None, arrival_t=clock.now(), sender="127.0.0.1:9"
            )
            server.step()
            (message,) = decode_packet(receiver.recv(65536))
            seen.append((message.address, message.args[0]))
        assert [a for a, _ in seen] == ["/people/0"] * 3
        assert [t for _, t in seen] == pytest.approx([0.25, 0.5, 0.75])
        assert float(np.float32(EPOCH + 0.25)) == float(np.float32(EPOCH + 0.75))  # why it matters
    finally:
        server.close()
        receiver.close()


def test_show_is_typed_with_the_faces():
    hints = {name: str(value) for name, value in Show.__annotations__.items()}
    assert hints["core"] == "CoreFace | None"
    assert hints["server"] == "ServerFace | None"
    assert hints["performance"] == "PerformanceFace | None"
    assert hints["t0"] == "float | None"
