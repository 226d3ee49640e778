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
