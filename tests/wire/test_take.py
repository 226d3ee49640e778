"""Takes (SPEC.md §3): writing, reading, checking, and surviving a crash."""

from __future__ import annotations

import gzip
import json
import logging
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bodies import body_at
from conftest import shared_data
from kinect2_json import kinect2_frames, write_kinect2_json
from kuatro.errors import TakeError
from kuatro.skeleton import HandState
from kuatro.wire.protocol import client_hand_messages, client_joint_message, parse_client_message
from kuatro.wire.take import TakeLine, TakeWriter, read_take


def squat_messages(client: str, frames: int, fps: float = 30.0) -> list[tuple[float, str, tuple]]:
    """A client that registers, sees one person bobbing up and down, and loses them."""
    out: list[tuple[float, str, tuple]] = [(0.0, "/registerDevice", (client, "kinect2"))]
    out.append((0.0, "/newUser", (client, 0, 0.0, 1.0, 2.0)))
    for k in range(frames):
        t = k / fps
        body = body_at(0.0, 2.0) - np.array([0.0, 0.2 * math.sin(k / 5.0) ** 2, 0.0])
        confidence = np.ones(25)
        confidence[15] = 0.5
        address, args = client_joint_message(client, 0, body, confidence)
        out.append((t, address, args))
        for address, args in client_hand_messages(client, 0, HandState.OPEN, HandState(k % 4)):
            out.append((t, address, args))
    out.append(((frames - 1) / fps, "/lostUser", (client, 0)))
    return out


@pytest.mark.parametrize("name", ["a.take.jsonl", "a.take.jsonl.gz"])
def test_round_trip(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    messages = squat_messages("k1", 40)
    with TakeWriter(path, {"source": "test", "notes": "squats"}) as writer:
        for t, address, args in messages:
            writer.write(t, address, args)
    assert path.read_bytes()[:2] == (b"\x1f\x8b" if name.endswith(".gz") else b'{"')

    take = read_take(path)
    assert take.header == {"format": "kuatro-take", "version": 1, "source": "test", "notes": "squats"}
    lines = list(take)
    assert lines == [TakeLine(round(t, 6), a, tuple(args)) for t, a, args in messages]
    assert take.client_ids == ("k1",)
    assert take.duration_s == pytest.approx(39 / 30)
    assert take.scan().lines == len(messages) and not take.scan().truncated
    assert list(take) == lines  # a take can be read again (a loop replays it)


def test_gzip_is_recognised_by_content_not_name(tmp_path: Path) -> None:
    plain = tmp_path / "a.take.jsonl"
    with TakeWriter(plain) as writer:
        writer.write(0.0, "/registerDevice", ("k1", "kinect2"))
    disguised = tmp_path / "b.take.jsonl"
    disguised.write_bytes(gzip.compress(plain.read_bytes()))
    assert list(read_take(disguised)) == list(read_take(plain))


def test_the_real_azure_take_reads() -> None:
    take = read_take(shared_data("takes/azure-dual-squats.take.jsonl"))
    assert take.header["format"] == "kuatro-take"
    lines = list(take)
    assert take.client_ids == ("master", "sub")
    assert 31.0 < take.duration_s < 33.0
    assert all(b.t >= a.t for a, b in zip(lines, lines[1:]))
    joints = [line for line in lines if line.address == "/jointCoordinates"]
    assert len(joints) > 1500
    # Every line is a valid SPEC message, with floats where SPEC types f.
    for line in joints[:50]:
        parse_client_message(line.address, line.args)
        assert all(type(v) is float for v in line.args[3::5])


# ------------------------------------------------------------------------ crash tolerance


def test_cut_short_last_line_is_skipped_with_a_warning(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "crash.take.jsonl"
    with TakeWriter(path) as writer:
        for t, address, args in squat_messages("k1", 5):
            writer.write(t, address, args)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 40])  # the process died in the middle of the last line
    with caplog.at_level(logging.WARNING, logger="kuatro.wire.take"):
        lines = list(read_take(path))
    assert len(lines) == len(squat_messages("k1", 5)) - 1
    assert f"{path}:" in caplog.text and "cut short" in caplog.text
    assert read_take(path).scan().truncated


def test_a_bad_line_in_the_middle_is_an_error_even_if_cut_short(tmp_path: Path) -> None:
    path = tmp_path / "bad.take.jsonl"
    with TakeWriter(path) as writer:
        for t, address, args in squat_messages("k1", 3):
            writer.write(t, address, args)
    lines = path.read_bytes().split(b"\n")
    lines[3] = lines[3][:30]
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(TakeError, match=rf"^{path}:4: not valid JSON"):
        list(read_take(path))


