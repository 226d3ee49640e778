"""The usual burst's short cuts (issue 19) decide what the general way decides: the groups the
intake gives the core are the ones the core finds itself, a burst of plain runs (read through a
layout, ``Run.plain``) is checked as any runs are, and the core's late check for a batch that
cannot be late (every timetag a little ahead of its row's) leaves the tracks as one by one does."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.fusion.core import FusionCore, SkeletonBatch, SkeletonIn
from kuatro.server import intake as intake_module
from kuatro.server import server as server_module
from kuatro.server.intake import Datagrams
from kuatro.server.server import BATCH_FROM, FusionServer
from kuatro.wire.osc import encode_bundle, encode_message
from server.test_batch_intake import _described, _element, _same, datagram


class GroupsChecked(FusionCore):
    """A core that checks every batch's ``groups`` against its own reading of the batch."""

    batches = 0

    def receive_skeletons(self, batch: SkeletonBatch) -> None:
        assert batch.groups is not None
        assert batch.groups == FusionCore._groups(dataclasses.replace(batch, groups=None))
        GroupsChecked.batches += 1
        super().receive_skeletons(batch)


@settings(max_examples=120, deadline=None)
@given(plan=st.lists(datagram, min_size=1, max_size=16), repeat=st.integers(1, 3))
def test_the_intakes_groups_are_the_ones_the_core_finds(plan, repeat):
    """Any datagrams (runs, skeletons alone, bad ones, a bundle sent twice with the same timetag
    and arrival: one group of the core's), batched: the groups the intake gives are the core's."""
    srv = FusionServer(GroupsChecked(), ("127.0.0.1", 0))
    server_module.BATCH_FROM = 1
    try:
        for cid in ("k1", "k2"):
            srv._input.add(encode_message("/registerDevice", [cid, "test"]), 0.5, "127.0.0.1:9")
        for k, (cid, elements, sender, late, step) in enumerate(plan):
            data = encode_bundle(1.0 + (k + late) / 100, [_element(cid, u, kind, 0.1 * k) for u, kind in elements])
            for _ in range(repeat):  # (the same datagram again: the same key, consecutive)
                srv._input.add(data, 1.0 + k / 100, sender)
            if step:
                srv._take_input()
                srv.core.step(1.0 + k / 100 + 0.001)
        srv._take_input()
    finally:
        server_module.BATCH_FROM = BATCH_FROM
        srv.close()


def _not_plain(layout: intake_module.RunLayout, *args: object) -> intake_module.Run | None:
    """``RunLayout.parse`` (``read``'s, once the fixed words match) as if no run were ever plain
    (the general check of every run)."""
    run = _read(layout, *args)
    if run is not None:
        run.plain, run.blocks = False, None
    return run


_read = intake_module.RunLayout.parse


def _bursts(datagram: st.SearchStrategy, per_burst: int) -> st.SearchStrategy:
    """Up to five bursts of 1..``per_burst`` datagrams each described by ``datagram``."""
    return st.lists(st.lists(datagram, min_size=1, max_size=per_burst), min_size=1, max_size=5)


@settings(max_examples=150, deadline=None)
@given(
    bursts=_bursts(
        st.tuples(
            st.sampled_from(["k1", "k2", "k3"]),
            st.lists(st.integers(-1, 66), min_size=1, max_size=4),  # (out of range, twice in one run)
            st.sampled_from(["127.0.0.1:9", "127.0.0.1:9", "127.0.0.1:8"]),
            st.sampled_from(["ok"] * 8 + ["nan", "conf"]),
        ),
        5,
    )
)
def test_a_burst_of_plain_runs_is_checked_as_any_runs_are(bursts):
    """Bursts of bundles of skeletons (of one size again and again: read through their layouts),
    with users out of range, a user twice, two bundles of one client in a burst, a bad number:
    what ``take`` makes of each burst, statuses, values and all, is what it makes when no run is
    plain."""
    plain, general = Datagrams(), Datagrams()
    for b, burst in enumerate(bursts):
        datagrams = [
            (
                encode_bundle(
                    2.0 + b / 30,
                    [_element(cid, u, kind if i == 0 else "ok", b + 0.01 * i) for i, u in enumerate(users)],
                ),
                2.0 + b / 30 + k / 1e4,
                sender,
            )
            for k, (cid, users, sender, kind) in enumerate(burst)
        ]
        for data, arrival, sender in datagrams:
            plain.add(data, arrival, sender)
        intake_module.RunLayout.parse = _not_plain  # type: ignore[method-assign]
        try:
            for data, arrival, sender in datagrams:
                general.add(data, arrival, sender)
            general.settle()  # (a run that does not match its layout read again: not plain either)
        finally:
            intake_module.RunLayout.parse = _read  # type: ignore[method-assign]
        assert _described(plain, plain.take()) == _described(general, general.take())


