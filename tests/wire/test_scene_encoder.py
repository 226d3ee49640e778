"""The scene encoder (everyone with all joints in one numpy operation) sends exactly the bytes
of SPEC §2's messages built one argument at a time."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pythonosc.osc_message import OscMessage as PyOscMessage

from kuatro.scene import SceneFrame
from kuatro.skeleton import HandState
from kuatro.wire.osc import encode_message
from kuatro.wire.protocol import joint_args
from kuatro.wire.scene import SceneEncoder


def reference(frame: SceneFrame, hand_rows: list[int]) -> list[bytes]:
    """SPEC §2's messages for ``frame``, encoded argument by argument."""
    out = [
        encode_message("/newUser", [int(p), *map(float, c)]) for p, c in zip(frame.new_users, frame.new_user_centres)
    ]
    for i, pid in enumerate(frame.user_ids.tolist()):
        out.append(encode_message("/jointCoordinates", [pid, *joint_args(frame.positions[i], frame.confidence[i])]))
    for i in hand_rows:
        for hand, name in enumerate(("left", "right")):
            out.append(
                encode_message("/handState", [int(frame.user_ids[i]), name, HandState(int(frame.hands[i, hand])).label])
            )
    out += [encode_message("/lostUser", [int(p)]) for p in frame.lost_users]
    return out


def frame_of(seed: int, n: int, missing: float, ids: list[int], t: float = 0.0) -> SceneFrame:
    rng = np.random.default_rng(seed)
    positions = rng.normal(scale=2.0, size=(n, 25, 3))
    positions[rng.random((n, 25)) < missing] = np.nan
    confidence = rng.random((n, 25))
    return SceneFrame(
        t=t,
        user_ids=np.array(ids[:n], dtype=np.int64),
        positions=positions,
        confidence=confidence,
        hands=rng.integers(0, 4, size=(n, 2)).astype(np.int8),
        new_users=tuple(ids[:1]),
        new_user_centres=((0.5, 1.0, 2.0),)[: min(n, 1)],
        lost_users=(999,),
    )


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n=st.integers(0, 9),
    missing=st.sampled_from([0.0, 0.0, 0.05, 0.5]),
    ids=st.lists(
        st.one_of(st.integers(0, 200), st.integers(2**31 - 2, 2**31 + 2)), min_size=9, max_size=9, unique=True
    ),
)
def test_the_scene_encodes_as_the_generic_encoder_does(seed, n, missing, ids):
    frame = frame_of(seed, n, missing, ids)
    got = SceneEncoder().encode(frame)
    assert got == reference(frame, list(range(n)))  # a new encoder sends every hand state


def test_every_full_skeleton_reads_back_with_its_own_numbers():
    frame = frame_of(3, 6, 0.0, [4, 9, 1, 7, 2, 30])
    messages = SceneEncoder().joint_messages(frame)
    assert len(messages) == 6
    for i, data in enumerate(messages):
        params = PyOscMessage(data).params
        assert params[0] == frame.user_ids[i] and len(params) == 1 + 5 * 25
        xyzc = np.array([p for k, p in enumerate(params[1:]) if k % 5]).reshape(25, 4)
        np.testing.assert_allclose(xyzc[:, :3], frame.positions[i], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(xyzc[:, 3], frame.confidence[i], rtol=1e-6, atol=1e-7)


def test_hand_states_go_out_on_change_and_every_refresh():
    enc = SceneEncoder(hand_refresh_s=1.0)
    frame = frame_of(1, 2, 0.0, [5, 6], t=0.0)
    assert sum(m.startswith(b"/handState") for m in enc.encode(frame)) == 4
    later = frame_of(1, 2, 0.0, [5, 6], t=0.5)
    assert not any(m.startswith(b"/handState") for m in enc.encode(later))
    hands = later.hands.copy()
    hands[1, 0] = (hands[1, 0] + 1) % 4
    changed = SceneFrame(
        t=0.6, user_ids=later.user_ids, positions=later.positions, confidence=later.confidence, hands=hands
    )
    assert sum(m.startswith(b"/handState") for m in enc.encode(changed)) == 2
    assert sum(m.startswith(b"/handState") for m in enc.encode(frame_of(1, 2, 0.0, [5, 6], t=1.7))) == 4


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    frames=st.lists(
        st.tuples(
            st.integers(0, 12),  # people
            st.sampled_from([0.0, 0.0, 0.0, 0.05]),  # joints missing
            st.booleans(),  # someone new or lost
            st.sampled_from([0.0, 0.0, 0.3, 1.2]),  # time since the last frame (hands refreshed each 1 s)
        ),
        min_size=1,
        max_size=8,
    ),
    limit=st.sampled_from([1400, 4000, 8192]),
    big_id=st.booleans(),
)
def test_a_frame_in_one_bundle_is_the_bundle_of_its_messages(seed, frames, limit, big_id):
    """``bundles`` (the usual frame built as its bundle at once) gives, frame after frame, the bytes
    ``pack_bundles`` makes of ``encode``'s messages, and reads back as them."""
    from kuatro.wire.osc import pack_bundles
    from kuatro.wire.scene import bundle_elements

    fast, generic = SceneEncoder(), SceneEncoder()
    rng = np.random.default_rng(seed)
    t = 0.0
    for k, (n, missing, changes, dt) in enumerate(frames):
        t += dt
        ids = list(range(n)) if not big_id else [*range(n - 1), 2**31 + 5][:n]
        frame = frame_of(seed + k, n, missing, ids, t)
        hands = np.zeros((n, 2), dtype=np.int8) if rng.random() < 0.8 else frame.hands
        frame = SceneFrame(
            t=t,
            user_ids=frame.user_ids,
            positions=frame.positions,
            confidence=frame.confidence,
            hands=hands,
            new_users=frame.new_users if changes else (),
            new_user_centres=frame.new_user_centres if changes else (),
            lost_users=frame.lost_users if changes else (),
        )
        datagrams, messages = fast.bundles(frame, limit)
        expected = generic.encode(frame)
        assert datagrams == pack_bundles(expected, limit)
        assert (messages if messages is not None else [m for d in datagrams for m in bundle_elements(d)]) == expected


def test_the_usual_frame_is_built_as_its_bundle():
    """Six people with all joints, nobody new or lost, hands unchanged: the one bundle at once."""
    from kuatro.wire.osc import pack_bundles

    encoder, generic = SceneEncoder(), SceneEncoder()
    for t, built in ((0.0, False), (0.1, True), (1.5, False), (1.6, True)):  # hands sent, then again after 1 s
        frame = frame_of(7, 6, 0.0, list(range(6)), t)
        frame = SceneFrame(t, frame.user_ids, frame.positions, frame.confidence, np.zeros((6, 2), dtype=np.int8))
        datagrams, messages = encoder.bundles(frame, 8192)
        assert (messages is None) == built
        assert datagrams == pack_bundles(generic.encode(frame), 8192)
