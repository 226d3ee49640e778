"""The server's cheap skeleton path (kuatro.server.intake) says exactly what the ordinary decoder and
checks say, for every skeleton, in one batched check."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kuatro.errors import BadInput
from kuatro.server.intake import JointIntake
from kuatro.skeleton import JOINTS
from kuatro.wire.osc import JointMessageDecoder, decode_message, encode_message
from kuatro.wire.peers import MAX_CLIENT_ID
from kuatro.wire.protocol import joints_from_values, parse_client_message


def skeleton(client: str, user: int, values: np.ndarray, names: list[str] | None = None) -> bytes:
    args: list[object] = [client, user]
    for name, (x, y, z, c) in zip(names or JOINTS, values.tolist()):
        args += [name, x, y, z, c]
    return encode_message("/jointCoordinates", args)


def ordinary(data: bytes) -> tuple[str, object]:
    """What the ordinary path makes of a message: ("ok", Joints) or (kind of bad input, None)."""
    fast = JointMessageDecoder(JOINTS).decode(data)
    try:
        if fast is not None and len(fast[0]) > MAX_CLIENT_ID:  # intake.checked_joints' first check
            raise BadInput("long-client-id", "")
        if fast is not None:
            return "ok", joints_from_values(*fast)
        m = decode_message(data)
        return "ok", parse_client_message(m.address, m.args)
    except BadInput as e:
        return e.kind, None


floats = st.one_of(st.floats(-10, 10, width=32), st.sampled_from([float("nan"), float("inf"), -0.5, 1.5, 0.0, 1.0]))


@settings(max_examples=150, deadline=None)
@given(
    client=st.sampled_from(["k1", "", "sensor-with-a-long-name", "ü", "x" * 65]),
    user=st.sampled_from([0, 5, 63, 64, -1]),
    values=st.lists(floats, min_size=100, max_size=100),
    swap=st.booleans(),
)
def test_the_batched_check_agrees_with_the_ordinary_one(client, user, values, swap):
    v = np.array(values, dtype=np.float32).astype(np.float64).reshape(25, 4)
    names = list(JOINTS)
    if swap:
        names[3], names[4] = names[4], names[3]
    data = skeleton(client, user, v, names)
    intake = JointIntake()
    assert intake.offer(data, None, 0.0, "a:1")
    (s,) = intake.take()
    kind, record = ordinary(data)
    if s.status == "layout":  # the names are not SPEC's order: the ordinary decoder takes it
        assert swap
        return
    assert (s.status if s.status not in ("new", "old") else "ok") == kind
    if kind == "ok":
        np.testing.assert_array_equal(s.values[:, :3], record.positions)
        np.testing.assert_array_equal(s.values[:, 3], record.confidence)


def test_other_messages_are_left_to_the_ordinary_decoder():
    intake = JointIntake()
    assert not intake.offer(encode_message("/handState", ["k1", 0, "left", "open"]), None, 0.0, "a:1")
    v = np.ones((25, 4))
    partial = encode_message("/jointCoordinates", ["k1", 0, "Head", 0.0, 1.0, 2.0, 1.0])
    assert not intake.offer(partial, None, 0.0, "a:1")
    assert not intake.offer(skeleton("k1", 0, v)[:-4], None, 0.0, "a:1")  # truncated
    assert len(intake) == 0


def test_the_newest_good_frame_of_each_track_is_the_one_to_use():
    intake = JointIntake()
    good, bad = np.full((25, 4), 0.5), np.full((25, 4), 0.5)
    bad[0, 0] = np.nan
    intake.offer(skeleton("k1", 0, good), 1.0, 10.0, "a:1")
    intake.offer(skeleton("k1", 0, good * 1.1), 2.0, 10.1, "a:1")  # newer
    intake.offer(skeleton("k1", 0, good * 1.2), 1.5, 10.2, "a:1")  # came later, captured earlier
    intake.offer(skeleton("k1", 0, bad), 3.0, 10.3, "a:1")  # newest, but bad
    intake.offer(skeleton("k1", 1, good), 1.0, 10.0, "a:1")
    intake.offer(skeleton("k1", 0, good), 9.0, 10.0, "b:1")  # the same id from elsewhere: its own track
    assert intake.latest == {"k1": 10.0}
    statuses = [s.status for s in intake.take()]
    assert statuses == ["old", "new", "old", "non-finite", "new", "new"]
    assert len(intake) == 0 and intake.latest == {}


def test_datagrams_keep_the_order_of_a_bundle_and_take_a_bad_bundle_whole():
    from kuatro.server.intake import Datagrams, Other, Run
    from kuatro.wire.osc import encode_bundle

    v = np.full((25, 4), 0.5)
    hand = encode_message("/handState", ["k1", 0, "left", "open"])
    d = Datagrams()
    d.add(encode_message("/registerDevice", ["k1", "test"]), 1.0, "a:1")
    d.add(encode_bundle(5.0, [skeleton("k1", 0, v), hand, skeleton("k1", 1, v)]), 1.1, "a:1")
    d.add(encode_bundle(5.0, [skeleton("k1", 0, v), b"/bad"]), 1.2, "a:1")  # one bad element
    d.add(encode_bundle(5.0, [encode_bundle(6.0, [skeleton("k1", 0, v)])]), 1.3, "a:1")  # nested
    d.add(skeleton("k1", 2, v), 1.4, "a:1", skeletons=False)
    taken = d.take()
    # (kuatro client's bundle of skeletons and hand states is one run, issue 19; here its elements)
    runs = [i for i in taken if isinstance(i, Run)]
    items = [x for i in taken for x in (i.expand() if isinstance(i, Run) else [i])]
    kinds = [
        type(i).__name__ + (":" + (i.message.address if i.message else "packet") if isinstance(i, Other) else "")
        for i in items
    ]
    assert kinds == [
        "Other:packet",
        "Skeleton",
        "Other:/handState",
        "Skeleton",
        "Other:packet",
        "Other:packet",
        "Other:packet",
    ]
    assert len(runs) == 1 and runs[0].items is None  # left whole: its skeletons good, each "new"
    checked = d.skeletons.checked(runs)  # what the core gets of it one by one: both good, neither superseded
    assert [type(c).__name__ for c in checked] == ["SkeletonIn", "Other", "SkeletonIn"]
    assert [(c.user_id, c.superseded) for c in checked if not isinstance(c, Other)] == [(0, False), (1, False)]
    assert items[2].message.timetag == 5.0 and items[1].timetag == 5.0
    assert len(d) == 0


@settings(max_examples=100, deadline=None)
@given(
    client=st.sampled_from(["k", "k1", "k12", "k123", "", "ü", "x" * 65]),
    user=st.sampled_from([0, 5, 64, -1]),
    values=st.lists(floats, min_size=100, max_size=100),
    stamp=st.one_of(st.none(), st.floats(1e9, 2e9)),
    cut=st.integers(0, 8),
)
def test_a_skeleton_alone_in_a_bundle_reads_as_the_bare_message_does(client, user, values, stamp, cut):
    from kuatro.server.intake import Datagrams, Other, Skeleton
    from kuatro.wire.osc import encode_bundle, ntp_to_unix, unix_to_ntp

    v = np.array(values, dtype=np.float32).astype(np.float64).reshape(25, 4)
    message = skeleton(client, user, v)
    bundle = encode_bundle(stamp, [message])
    d = Datagrams()
    d.add(bundle if not cut else bundle[: len(bundle) - 4 * cut], 2.0, "a:1")
    (item,) = d.take()
    if cut:  # a truncated bundle is the ordinary decoder's to name
        assert isinstance(item, Other) and item.packet is not None
        return
    bare = JointIntake()
    bare.offer(message, None, 2.0, "a:1")
    (want,) = bare.take()
    assert isinstance(item, Skeleton)
    assert (item.client_id, item.user_id, item.status, item.reason) == (
        want.client_id,
        want.user_id,
        want.status,
        want.reason,
    )
    assert item.message == message
    assert item.timetag == ntp_to_unix(unix_to_ntp(stamp))
    if want.values is not None:
        np.testing.assert_array_equal(item.values, want.values)
