"""A strict OSC 1.0 codec.

Kuatro decodes and encodes OSC itself rather than through python-osc because the server must
name what is wrong with every bad packet (python-osc drops them silently), must read bundle
timetags exactly (they are capture times), and sits on the per-frame path, where encoding with
precomputed layouts is several times faster. python-osc serves as the independent reference in
the tests.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from kuatro.errors import BadInput

# Seconds between the NTP epoch (1900) and the Unix epoch (1970).
NTP_UNIX_OFFSET_S = 2_208_988_800
IMMEDIATELY = 1  # the OSC timetag that means "now"
MAX_PACKET = 65_507  # the largest UDP payload over IPv4
MAX_BUNDLE_DEPTH = 8

_INT = struct.Struct(">i")
_FLOAT = struct.Struct(">f")
_UINT64 = struct.Struct(">Q")


@dataclass(frozen=True, slots=True)
class OscMessage:
    """A decoded message. ``timetag`` is the enclosing bundle's time (Unix seconds), or None
    when the message came bare or in a bundle stamped "immediately"."""

    address: str
    args: tuple[Any, ...]
    timetag: float | None = None


def ntp_to_unix(ntp: int) -> float | None:
    if ntp == IMMEDIATELY:
        return None
    return (ntp >> 32) - NTP_UNIX_OFFSET_S + (ntp & 0xFFFFFFFF) / 2**32


def unix_to_ntp(t: float | None) -> int:
    if t is None:
        return IMMEDIATELY
    seconds = math.floor(t)
    fraction = int((t - seconds) * 2**32)
    return ((int(seconds) + NTP_UNIX_OFFSET_S) << 32) | min(fraction, 0xFFFFFFFF)


# ---------------------------------------------------------------------------------- decoding


def _read_string(data: bytes, i: int, what: str) -> tuple[str, int]:
    end = data.find(b"\x00", i)
    if end < 0:
        raise BadInput("malformed-packet", f"{what} is not terminated")
    try:
        text = data[i:end].decode("utf-8")
    except UnicodeDecodeError:
        raise BadInput("malformed-packet", f"{what} is not valid UTF-8") from None
    i = (end + 4) & ~3
    if i > len(data):
        raise BadInput("malformed-packet", f"{what} padding runs past the end")
    return text, i


def _need(data: bytes, i: int, n: int, what: str) -> None:
    if i + n > len(data):
        raise BadInput("malformed-packet", f"packet ends inside {what}")


def decode_message(data: bytes, timetag: float | None = None) -> OscMessage:
    """Decode one OSC message. Raises ``BadInput`` naming what is wrong."""
    if not data.startswith(b"/"):
        raise BadInput("malformed-packet", "an OSC message must start with '/'")
    if len(data) % 4:
        raise BadInput("malformed-packet", f"length {len(data)} is not a multiple of 4")
    address, i = _read_string(data, 0, "address")
    if i >= len(data):
        return OscMessage(address, (), timetag)  # no type tag string: OSC 1.0 allows it
    if data[i : i + 1] != b",":
        raise BadInput("malformed-packet", "type tag string must start with ','")
    tags, i = _read_string(data, i, "type tags")
    args: list[Any] = []
    for tag in tags[1:]:
        if tag == "i":
            _need(data, i, 4, "an int")
            args.append(_INT.unpack_from(data, i)[0])
            i += 4
        elif tag == "f":
            _need(data, i, 4, "a float")
            args.append(_FLOAT.unpack_from(data, i)[0])
            i += 4
        elif tag in "sS":
            s, i = _read_string(data, i, "a string argument")
            args.append(s)
        elif tag == "d":
            _need(data, i, 8, "a double")
            args.append(struct.unpack_from(">d", data, i)[0])
            i += 8
        elif tag == "h":
            _need(data, i, 8, "an int64")
            args.append(struct.unpack_from(">q", data, i)[0])
            i += 8
        elif tag == "b":
            _need(data, i, 4, "a blob size")
            size = _INT.unpack_from(data, i)[0]
            if size < 0:
                raise BadInput("malformed-packet", "negative blob size")
            _need(data, i + 4, size, "a blob")
            args.append(bytes(data[i + 4 : i + 4 + size]))
            i = (i + 4 + size + 3) & ~3
        elif tag == "t":
            _need(data, i, 8, "a timetag")
            args.append(ntp_to_unix(_UINT64.unpack_from(data, i)[0]))
            i += 8
        elif tag == "c":
            _need(data, i, 4, "a char")
            args.append(chr(_INT.unpack_from(data, i)[0] & 0x10FFFF))
            i += 4
        elif tag == "T":
            args.append(True)
        elif tag == "F":
            args.append(False)
        elif tag in "NI":
            args.append(None if tag == "N" else math.inf)
        else:
            raise BadInput("malformed-packet", f"unsupported type tag {tag!r}")
    return OscMessage(address, tuple(args), timetag)


@dataclass(frozen=True, slots=True)
class FastJoints:
    """A ``/jointCoordinates`` message read by ``JointMessageDecoder``: ``values`` is
    ``(25, 4)`` x, y, z, confidence in SPEC joint order."""

    client_id: str
    user_id: int
    values: Any
    timetag: float | None = None


def decode_packet(data: bytes, joints: JointMessageDecoder | None = None) -> list[OscMessage | FastJoints]:
    """Decode a datagram (a message or a bundle, bundles nested) into its messages, each with
    the timetag of its innermost bundle. With ``joints``, full skeletons in the common layout
    come out as ``FastJoints``. Raises ``BadInput``."""
    if len(data) > MAX_PACKET:
        raise BadInput("too-large", f"{len(data)} bytes")
    out: list[OscMessage | FastJoints] = []
    _decode_into(data, None, out, 0, joints)
    return out


def _decode_into(
    data: bytes, timetag: float | None, out: list[Any], depth: int, joints: JointMessageDecoder | None = None
) -> None:
    if data.startswith(b"#bundle\x00"):
        if depth >= MAX_BUNDLE_DEPTH:
            raise BadInput("malformed-packet", "bundles nested too deep")
        _need(data, 8, 8, "the bundle timetag")
        tag = ntp_to_unix(_UINT64.unpack_from(data, 8)[0])
        inner = timetag if tag is None else tag
        i = 16
        while i < len(data):
            _need(data, i, 4, "a bundle element size")
            size = _INT.unpack_from(data, i)[0]
            if size <= 0 or size % 4:
                raise BadInput("malformed-packet", f"bundle element size {size}")
            _need(data, i + 4, size, "a bundle element")
            _decode_into(data[i + 4 : i + 4 + size], inner, out, depth + 1, joints)
            i += 4 + size
    else:
        fast = joints.decode(data) if joints is not None else None
        if fast is not None:
            out.append(FastJoints(fast[0], fast[1], fast[2], timetag))
        else:
            out.append(decode_message(data, timetag))


# ---------------------------------------------------------------------------------- encoding


def encode_string(s: str) -> bytes:
    raw = s.encode("utf-8")
    return raw + b"\x00" * (4 - len(raw) % 4)


def encode_message(address: str, args: Sequence[Any] = ()) -> bytes:
    """Encode one message: str → s, int → i (h beyond 32 bits), float → f (d beyond float32),
    bool → T/F, bytes → b, None → N."""
    tags = [","]
    payload: list[bytes] = []
    for a in args:
        if isinstance(a, bool):
            tags.append("T" if a else "F")
        elif isinstance(a, int):
            if -(2**31) <= a < 2**31:
                tags.append("i")
                payload.append(_INT.pack(a))
            else:
                tags.append("h")
                payload.append(struct.pack(">q", a))
        elif isinstance(a, float):
            try:
                payload.append(_FLOAT.pack(a))
                tags.append("f")
            except OverflowError:  # beyond float32: send it as a double rather than fail
                payload.append(struct.pack(">d", a))
                tags.append("d")
        elif isinstance(a, str):
            tags.append("s")
            payload.append(encode_string(a))
        elif isinstance(a, (bytes, bytearray)):
            tags.append("b")
            payload.append(_INT.pack(len(a)) + bytes(a) + b"\x00" * (-len(a) % 4))
        elif a is None:
            tags.append("N")
        else:
            # numpy scalars land here
            if hasattr(a, "dtype"):
                return encode_message(address, [x.item() if hasattr(x, "item") else x for x in args])
            raise TypeError(f"cannot encode {type(a).__name__} in OSC")
    return encode_string(address) + encode_string("".join(tags)) + b"".join(payload)


def encode_typed(address: str, tags: str, args: Sequence[Any] = ()) -> bytes:
    """Encode one message with the type tags the receiver expects, not the ones Python's types
    suggest: ``encode_typed("/wek/inputs", "fff", [0, 1, 2])`` sends three float32 even though
    the values are ints (Wekinator refuses an int among its inputs).

    ``tags`` is the tag string without the comma; ``f`` ``d`` take any real number, ``i`` ``h``
    a whole number (a float with a fraction is refused, never rounded), ``s`` text, ``b`` bytes;
    ``T`` ``F`` ``N`` ``I`` take no argument. Raises ``ValueError`` naming the first argument
    that does not fit.
    """
    payload: list[bytes] = []
    values = iter(args)
    count = 0
    for tag in tags:
        if tag in "TFNI":
            continue
        try:
            a = next(values)
        except StopIteration:
            raise ValueError(f"{address}: type tags {tags!r} need more than {count} arguments") from None
        count += 1
        if hasattr(a, "item") and not isinstance(a, (bytes, bytearray)):
            a = a.item()  # numpy scalars
        what = f"{address}: argument {count} ({tag})"
        if tag in "fd":
            if isinstance(a, bool) or not isinstance(a, (int, float)):
                raise ValueError(f"{what}: expected a number, got {a!r}")
            payload.append(_FLOAT.pack(float(a)) if tag == "f" else struct.pack(">d", float(a)))
        elif tag in "ih":
            if isinstance(a, float) and a.is_integer():
                a = int(a)
            if isinstance(a, bool) or not isinstance(a, int):
                raise ValueError(f"{what}: expected a whole number, got {a!r}")
            if tag == "i" and not -(2**31) <= a < 2**31:
                raise ValueError(f"{what}: {a} does not fit in 32 bits")
            payload.append(_INT.pack(a) if tag == "i" else struct.pack(">q", a))
        elif tag == "s":
            if not isinstance(a, str):
                raise ValueError(f"{what}: expected text, got {a!r}")
            payload.append(encode_string(a))
        elif tag == "b":
            if not isinstance(a, (bytes, bytearray)):
                raise ValueError(f"{what}: expected bytes, got {type(a).__name__}")
            payload.append(_INT.pack(len(a)) + bytes(a) + b"\x00" * (-len(a) % 4))
        else:
            raise ValueError(f"{address}: unsupported type tag {tag!r}")
    if next(values, _END) is not _END:
        raise ValueError(f"{address}: more arguments than type tags {tags!r}")
    return encode_string(address) + encode_string("," + tags) + b"".join(payload)


_END = object()


def encode_bundle(timetag: float | None, elements: Iterable[bytes]) -> bytes:
    """A bundle of already encoded messages (or bundles), stamped ``timetag`` (Unix seconds)."""
    parts = [b"#bundle\x00", _UINT64.pack(unix_to_ntp(timetag))]
    for element in elements:
        parts.append(_INT.pack(len(element)))
        parts.append(element)
    return b"".join(parts)


def pack_bundles(messages: Iterable[bytes], limit: int = 1400) -> list[bytes]:
    """``messages`` (encoded) in as few bundles of at most ``limit`` bytes as keep their order,
    stamped "immediately"; a message larger than ``limit`` goes alone, as a bundle of one. The
    default is one Ethernet frame, so that no bundle is fragmented on the way."""
    out: list[bytes] = []
    group: list[bytes] = []
    size = 16  # "#bundle" and the timetag
    for m in messages:
        if group and size + 4 + len(m) > limit:
            out.append(encode_bundle(None, group))
            group, size = [], 16
        group.append(m)
        size += 4 + len(m)
    if group:
        out.append(encode_bundle(None, group))
    return out


# ------------------------------------------------------------- the /jointCoordinates fast path


class JointMessageEncoder:
    """Encodes ``/jointCoordinates``-shaped messages (some leading arguments, then
    ``s name, f x, f y, f z, f c`` per reported joint) without a Python loop over joints.

    The bytes of the joint names never change, so for each set of reported joints the encoder
    keeps a template with the names in place and the byte offsets of the floats; a frame only
    scatters its big-endian floats into a copy of the template.
    """

    def __init__(self, joint_names: Sequence[str]) -> None:
        import numpy as np

        self._np = np
        self._names = [encode_string(n) for n in joint_names]
        self._layouts: dict[bytes, tuple[Any, Any, bytes]] = {}

    def _layout(self, mask: Any) -> tuple[Any, Any, bytes]:
        np = self._np
        key = mask.tobytes()
        layout = self._layouts.get(key)
        if layout is None:
            parts: list[bytes] = []
            offsets: list[int] = []
            pos = 0
            for j in np.flatnonzero(mask):
                name = self._names[j]
                parts.append(name + b"\x00" * 16)
                offsets.extend(range(pos + len(name), pos + len(name) + 16))
                pos += len(name) + 16
            template = np.frombuffer(b"".join(parts), dtype=np.uint8).copy()
            tags = "sffff" * int(mask.sum())
            layout = (template, np.array(offsets, dtype=np.intp), tags.encode())
            if len(self._layouts) < 4096:  # bounded: masks come from the network
                self._layouts[key] = layout
        return layout

    def encode(self, address: str, lead: Sequence[Any], positions: Any, confidence: Any) -> bytes:
        """``positions`` (25, 3) and ``confidence`` (25,); joints with non-finite positions are
        left out."""
        np = self._np
        mask = np.isfinite(positions).all(axis=1)
        template, offsets, joint_tags = self._layout(mask)
        values = np.empty((int(mask.sum()), 4), dtype=">f4")
        values[:, :3] = positions[mask]
        values[:, 3] = confidence[mask]
        block = template.copy()
        block[offsets] = values.view(np.uint8).ravel()
        head = encode_message(address, lead)  # address, ",<lead tags>", lead payload
        addr_len = len(encode_string(address))
        lead_tags = head[addr_len:].split(b"\x00", 1)[0]  # b",si"
        tags = lead_tags + joint_tags
        tag_block = tags + b"\x00" * (4 - len(tags) % 4)
        lead_payload = head[addr_len + len(lead_tags) + (4 - len(lead_tags) % 4) :]
        return head[:addr_len] + tag_block + lead_payload + block.tobytes()


class JointMessageDecoder:
    """Decodes the common layout of ``/jointCoordinates`` — ``s client_id, i user_id`` then all
    25 joints in SPEC order — straight from the bytes with numpy, about an order of magnitude
    faster than decoding argument by argument. ``decode`` returns None for any other layout,
    and the caller falls back to ``decode_message``.
    """

    ADDRESS = b"/jointCoordinates\x00\x00\x00"

    def __init__(self, joint_names: Sequence[str]) -> None:
        import numpy as np

        self._np = np
        n = len(joint_names)
        self._n = n
        tags = ",si" + "sffff" * n
        self._head = self.ADDRESS + encode_string(tags)
        parts, float_offsets, name_offsets = [], [], []
        pos = 0
        for name in joint_names:
            raw = encode_string(name)
            parts.append(raw + b"\x00" * 16)
            name_offsets.extend(range(pos, pos + len(raw)))
            float_offsets.extend(range(pos + len(raw), pos + len(raw) + 16))
            pos += len(raw) + 16
        template = np.frombuffer(b"".join(parts), dtype=np.uint8)
        self._block_len = pos
        self._name_idx = np.array(name_offsets, dtype=np.intp)
        self._name_bytes = template[self._name_idx]
        self._float_idx = np.array(float_offsets, dtype=np.intp)

    def decode(self, data: bytes) -> tuple[str, int, Any] | None:
        """``(client_id, user_id, values)`` with ``values`` a ``(25, 4)`` float64 array of
        x, y, z, confidence, or None when ``data`` has another layout."""
        np = self._np
        head = self._head
        if not data.startswith(head):
            return None
        i = len(head)
        end = data.find(b"\x00", i)
        if end < 0:
            return None
        j = (end + 4) & ~3
        if len(data) != j + 4 + self._block_len:
            return None
        try:
            client_id = data[i:end].decode("utf-8")
        except UnicodeDecodeError:
            return None
        user_id = _INT.unpack_from(data, j)[0]
        block = np.frombuffer(data, dtype=np.uint8, offset=j + 4)
        if not np.array_equal(block[self._name_idx], self._name_bytes):
            return None
        values = block[self._float_idx].view(">f4").reshape(self._n, 4).astype(np.float64)
        return client_id, user_id, values