def _skeleton(cid: str, user: int, x: float, timetag: float | None, arrival: float) -> SkeletonIn:
    positions = np.full((25, 3), x) + np.arange(25)[:, None] * 0.01
    return SkeletonIn(cid, user, positions, np.full(25, 0.9), timetag, arrival, "127.0.0.1:9")


@settings(max_examples=200, deadline=None)
@given(
    steps=st.lists(
        st.lists(
            st.tuples(
                st.sampled_from(["k1", "k2"]),
                st.integers(0, 3),
                # a little later, earlier (late), no timetag, a clock jump forward or back
                st.sampled_from([0.01, 0.01, 0.01, 0.02, -0.01, None, 100.0, -100.0, 0.0]),
            ),
            min_size=1,
            max_size=8,
        ),
        min_size=1,
        max_size=10,
    )
)
def test_the_batch_late_check_leaves_the_tracks_as_one_by_one(steps):
    """Batches whose frames are a little later than their rows' (none late: the short cut),
    earlier (late), without a timetag, or after a clock jump: the tracks, counts and clocks are
    the one-by-one door's, to the bit."""
    batched, one = FusionCore(), FusionCore()
    for core in (batched, one):
        for cid in ("k1", "k2"):
            core.receive("/registerDevice", (cid, "test"), timetag=None, arrival_t=0.5, sender="127.0.0.1:9")
    clock = {("k1", u): 10.0 for u in range(4)} | {("k2", u): 10.0 for u in range(4)}
    for s, frames in enumerate(steps):
        arrival = 1.0 + s / 30
        skeletons = []
        for f, (cid, user, ahead) in enumerate(frames):
            if ahead is None:
                stamp = None
            else:
                stamp = clock[cid, user] = clock[cid, user] + ahead
            skeletons.append(_skeleton(cid, user, 0.1 * s + 0.01 * f, stamp, arrival))
        batched.receive_skeletons(SkeletonBatch.of(skeletons))
        for skeleton in skeletons:
            one.receive_skeleton(skeleton)
        _same(batched, one)
        for key in one.tracks:
            assert repr(batched.tracks[key].t) == repr(one.tracks[key].t)


def test_a_senders_usual_bundle_is_read_as_a_plain_run_unless_its_users_make_no_tracks_of_their_own():
    """The second bundle of a size is read through the first's layout: plain when its users are
    distinct and in range (a run left whole), not when a user comes twice or is out of range (the
    general check, which names them)."""
    d = Datagrams()
    kinds = {"first": [0, 1, 2], "usual": [3, 4, 5], "twice": [1, 1, 2], "out of range": [0, 64, 2]}
    plain, taken = {}, {}
    for k, (what, users) in enumerate(kinds.items()):
        d.add(encode_bundle(3.0 + k, [_element("k1", u, "ok", 0.5) for u in users]), 3.0 + k, "127.0.0.1:9")
        plain[what] = d._items[-1].plain
        taken[what] = [getattr(item, "status", "run") for item in d.take()]
    assert plain == {
        "first": False,
        "usual": True,
        "twice": False,
        "out of range": False,
    }  # (first: its layout learned)
    assert taken == {
        "first": ["run"],
        "usual": ["run"],
        "twice": ["old", "new", "new"],
        "out of range": ["new", "bad-user-id", "new"],
    }


def _usual(cid: str, users: list[int], frame: int, hands: bool) -> bytes:
    """A sensor's usual bundle: each body's skeleton, with its hand states as ``kuatro client`` sends them."""
    elements: list[bytes] = []
    for u in users:
        elements.append(_element(cid, u, "ok", frame / 10))
        if hands:
            elements += [
                encode_message("/handState", [cid, u, h, "open" if frame % 2 else "closed"]) for h in ("left", "right")
            ]
    return encode_bundle(4.0 + frame / 30, elements)