CRASHING_WRITER = """
import os, sys
from kuatro.wire.take import TakeWriter
w = TakeWriter(sys.argv[1], {"source": "crash test"}, flush_interval_s=0.0)
for k in range(100):
    w.write(k / 30, "/lostUser", ("k1", k % 6))
w.flush_interval_s = 1e9  # from here on nothing is flushed before the crash
for k in range(100, 150):
    w.write(k / 30, "/lostUser", ("k1", k % 6))
os._exit(1)  # no close, no gzip trailer, Python's buffers lost
"""


@pytest.mark.parametrize("name", ["crash.take.jsonl", "crash.take.jsonl.gz"])
def test_a_crashed_recording_reads_up_to_its_last_flush(
    tmp_path: Path, name: str, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / name
    with TakeWriter(path, {"source": "the old take"}) as old:
        old.write(0.0, "/lostUser", ("k0", 0))
    done = subprocess.run([sys.executable, "-c", CRASHING_WRITER, str(path)], capture_output=True, text=True)
    assert done.returncode == 1, done.stderr
    # The old take is whole; the crashed recording is the partial file beside it.
    assert read_take(path).header["source"] == "the old take" and len(list(read_take(path))) == 1
    (partial,) = tmp_path.glob(f"{name}.*.partial")
    take = read_take(partial)
    assert take.header["source"] == "crash test"
    with caplog.at_level(logging.WARNING, logger="kuatro.wire.take"):
        lines = list(take)
    assert 100 <= len(lines) <= 150
    assert [line.args[1] for line in lines] == [k % 6 for k in range(len(lines))]
    if name.endswith(".gz"):
        assert "gzip stream ends early" in caplog.text


class FakeMonotonic:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize("name", ["live.take.jsonl", "live.take.jsonl.gz"])
def test_data_reaches_the_disk_within_a_second(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    clock = FakeMonotonic()
    with TakeWriter(path, monotonic=clock) as writer:
        for k in range(60):
            clock.t = k * 0.1
            writer.write(k * 0.1, "/lostUser", ("k1", 0))
            on_disk = list(read_take(writer.temp_path))  # what a crash right now would leave
            written_a_second_ago = sum(1 for j in range(k + 1) if j * 0.1 <= clock.t - 1.0 + 1e-9)
            assert len(on_disk) >= written_a_second_ago
        assert len(list(read_take(writer.temp_path))) < 60  # it does buffer: not one fsync per line
        assert not path.exists()  # renamed into place only when complete
    assert len(list(read_take(path))) == 60


# ------------------------------------------------------------------------------ bad input

GOOD = '{"t": 0.5, "address": "/lostUser", "args": ["k1", 0]}'


@pytest.mark.parametrize(
    ("line", "what"),
    [
        ('{"t": 0.5, "address": "/lostUser", "args": ["k1", 0]', "not valid JSON"),
        ("[1, 2]", "expected an object"),
        ('{"address": "/lostUser", "args": ["k1", 0]}', "missing 't'"),
        ('{"t": NaN, "address": "/lostUser", "args": ["k1", 0]}', "not valid JSON"),
        ('{"t": -1, "address": "/lostUser", "args": ["k1", 0]}', "finite number of seconds"),
        ('{"t": "0", "address": "/lostUser", "args": ["k1", 0]}', "must be a number"),
        ('{"t": 0.1, "address": "/lostUser", "args": ["k1", 0]}', "goes backwards"),
        ('{"t": 1, "address": 7, "args": ["k1", 0]}', "address"),
        ('{"t": 1, "address": "/lostUser", "args": "k1"}', "must be a list"),
        ('{"t": 1, "address": "/hello", "args": []}', "unknown address"),
        ('{"t": 1, "address": "/jointCoordinates", "args": ["k1", 0, "Nose", 0, 0, 1, 1]}', "unknown joint"),
        (
            '{"t": 1, "address": "/jointCoordinates", "args": ["k1", 0, "Head", 0, 0, 1, 1e999]}',
            "not valid JSON|NaN or infinite",
        ),
        ('{"t": 1, "address": "/handState", "args": ["k1", 0, "left", "waving"]}', "waving"),
        ('{"t": 1, "address": "/registerView", "args": ["127.0.0.1", 9000]}', "View→Server"),
        ('{"t": 1, "address": "/newUser", "args": ["k1", 99999999999999999999999, 0, 0, 0]}', "user_id|too large"),
    ],
)
def test_a_bad_line_names_file_line_and_what(tmp_path: Path, line: str, what: str) -> None:
    path = tmp_path / "bad.take.jsonl"
    path.write_text('{"format": "kuatro-take", "version": 1}\n' + GOOD + "\n" + line + "\n" + GOOD + "\n")
    with pytest.raises(TakeError, match=rf"^{path}:3: .*({what})"):
        list(read_take(path))


@pytest.mark.parametrize(
    ("text", "what"),
    [
        ("", "empty file"),
        ("\n", "blank line"),
        ('{"format": "kuatro-take"}\n', "version None"),
        ('{"format": "kuatro-take", "version": 2}\n', "unsupported take version 2"),
        ('{"format": "other", "version": 1}\n', "not a take"),
        ("[[]]\n", "not a take: it starts with a list"),
        ("7\n", "take header"),
        ("hello\n", "not valid JSON"),
    ],
)
def test_a_bad_header_is_an_error(tmp_path: Path, text: str, what: str) -> None:
    path = tmp_path / "bad.take.jsonl"
    path.write_text(text)
    with pytest.raises(TakeError, match=rf"^{path}(:1)?: .*{what}"):
        read_take(path)


@pytest.mark.parametrize("source", ["synthetic", "real"])
def test_kinect_json_is_not_mistaken_for_a_take(source: str, tmp_path: Path) -> None:
    if source == "real":  # the real recording, where ../shared/data is beside the checkout
        path = shared_data("kinect2-json/exercise-reference.json")
    else:
        path = write_kinect2_json(tmp_path / "frames.json", kinect2_frames(3))
    with pytest.raises(TakeError, match="not a take: it starts with a list, like Kinect v2 JSON body frames"):
        read_take(path)


def test_a_line_without_end_is_refused_without_reading_it_all(tmp_path: Path) -> None:
    path = tmp_path / "huge.take.jsonl"
    path.write_bytes(b'{"format": "kuatro-take", "version": 1}\n' + b"x" * (3 << 20))
    with pytest.raises(TakeError, match=rf"^{path}:2: line longer than"):
        list(read_take(path))


def test_missing_file_and_corrupt_gzip(tmp_path: Path) -> None:
    with pytest.raises(TakeError, match="cannot read"):
        read_take(tmp_path / "nothing.take.jsonl")
    path = tmp_path / "corrupt.take.jsonl.gz"
    good = gzip.compress(b'{"format": "kuatro-take", "version": 1}\n' + (GOOD + "\n").encode() * 50)
    path.write_bytes(good[:40] + bytes(b ^ 0x5A for b in good[40:]))
    with pytest.raises(TakeError, match="corrupt gzip|not valid JSON|not UTF-8|:"):
        list(read_take(path))


def test_the_writer_refuses_what_the_reader_would(tmp_path: Path) -> None:
    with TakeWriter(tmp_path / "w.take.jsonl") as writer:
        writer.write(1.0, "/lostUser", ("k1", 0))
        with pytest.raises(TakeError, match="backwards"):
            writer.write(0.5, "/lostUser", ("k1", 0))
        with pytest.raises(TakeError, match="unknown joint"):
            writer.write(2.0, "/jointCoordinates", ("k1", 0, "Nose", 0.0, 0.0, 1.0, 1.0))
        with pytest.raises(TakeError, match="finite"):
            writer.write(math.nan, "/lostUser", ("k1", 0))
    assert [line.t for line in read_take(tmp_path / "w.take.jsonl")] == [1.0]


# ---------------------------------------------------------------------------- hypothesis

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=20,
)
addresses = st.sampled_from(
    ["/jointCoordinates", "/handState", "/newUser", "/lostUser", "/registerDevice", "/registerView", "/x"]
)
joint_names = st.sampled_from(["Head", "SpineBase", "HandLeft", "Nose", ""])
plausible_args = st.lists(
    st.one_of(st.sampled_from(["k1", "left", "open", "x"]), joint_names, st.integers(-2, 70), st.floats(), json_values),
    max_size=14,
)
plausible_lines = st.fixed_dictionaries(
    {
        "t": st.one_of(st.floats(-1, 100), st.integers(-1, 10**30), json_values),
        "address": st.one_of(addresses, json_values),
        "args": st.one_of(plausible_args, json_values),
    }
).map(lambda d: json.dumps(d, allow_nan=True))
any_line = st.one_of(
    plausible_lines,
    json_values.map(json.dumps),
    st.text(max_size=40),
    st.binary(max_size=40).map(lambda b: b.decode("latin-1")),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lines=st.lists(any_line, max_size=6), cut=st.integers(0, 200), compress=st.booleans())
def test_random_lines_raise_nothing_but_take_error(lines: list[str], cut: int, compress: bool) -> None:
    text = '{"format": "kuatro-take", "version": 1}\n' + "\n".join(lines)
    data = text.encode("utf-8", "surrogatepass")
    data = data[: max(len(data) - cut, 0)]
    if compress:
        data = gzip.compress(data)[: max(len(data) - cut // 4, 0)]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "random.take.jsonl"
        path.write_bytes(data)
        try:
            for line in read_take(path):
                assert isinstance(line, TakeLine) and math.isfinite(line.t)
                parse_client_message(line.address, line.args)
        except TakeError as e:
            assert str(e).startswith(str(path))
