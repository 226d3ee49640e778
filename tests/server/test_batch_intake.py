"""The server hands each run of good skeletons to the core as one batch (issue 19): for any datagrams —
bundles of several skeletons, bad joints, late frames, a track twice, hand states between them,
unregistered or wrong senders — the core ends as it would taking every skeleton one by one:
the same tracks to the bit (capture times included), counts, client clocks and scenes."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bodies import body_at, joints
from conftest import LogLines
from kuatro.fusion.core import FusionCore, SkeletonBatch
from kuatro.server import server as server_module
from kuatro.server.server import BATCH_FROM, FusionServer
from kuatro.skeleton import HANDS, HandState
from kuatro.wire.osc import encode_bundle, encode_message


class OneByOne(FusionCore):
    """The reference: a batch taken through the one-skeleton door, skeleton by skeleton, each
    hand state after its skeleton as its message."""

    def receive_skeletons(self, batch: SkeletonBatch) -> None:
        hands = list(batch.hand_states or ())
        for k in range(len(batch)):
            self.receive_skeleton(batch.skeleton(k))
            while hands and hands[0][0] == k:
                _, user, hand, state = hands.pop(0)
                args = (batch.client_ids[k], user, HANDS[hand], HandState(state).label)
                self.receive(
                    "/handState", args, timetag=batch.timetags[k], arrival_t=batch.arrivals[k], sender=batch.senders[k]
                )


def _plain(srv: FusionServer) -> FusionServer:
    """``srv`` with no runs: every bundle element by element, as before issue 19 (the hand states decoded)."""
    srv._input._skeletons_of_one_client = lambda *args: False  # type: ignore[method-assign]
    return srv


def _element(cid: str, user: int, kind: str, x: float) -> bytes:
    address, args = joints(cid, user, body_at(x + 1.5 * user, 2.0))
    args = list(args)
    if kind == "nan":
        args[4] = float("nan")
    elif kind == "conf":
        args[6] = 1.5
    elif kind == "hand":
        return encode_message("/handState", [cid, user, "left", "open" if int(10 * x) % 2 else "closed"])
    elif kind.startswith("hand:"):  # hand:HAND:STATE, and bad ones: a hand or state the core refuses
        _, hand, state = kind.split(":")
        return encode_message(
            "/handState", [cid, user if state != "user" else 300, hand, state.replace("user", "lasso")]
        )
    return encode_message(address, args)


_STATES = ["unknown", "open", "closed", "lasso"]


@st.composite
def _client_layout(draw: st.DrawFn) -> list[tuple[int, str]]:
    """``kuatro client``'s bundle (``wire.client.ClientEncoder``): each body's skeleton, then its
    left and right hand states; now and then a hand state for a body with no skeleton in it, a
    bad skeleton, or a hand state the core refuses (a bad state or hand, its user out of range,
    a state in capitals the core takes but the run does not)."""
    out: list[tuple[int, str]] = []
    users = st.lists(st.integers(0, 5), min_size=1, max_size=6, unique=True) | st.lists(
        st.integers(0, 3), min_size=1, max_size=4
    )
    for user in draw(users):
        kind = draw(st.sampled_from(["ok"] * 30 + ["nan", "conf"]))
        out.append((user, kind))
        for hand in ("left", "right"):
            state = draw(st.sampled_from(_STATES * 30 + ["jump", "OPEN", "user"]))
            out.append((user, f"hand:{hand if draw(st.integers(0, 80)) else 'middle'}:{state}"))
        if not draw(st.integers(0, 5)):  # a body with no skeleton here
            out.append((draw(st.integers(0, 3)), f"hand:right:{draw(st.sampled_from(_STATES))}"))
    return out


datagram = st.tuples(
    st.sampled_from(["k1", "k1", "k2", "ghost"]),  # ghost never registered
    st.lists(
        st.tuples(st.integers(0, 3), st.sampled_from(["ok", "ok", "ok", "ok", "nan", "conf", "hand"])),
        min_size=1,
        max_size=6,
    )
    | _client_layout(),
    st.sampled_from(["127.0.0.1:9", "127.0.0.1:9", "127.0.0.1:9", "127.0.0.1:8", "10.0.0.3:9"]),  # a stray, a stranger
    st.integers(-3, 0),  # captured this many hundredths earlier than it comes (late)
    st.booleans(),  # a step after it
)


@settings(max_examples=200, deadline=None)
@given(plan=st.lists(datagram, min_size=1, max_size=24))
def test_batched_skeletons_leave_the_core_as_one_by_one_does(plan):
    """Every run of good skeletons (with its hand states) through the batch door (``BATCH_FROM``
    1), or every one through the one-skeleton door and its hand states as messages (the server's
    own way for short runs), or through a core that takes a batch one by one: each as a server
    with no runs (every bundle element by element, the hand states decoded) leaves its core, to
    the bit, with the same log lines."""
    _through_every_door(plan)


def _through_every_door(plan: list[tuple[str, list[tuple[int, str]], str, int, bool]]) -> FusionCore:
    """``plan``'s datagrams (client, elements, sender, lateness, a step after it) through the four
    servers; each leaves its core as the server with no runs does (returned)."""
    cores = (FusionCore(), FusionCore(), OneByOne(), FusionCore())
    servers = [FusionServer(core, ("127.0.0.1", 0)) for core in cores]
    _plain(servers[3])
    scenes: list[list[tuple[object, ...]]] = [[], [], [], []]
    logs: list[list[str]] = [[], [], [], []]
    lines = LogLines()
    logger = logging.getLogger("kuatro.fusion.core")
    logger.addHandler(lines)
    old_level = logger.level
    logger.setLevel(logging.DEBUG)
    try:
        for srv, out, batch_from, said in zip(servers, scenes, (1, 10**9, 1, 1), logs):
            lines.lines = said
            server_module.BATCH_FROM = batch_from
            for cid in ("k1", "k2"):
                srv._input.add(encode_message("/registerDevice", [cid, "test"]), 0.5, "127.0.0.1:9")
            for k, (cid, elements, sender, late, step) in enumerate(plan):
                x = 0.1 * k
                data = encode_bundle(1.0 + (k + late) / 100, [_element(cid, u, kind, x) for u, kind in elements])
                srv._input.add(data, 1.0 + k / 100, sender)
                if step:
                    srv._take_input()
                    f = srv.core.step(1.0 + k / 100 + 0.001)
                    out.append((f.user_ids.tobytes(), f.positions.tobytes(), f.confidence.tobytes(), f.new_users))
            srv._take_input()
        server_module.BATCH_FROM = BATCH_FROM
        for srv, out, said in zip(servers[:3], scenes, logs):
            _same(srv.core, servers[3].core)
            assert out == scenes[3] and said == logs[3]
        return servers[3].core
    finally:
        server_module.BATCH_FROM = BATCH_FROM
        logger.removeHandler(lines)
        logger.setLevel(old_level)
        for srv in servers:
            srv.close()


def _same(batched: FusionCore, one: FusionCore) -> None:
    """The two cores' counts, tracks (to the bit) and clients' clocks are the same."""
    assert dict(batched.stats.bad) == dict(one.stats.bad)
    assert (batched.stats.messages, batched.stats.frames_in, batched.stats.late) == (
        one.stats.messages,
        one.stats.frames_in,
        one.stats.late,
    )
    assert list(batched.tracks) == list(one.tracks)
    for key in one.tracks:
        a, b = batched.tracks[key], one.tracks[key]
        assert (a.positions.tobytes(), a.confidence.tobytes(), a.t, a.hands.tobytes()) == (
            b.positions.tobytes(),
            b.confidence.tobytes(),
            b.t,
            b.hands.tobytes(),
        )
    for cid, c in one.clients.items():
        d = batched.clients[cid]
        assert (d.offset_s, d.rate_hz, d.frames, d.owner_data, d.behind_since, d.strays) == (
            c.offset_s,
            c.rate_hz,
            c.frames,
            c.owner_data,
            c.behind_since,
            c.strays,
        )
        assert repr((d.last_arrival, d.first_arrival, d.last_data, d.owner_last, d.behind_min)) == repr(
            (c.last_arrival, c.first_arrival, c.last_data, c.owner_last, c.behind_min)
        )


@settings(max_examples=60, deadline=None)
@given(
    frames=st.lists(
        st.lists(
            st.tuples(_client_layout(), st.sampled_from(["127.0.0.1:9"] * 12 + ["127.0.0.1:8"])), min_size=2, max_size=2
        ),
        min_size=1,
        max_size=8,
    ),
    late=st.lists(st.integers(-3, 0), min_size=8, max_size=8),
)
def test_bursts_of_client_bundles_with_hand_states_leave_the_core_as_one_by_one_does(frames, late):
    """The bursts case in ``kuatro client``'s own layout: every frame, k1 and k2 (and a sender
    that is refused now and then) each send a bundle of skeletons and hand states, then a step."""
    plan = [
        (f"k{1 + c % 2}", elements, sender, late[k], c == len(frame) - 1)
        for k, frame in enumerate(frames)
        for c, (elements, sender) in enumerate(frame)
    ]
    _through_every_door(plan)


@pytest.mark.parametrize(
    ("hand", "kind"),
    [
        ("hand:left:jump", "bad-hand-state"),
        ("hand:middle:open", "bad-hand-state"),
        ("hand:right:user", "bad-user-id"),
        ("hand:left:OPEN", None),  # the core takes it: a run does not, the ordinary way does
    ],
)
def test_a_client_bundle_with_a_hand_state_out_of_the_common_form_goes_as_before(hand, kind):
    """Steady bursts of two clients' bundles in kuatro client's layout (batched), then one whose
    hand state the core refuses or a run would not read: the same refusal, counts and log line
    through every door, and the hand states before and after it taken."""
    good = [(u, k) for u in range(6) for k in ("ok", "hand:left:open", "hand:right:closed")]
    odd = [*good[:4], (1, hand), *good[5:]]
    frames = [good, good, odd, good]
    plan = [(cid, elements, "127.0.0.1:9", 0, cid == "k2") for elements in frames for cid in ("k1", "k2")]
    core = _through_every_door(plan)
    assert core.stats.bad == ({kind: 2} if kind else {})  # (k1 and k2)
    assert core.stats.messages == 2 + 2 * len(good) * len(frames)
    assert core.tracks[("k1", 1)].hands.tolist() == [1, 2]


def test_a_client_bundle_from_a_host_no_longer_trusted_has_its_hand_states_refused_as_before():
    """With the installation key, a host trusted when its bundle came but not when the step takes
    it (forgotten among too many hosts): its skeletons are taken, as always, its hand states
    refused as their messages are the ordinary way."""
    good = [(u, k) for u in range(6) for k in ("ok", "hand:left:open", "hand:right:closed")]
    cores = []
    for runs in (True, False):
        srv = FusionServer(FusionCore(), ("127.0.0.1", 0), key="s3cret")
        if not runs:
            _plain(srv)
        try:
            for cid in ("k1", "k2"):
                srv._input.add(encode_message("/registerDevice", [cid, "test", "s3cret"]), 0.5, "127.0.0.1:9")
            for k in range(3):
                for cid in ("k1", "k2"):
                    elements = [_element(cid, u, kind, 0.1 * k) for u, kind in good]
                    srv._input.add(encode_bundle(1.0 + k / 100, elements), 1.0 + k / 100, "127.0.0.1:9")
                if k == 2:
                    srv.gate.trusted.clear()
                srv._take_input()
                srv.core.step(1.0 + k / 100 + 0.001)
        finally:
            srv.close()
        cores.append(srv.core)
    _same(*cores)
    assert cores[1].stats.bad == {"untrusted-sender": 24} and cores[1].stats.frames_in == 36


def test_a_burst_of_bundles_is_one_batch_for_the_core():
    """8 clients' bundles of 6 skeletons, all at once: one call of the batch door, every
    skeleton taken in."""
    calls = []

    class Counting(FusionCore):
        def receive_skeletons(self, batch: SkeletonBatch) -> None:
            calls.append(len(batch))
            super().receive_skeletons(batch)

    srv = FusionServer(Counting(), ("127.0.0.1", 0))
    try:
        for s in range(8):
            srv._input.add(encode_message("/registerDevice", [f"k{s}", "test"]), 0.5, f"127.0.0.1:{9000 + s}")
        srv._take_input()
        for frame in range(3):
            for s in range(8):
                elements = [_element(f"k{s}", u, "ok", 0.01 * frame) for u in range(6)]
                srv._input.add(encode_bundle(1.0 + frame / 30, elements), 1.001 + frame / 30, f"127.0.0.1:{9000 + s}")
            srv._take_input()
            srv.core.step(1.002 + frame / 30)
        assert calls == [48, 48, 48]
        assert srv.core.stats.frames_in == 144 and not srv.core.stats.bad
        np.testing.assert_array_equal(srv.core.step(1.1).user_ids, np.arange(6))
    finally:
        srv.close()


@settings(max_examples=150, deadline=None)
@given(
    elements=st.lists(
        st.tuples(st.sampled_from(["k1", "k1", "k1", "k22", "ü", "kkkkk"]), st.integers(-2, 70), st.booleans()),
        min_size=1,
        max_size=8,
    ),
    stamp=st.floats(0.0, 1e6),
)
def test_a_bundle_of_skeletons_is_kept_element_by_element_as_the_decoder_reads_it(elements, stamp):
    """Whatever the bundle (one client's skeletons, several clients', another message among
    them), the kept skeletons are its skeleton elements, in order, with the client, user and
    timetag the ordinary decoder reads, and the other elements decoded."""
    from kuatro.server.intake import Datagrams, Other, Run
    from kuatro.wire.osc import decode_message, ntp_to_unix, unix_to_ntp

    messages = [
        encode_message("/handState", [cid, user, "left", "open"]) if hand else _element(cid, user, "ok", 0.0)
        for cid, user, hand in elements
    ]
    data = encode_bundle(stamp, messages)
    d = Datagrams()
    d.add(data, 5.0, "127.0.0.1:9")
    items = [s for i in d.take() for s in (i.expand() if isinstance(i, Run) else [i])]
    assert len(items) == len(messages)
    for item, m, (cid, user, hand) in zip(items, messages, elements):
        if hand:
            assert isinstance(item, Other) and item.message == decode_message(m, item.message.timetag)
        else:
            assert (item.client_id, item.user_id, item.message) == (cid, user, m)
            assert item.timetag == ntp_to_unix(unix_to_ntp(stamp)) and item.arrival == 5.0


def _described(d, items: list) -> list[tuple[object, ...]]:
    """What ``Datagrams.take`` made of a datagram, comparable between two ``Datagrams``."""
    from kuatro.server.intake import Other, Run, Skeleton

    out: list[tuple[object, ...]] = []
    for item in items:
        if isinstance(item, Run):
            values = d.skeletons.values[item.index : item.index + len(item.users)].tobytes()
            out.append(
                ("run", item.client_id, item.users, item.timetag, item.starts, item.hands, item.hand_size, values)
            )
        elif isinstance(item, Skeleton):
            values = None if item.values is None else item.values.tobytes()
            out.append(("skeleton", item.client_id, item.user_id, item.timetag, item.status, item.reason, values))
        else:
            assert isinstance(item, Other)
            out.append(("other", item.message, item.packet))
    return out


_WORD_VALUES = st.sampled_from(
    [0, 1, 5, 63, 64, 300, -1, 0x7FC00000, 0x3F800000, 0x3FC00000]
    + [int.from_bytes(w[:4], "big") for w in (b"jump", b"OPEN", b"open", b"lass", b"clos", b"left", b"righ", b"midd")]
)


_FIELDS = ("client", "user", "name", "hand client", "hand user", "hand", "state", "any")


def _fields(data: bytes) -> dict[str, list[int]]:
    """Where the words a layout leaves open, and their neighbours, lie in a bundle of ``k1``'s
    skeletons and hand states: each skeleton's client id, user id and first joint name, each
    hand state's client id, user id, hand and state (two words each)."""
    from kuatro.server.intake import HEAD
    from kuatro.wire.osc import encode_string

    client = len(encode_string("k1"))
    out: dict[str, list[int]] = {name: [] for name in _FIELDS}
    for address, head, names in (
        (b"/jointCoordinates", len(HEAD), ("client", "user", "name")),
        (b"/handState", len(encode_string("/handState") + encode_string(",siss")), ("hand client", "hand user")),
    ):
        at = data.find(address)
        while at >= 0:
            user = at + head + client
            out[names[0]].append(user - 4)
            out[names[1]].append(user)
            if address == b"/handState":
                out["hand"] += [user + 4, user + 8]
                out["state"] += [user + 12, user + 16]
            else:
                out["name"] += [user + 4, user + 8]
            at = data.find(address, at + 4)
    out["any"] = list(range(0, len(data), 4))
    return out