@settings(max_examples=150, deadline=None)
@given(
    bursts=_bursts(
        st.tuples(
            st.sampled_from(["k1", "k2", "k3"]),
            st.sampled_from(["127.0.0.1:9", "127.0.0.1:8"]),
            st.booleans(),  # hand states among the skeletons
            # as sent; a byte changed (a fixed word: another layout, or a number); junk of its size;
            # a skeleton's user twice; sent by a host whose skeletons go the ordinary way
            st.sampled_from(["ok"] * 6 + ["flip", "junk", "twice", "whole"]),
            st.integers(0, 10**6),
        ),
        8,
    )
)
def test_a_bursts_layouts_compared_at_once_decide_what_each_compared_alone_does(bursts):
    """Bursts of usual bundles (of a size again and again: read through their layouts), some
    with a byte changed, some junk of a layout's size, some kept whole: with the fixed words of
    a burst compared in one operation (``settle``), what is kept, what the step trigger sees
    (``latest``) and what ``take`` makes of each is what comparing each datagram as it comes
    (the way before) makes, statuses, reasons, values and all."""
    at_once, alone = Datagrams(), Datagrams()
    for b, burst in enumerate(bursts):
        for k, (cid, sender, hands, kind, seed) in enumerate(burst):
            rng = np.random.default_rng(seed)
            data = _usual(cid, [1, 1, 2] if kind == "twice" else [0, 1, 2], b, hands)
            if kind == "flip":
                raw = bytearray(data)
                raw[seed % len(raw)] ^= 1 + seed % 255
                data = bytes(raw)
            elif kind == "junk":
                data = rng.integers(0, 256, len(data), dtype=np.uint8).tobytes()
            arrival = 4.0 + b / 30 + k / 1e4
            for d in (at_once, alone):
                d.add(data, arrival, sender, skeletons=kind != "whole")
            alone.settle()  # (each compared as it comes)
        at_once.settle()
        assert at_once.skeletons.latest == alone.skeletons.latest
        assert list(at_once._layouts) == list(alone._layouts)
        assert _described(at_once, at_once.take()) == _described(alone, alone.take())


def test_junk_of_a_layouts_size_is_never_a_sensors_frame_to_the_step_trigger():
    """A datagram of a learned layout's size whose fixed words are not the layout's is not kept
    until it is read the ordinary way (which refuses it): the step trigger, which waits for the
    kept frames (``JointIntake.latest``), sees nothing of it (SPEC §9: junk never makes the
    server send more)."""
    d = Datagrams()
    usual = _usual("k1", [0, 1, 2], 0, True)
    d.add(usual, 4.0, "127.0.0.1:9")
    d.take()  # (its layout learned)
    junk = bytearray(_usual("k1", [0, 1, 2], 1, True))
    junk[21] ^= 0xFF  # in the first skeleton's address
    d.add(bytes(junk), 4.1, "127.0.0.1:9")
    d.settle()
    assert d.skeletons.latest == {}
    assert [type(item).__name__ for item in d.take()] == ["Other"]
    d.add(_usual("k1", [0, 1, 2], 2, True), 4.2, "127.0.0.1:9")
    assert d.skeletons.latest == {}  # (read through its layout, compared at ``settle``)
    d.settle()
    assert d.skeletons.latest == {"k1": 4.2}
    assert [type(item).__name__ for item in d.take()] == ["Run"]


def test_a_flood_of_a_layouts_datagrams_is_compared_in_parts():
    """More datagrams of a learned layout than ``MAX_UNSETTLED`` in one read: compared (and kept)
    in parts as they come, never joined whole, and every one kept, in order."""
    d = Datagrams()
    d.add(_usual("k1", [0, 1, 2], 0, False), 4.0, "127.0.0.1:9")
    d.take()  # (its layout learned)
    flood = intake_module.MAX_UNSETTLED * 2 + 3
    for k in range(flood):
        d.add(_usual("k1", [0, 1, 2], 1 + k, False), 4.0 + k / 1e3, "127.0.0.1:9")
        assert len(d._unsettled) < intake_module.MAX_UNSETTLED
    assert len(d.skeletons) == flood - len(d._unsettled)
    taken = d.take()  # (one client's bodies again and again: the newest of each track is the one to use)
    assert [item.status for item in taken] == ["old"] * 3 * (flood - 1) + ["new"] * 3
    assert [item.arrival for item in taken[::3]] == [4.0 + k / 1e3 for k in range(flood)]
