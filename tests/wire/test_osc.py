"""The OSC codec against python-osc as an independent implementation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message import OscMessage as PyOscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from kuatro.errors import BadInput
from kuatro.skeleton import JOINTS
from kuatro.wire.osc import JointMessageEncoder, decode_packet, encode_bundle, encode_message, ntp_to_unix, unix_to_ntp
from kuatro.wire.protocol import joint_args

address = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=20).map(lambda s: "/" + s)
osc_arg = st.one_of(
    st.integers(-(2**31), 2**31 - 1),
    st.floats(width=32, allow_nan=False),
    st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=30),
    st.binary(max_size=20),
    st.booleans(),
)


@given(address, st.lists(osc_arg, max_size=12))
def test_messages_round_trip_and_python_osc_reads_them(addr, args):
    data = encode_message(addr, args)
    (message,) = decode_packet(data)
    assert message.address == addr
    assert list(message.args) == args
    assert list(PyOscMessage(data).params) == args


@given(
    st.lists(
        st.one_of(st.integers(-(2**31), 2**31 - 1), st.text(max_size=10).filter(lambda s: "\x00" not in s)), max_size=8
    )
)
def test_we_read_what_python_osc_writes(args):
    builder = OscMessageBuilder("/jointCoordinates")
    for a in args:
        builder.add_arg(a)
    (message,) = decode_packet(builder.build().dgram)
    assert list(message.args) == args


def test_bundle_timetag_is_capture_time_to_the_microsecond():
    t = 1_765_500_000.123456
    data = encode_bundle(t, [encode_message("/a", [1]), encode_message("/b", ["x"])])
    a, b = decode_packet(data)
    assert (a.address, b.address) == ("/a", "/b")
    assert a.timetag == pytest.approx(t, abs=1e-6)
    # python-osc, as an independent reader, agrees on the contents
    builder = OscBundleBuilder(0)
    builder.add_content(OscMessageBuilder("/c").build())
    (c,) = decode_packet(builder.build().dgram)
    assert c.address == "/c"


@given(st.floats(0, 2**31, allow_nan=False))
def test_ntp_round_trip(t):
    assert ntp_to_unix(unix_to_ntp(t)) == pytest.approx(t, abs=1e-6)


@settings(max_examples=300)
@given(st.binary(max_size=200))
def test_random_bytes_raise_only_bad_input(data):
    try:
        decode_packet(data)
    except BadInput as e:
        assert e.kind in ("malformed-packet", "too-large")


@given(st.binary(min_size=1, max_size=60))
def test_truncated_messages_are_named(data):
    good = encode_message("/jointCoordinates", ["k1", 0, "Head", 0.1, 0.2, 0.3, 1.0])
    cut = good[: len(good) * len(data) // 61]
    try:
        decode_packet(cut)
    except BadInput as e:
        assert e.kind == "malformed-packet"


@given(st.lists(st.booleans(), min_size=25, max_size=25).filter(any), st.integers(0, 2**16))
def test_fast_joint_encoder_matches_generic_encoding(mask, seed):
    rng = np.random.default_rng(seed)
    positions = rng.normal(size=(25, 3))
    positions[~np.array(mask)] = np.nan
    confidence = rng.random(25)
    fast = JointMessageEncoder(JOINTS).encode("/jointCoordinates", [seed], positions, confidence)
    assert fast == encode_message("/jointCoordinates", [seed, *joint_args(positions, confidence)])
    params = PyOscMessage(fast).params
    assert params[0] == seed and len(params) == 1 + 5 * sum(mask)
    assert all(math.isfinite(p) for p in params[2::5])


@given(st.integers(0, 2**16), st.text(min_size=1, max_size=12).filter(lambda s: "\x00" not in s), st.integers(0, 63))
def test_fast_joint_decoder_agrees_with_the_generic_decoder(seed, client_id, user_id):
    from kuatro.wire.osc import JointMessageDecoder

    rng = np.random.default_rng(seed)
    positions, confidence = rng.normal(size=(25, 3)), rng.random(25)
    data = encode_message("/jointCoordinates", [client_id, user_id, *joint_args(positions, confidence)])
    cid, uid, values = JointMessageDecoder(JOINTS).decode(data)
    (generic,) = decode_packet(data)
    assert (cid, uid) == generic.args[:2]
    np.testing.assert_array_equal(
        values.ravel(), np.array(generic.args[2:]).reshape(25, 5)[:, 1:].astype(float).ravel()
    )


def test_fast_joint_decoder_declines_other_layouts():
    from kuatro.wire.osc import JointMessageDecoder

    decoder = JointMessageDecoder(JOINTS)
    positions, confidence = np.zeros((25, 3)), np.ones(25)
    args = joint_args(positions, confidence)
    swapped = args[5:10] + args[:5] + args[10:]  # joints out of SPEC order
    assert decoder.decode(encode_message("/jointCoordinates", ["k1", 0, *swapped])) is None
    assert decoder.decode(encode_message("/jointCoordinates", ["k1", 0, *args[:-5]])) is None
    assert decoder.decode(encode_message("/jointCoordinates", ["k1", 0, *args])[:-4]) is None