@settings(max_examples=400, deadline=None)
@given(
    hands=st.booleans(),
    users=st.integers(1, 6),
    changes=st.lists(
        st.tuples(st.sampled_from(_FIELDS), st.integers(0, 200), _WORD_VALUES | st.integers(-(2**31), 2**32 - 1)),
        max_size=3,
    ),
)
def test_a_bundle_of_a_learned_layout_reads_as_the_first_of_its_layout_did(hands, users, changes):
    """A sender's bundle read through the layout learned from its previous one (``RunLayout``)
    gives what reading it element by element gives, whatever words of it changed — a user id, a
    hand's side or state, a float, a joint name, a size, the client id, the address: the same
    runs, skeletons with the same statuses and reasons, messages, or the whole packet."""
    from kuatro.server.intake import Datagrams

    kinds = ["ok", "hand:left:open", "hand:right:closed"] if hands else ["ok"]
    first = encode_bundle(1.0, [_element("k1", u, kind, 0.0) for u in range(users) for kind in kinds])
    data = bytearray(encode_bundle(1.1, [_element("k1", u, kind, 0.1) for u in range(users) for kind in kinds]))
    fields = _fields(first)
    for field, which, value in changes:  # one of a field's words, or any word
        at = fields[field if fields[field] else "any"]
        at = at[which % len(at)]
        data[at : at + 4] = (value % 2**32).to_bytes(4, "big")
    learned, fresh = Datagrams(), Datagrams()
    learned.add(first, 1.0, "127.0.0.1:9")
    learned.take()
    assert learned._layouts or (users == 1 and not hands)  # (what the next one is read through; one skeleton: as ever)
    for d in (learned, fresh):
        d.add(bytes(data), 1.2, "127.0.0.1:9")
    assert repr(_described(learned, learned.take())) == repr(_described(fresh, fresh.take()))  # (NaN among them)
