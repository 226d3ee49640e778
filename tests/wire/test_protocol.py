"""SPEC.md §2 message checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from kuatro.errors import BadInput
from kuatro.skeleton import JOINTS, HandState
from kuatro.wire.protocol import (
    Hand,
    Joints,
    LostUser,
    NewUser,
    RegisterDevice,
    ViewRegistration,
    client_joint_message,
    parse_client_message,
)


def test_a_full_skeleton_parses_into_joint_order():
    rng = np.random.default_rng(1)
    positions, confidence = rng.normal(size=(25, 3)), np.full(25, 1.0)
    record = parse_client_message(*client_joint_message("k1", 3, positions, confidence))
    assert isinstance(record, Joints) and (record.client_id, record.user_id) == ("k1", 3)
    np.testing.assert_allclose(record.positions, positions)


def test_joints_in_any_order_and_subset():
    record = parse_client_message(
        "/jointCoordinates", ("k1", 0, "Head", 1.0, 2.0, 3.0, 0.5, "SpineBase", 0.0, 0.0, 1.0, 1.0)
    )
    assert record.confidence[JOINTS.index("Head")] == 0.5
    assert np.isnan(record.positions[JOINTS.index("Neck")]).all()
    assert record.confidence[JOINTS.index("Neck")] == 0.0


@pytest.mark.parametrize(
    "address, args, kind",
    [
        ("/jointCoordinates", ("k1", 0, "Nose", 0.0, 0.0, 0.0, 1.0), "unknown-joint"),
        ("/jointCoordinates", ("k1", 0, "Head", float("nan"), 0.0, 0.0, 1.0), "non-finite"),
        ("/jointCoordinates", ("k1", 0, "Head", float("inf"), 0.0, 0.0, 1.0), "non-finite"),
        ("/jointCoordinates", ("k1", 0, "Head", "x", 0.0, 0.0, 1.0), "wrong-types"),
        ("/jointCoordinates", ("k1", 0, "Head", 0.0, 0.0), "wrong-types"),
        ("/jointCoordinates", ("k1", 0), "wrong-types"),
        ("/jointCoordinates", (1, 0, "Head", 0.0, 0.0, 0.0, 1.0), "wrong-types"),
        ("/jointCoordinates", ("k1", 99, "Head", 0.0, 0.0, 0.0, 1.0), "bad-user-id"),
        ("/jointCoordinates", ("k1", 0, "Head", 0.0, 0.0, 0.0, 1.0, "Head", 0.0, 0.0, 0.0, 1.0), "duplicate-joint"),
        ("/jointCoordinates", ("k1", 0, "Head", 0.0, 0.0, 0.0, 7.0), "bad-confidence"),
        ("/handState", ("k1", 0, "middle", "open"), "bad-hand-state"),
        ("/handState", ("k1", 0, "left", "fist"), "bad-hand-state"),
        ("/newUser", ("k1", 0, 1.0, 2.0), "wrong-types"),
        ("/registerDevice", ("k1",), "wrong-types"),
        ("/registerView", ("127.0.0.1", 70000), "wrong-types"),
        ("/hello", (), "unknown-address"),
    ],
)
def test_bad_messages_name_their_kind(address, args, kind):
    with pytest.raises(BadInput) as e:
        parse_client_message(address, args)
    assert e.value.kind == kind


def test_the_other_messages():
    assert parse_client_message("/registerDevice", ("k1", "kinect2")) == RegisterDevice("k1", "kinect2")
    assert parse_client_message("/newUser", ("k1", 2, 0.0, 1, 2.5)) == NewUser("k1", 2, (0.0, 1.0, 2.5))
    assert parse_client_message("/lostUser", ("k1", 2)) == LostUser("k1", 2)
    assert parse_client_message("/handState", ("k1", 2, "right", "lasso")) == Hand("k1", 2, 1, HandState.LASSO)
    assert parse_client_message("/unregisterView", ("10.0.0.2", 9000)) == ViewRegistration("10.0.0.2", 9000, False)


@given(st.lists(st.one_of(st.integers(), st.floats(), st.text(max_size=12), st.booleans(), st.none()), max_size=30))
def test_anything_else_raises_only_bad_input(args):
    for address in ("/jointCoordinates", "/handState", "/newUser", "/lostUser", "/registerDevice", "/registerView"):
        try:
            parse_client_message(address, tuple(args))
        except BadInput:
            pass


def test_an_integer_beyond_float_range_is_bad_input_not_a_crash():
    with pytest.raises(BadInput) as e:
        parse_client_message("/newUser", ("k1", 0, 10**400, 0.0, 1.0))
    assert e.value.kind == "non-finite"
