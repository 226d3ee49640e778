"""A fixed set of OSC messages whose numbers change every frame, rendered with numpy.

The OSC presets send many small messages per person and frame (75 single-float channels for
TouchDesigner, 27 joint and hand messages for KinectV2-OSC). Their addresses, type tags and
constant arguments never change for a given person, so a ``MessageTable`` encodes every message
once, with zeros where the numbers go, and a frame only gathers the templates and scatters its
big-endian words into place: no Python loop over joints or messages per frame (the only
per-message Python work left is handing each datagram to the socket).

A string argument that changes per frame (a joint's ``Tracked``/``Inferred``/``NotTracked``) is
a *choice*: the table keeps one template per option, and the frame picks one by index.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import product
from typing import Any

import numpy as np

from kuatro import encode_typed

#: the numbers of one word argument: from the float vector or from the int vector
FLOAT, INT = "float", "int"


@dataclass(frozen=True)
class Arg:
    """One argument of a ``Message``.

    - a constant: ``Arg("s", value="head")``, ``Arg("i", value=3)``;
    - a number that changes per frame: ``Arg("f", slot=7)`` (the float vector's slot 7) or
      ``Arg("i", slot=2, source=INT)`` (the int vector's slot 2); ``f`` may also read the int
      vector and ``i`` the float vector (rounded), whatever the receiver wants;
    - a choice: ``Arg("s", slot=0, options=("Tracked", "Inferred", "NotTracked"))``, the int
      vector's slot picking the option.
    """

    tag: str  # a word argument (``slot`` without ``options``) is ``f`` or ``i``: 4 bytes
    value: Any = None
    slot: int | None = None
    source: str = FLOAT
    options: tuple[str, ...] = ()

    @property
    def is_word(self) -> bool:
        return self.slot is not None and not self.options


@dataclass(frozen=True)
class Message:
    address: str
    args: tuple[Arg, ...] = field(default_factory=tuple)

    @property
    def tags(self) -> str:
        return "".join(a.tag for a in self.args)


class MessageTable:
    """Renders ``messages`` for one frame's float and int vectors; see the module docstring."""

    def __init__(self, messages: Sequence[Message]) -> None:
        self.messages = tuple(messages)
        for m in self.messages:
            for a in m.args:
                if a.is_word and a.tag not in "fi":
                    raise ValueError(f"{m.address}: a number that changes per frame is sent as f or i, not {a.tag!r}")
        n = len(self.messages)
        templates: list[bytes] = []
        rel_offsets: list[list[int]] = []
        bases: list[int] = []
        choice_slots: list[list[int]] = []
        radices: list[list[int]] = []
        sources: list[list[tuple[str, int, str]]] = []
        for m in self.messages:
            choices = [a for a in m.args if a.options]
            bases.append(len(templates))
            slots, radix, r = [], [], 1
            for a in reversed(choices):  # the last choice varies fastest, as in itertools.product
                slots.append(int(a.slot))  # type: ignore[arg-type]
                radix.append(r)
                r *= len(a.options)
            choice_slots.append(slots[::-1])
            radices.append(radix[::-1])
            sources.append([(a.source, int(a.slot), a.tag) for a in m.args if a.is_word])  # type: ignore[arg-type]
            for picks in product(*(range(len(a.options)) for a in choices)) if choices else [()]:
                data, offsets = _template(m, picks)
                templates.append(data)
                rel_offsets.append(offsets)
        self._flat = np.frombuffer(b"".join(templates), dtype=np.uint8)
        lengths = np.array([len(t) for t in templates], dtype=np.intp)
        self._vlen = lengths
        self._vstart = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.intp)
        self._base = np.array(bases, dtype=np.intp)
        k = max([len(s) for s in choice_slots] + [1])
        self._cslot = np.zeros((n, k), dtype=np.intp)
        self._radix = np.zeros((n, k), dtype=np.intp)
        self._nopt = np.ones((n, k), dtype=np.intp)
        for i, (slots, radix) in enumerate(zip(choice_slots, radices)):
            self._cslot[i, : len(slots)] = slots
            self._radix[i, : len(radix)] = radix
            opts = [len(a.options) for a in self.messages[i].args if a.options]
            self._nopt[i, : len(opts)] = opts
        w = max([len(s) for s in sources] + [0])
        self._nw = np.array([len(s) for s in sources], dtype=np.intp)
        self._rel = np.zeros((len(templates), w), dtype=np.intp)
        for v, offsets in enumerate(rel_offsets):
            self._rel[v, : len(offsets)] = offsets
        # Which word of the frame's words each argument takes, and how it is written.
        self._word_float = np.zeros((n, w), dtype=bool)  # written as float32 (else int32)
        self._word_from_int = np.zeros((n, w), dtype=bool)  # read from the int vector
        self._word_slot = np.zeros((n, w), dtype=np.intp)
        for i, srcs in enumerate(sources):
            for j, (source, slot, tag) in enumerate(srcs):
                self._word_float[i, j] = tag == "f"
                self._word_from_int[i, j] = source == INT
                self._word_slot[i, j] = slot
        self._word_mask = np.arange(w) < self._nw[:, None]

    @classmethod
    def stack(
        cls, tables: Sequence[MessageTable], float_strides: Sequence[int], int_strides: Sequence[int]
    ) -> MessageTable:
        """One table rendering ``tables`` one after the other, from one float vector and one int
        vector: table ``k`` reads its slots shifted by the sum of the strides before it. Used to
        render every person of a frame in one call; built from the compiled arrays, no
        re-encoding."""
        new = cls.__new__(cls)
        new.messages = tuple(m for t in tables for m in t.messages)
        k = max(t._cslot.shape[1] for t in tables)
        w = max(t._rel.shape[1] for t in tables)

        def pad(a: np.ndarray, width: int, fill: int | bool) -> np.ndarray:
            out = np.full((a.shape[0], width), fill, dtype=a.dtype)
            out[:, : a.shape[1]] = a
            return out

        fo = np.concatenate([[0], np.cumsum(float_strides)[:-1]]).astype(np.intp)
        io = np.concatenate([[0], np.cumsum(int_strides)[:-1]]).astype(np.intp)
        flat_off = np.concatenate([[0], np.cumsum([len(t._flat) for t in tables])[:-1]])
        var_off = np.concatenate([[0], np.cumsum([len(t._vlen) for t in tables])[:-1]])
        new._flat = np.concatenate([t._flat for t in tables])
        new._vlen = np.concatenate([t._vlen for t in tables])
        new._vstart = np.concatenate([t._vstart + off for t, off in zip(tables, flat_off)]).astype(np.intp)
        new._base = np.concatenate([t._base + off for t, off in zip(tables, var_off)]).astype(np.intp)
        new._cslot = np.concatenate([pad(t._cslot, k, 0) + i for t, i in zip(tables, io)])
        new._radix = np.concatenate([pad(t._radix, k, 0) for t in tables])
        new._nopt = np.concatenate([pad(t._nopt, k, 1) for t in tables])
        new._nw = np.concatenate([t._nw for t in tables])
        new._rel = np.concatenate([pad(t._rel, w, 0) for t in tables])
        new._word_float = np.concatenate([pad(t._word_float, w, False) for t in tables])
        new._word_from_int = np.concatenate([pad(t._word_from_int, w, False) for t in tables])
        new._word_slot = np.concatenate(
            [
                pad(t._word_slot, w, 0) + np.where(pad(t._word_from_int, w, False), i, f)
                for t, f, i in zip(tables, fo, io)
            ]
        )
        new._word_mask = np.arange(w) < new._nw[:, None]
        return new

    def __len__(self) -> int:
        return len(self.messages)

    def render(self, floats: np.ndarray, ints: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(buffer, starts, lengths)``: message ``i`` is ``buffer[starts[i]:starts[i] + lengths[i]]``.

        Non-finite floats are sent as 0 (a receiver that wants floats wants numbers); choice
        indices out of range are clipped to the last option."""
        floats = np.nan_to_num(np.asarray(floats, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        ints = np.zeros(1, dtype=np.int64) if ints is None or len(ints) == 0 else np.asarray(ints, dtype=np.int64)
        pick = np.clip(ints[np.minimum(self._cslot, len(ints) - 1)], 0, self._nopt - 1)
        vid = self._base + (pick * self._radix).sum(axis=1)
        lens = self._vlen[vid]
        starts = np.cumsum(lens) - lens
        gather = np.repeat(self._vstart[vid] - starts, lens) + np.arange(int(lens.sum()))
        buf = self._flat[gather]
        if self._rel.shape[1]:
            mask = self._word_mask
            from_int = self._word_from_int[mask]
            slot = self._word_slot[mask]
            value = np.where(from_int, ints[np.minimum(slot, len(ints) - 1)], floats[np.minimum(slot, len(floats) - 1)])
            as_float = self._word_float[mask]
            words = np.empty((len(value), 4), dtype=np.uint8)
            words[as_float] = value[as_float].astype(">f4").view(np.uint8).reshape(-1, 4)
            words[~as_float] = np.rint(value[~as_float]).astype(">i4").view(np.uint8).reshape(-1, 4)
            pos = (starts[:, None] + self._rel[vid])[mask]
            buf[pos[:, None] + np.arange(4)] = words
        return buf, starts, lens

    def datagrams(
        self, floats: np.ndarray, ints: np.ndarray | None = None, send: np.ndarray | None = None
    ) -> list[bytes]:
        """The messages as datagrams; ``send`` (bool per message) leaves some out."""
        buf, starts, lens = self.render(floats, ints)
        data = buf.tobytes()
        rows = range(len(starts)) if send is None else np.flatnonzero(send).tolist()
        s, n = starts.tolist(), lens.tolist()
        return [data[s[i] : s[i] + n[i]] for i in rows]


def _template(m: Message, picks: tuple[int, ...]) -> tuple[bytes, list[int]]:
    """One message with zeros for its word arguments, and their byte offsets."""
    values: list[Any] = []
    choice = iter(picks)
    for a in m.args:
        if a.options:
            values.append(a.options[next(choice)])
        elif a.is_word:
            values.append(0)
        else:
            values.append(a.value)
    data = encode_typed(m.address, m.tags, values)
    pos = _padded(m.address) + _padded("," + m.tags)
    offsets: list[int] = []
    for a, v in zip(m.args, values):
        if a.is_word:
            offsets.append(pos)
        pos += len(encode_typed("/", a.tag, [v])) - 8  # the argument's own bytes ("/" and ",x" take 8)
    return data, offsets


def _padded(text: str) -> int:
    """Bytes of an OSC string: UTF-8, a NUL, padded to a multiple of 4."""
    return (len(text.encode("utf-8")) + 4) & ~3
