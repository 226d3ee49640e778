"""The server's cheap per-datagram path for skeletons, and their batched check at step time.

Issue 10: decoding and checking each ``/jointCoordinates`` as it came cost 18–20 µs, a third of
the decode an ``np.array_equal`` on the joint names. Here a datagram in the common layout
(SPEC §2: ``s client_id, i user_id``, then all 25 joints in SPEC order, bare or in a bundle) is
recognised by its fixed header where it lies in the datagram (no copy), its client, user and
timetag read at fixed offsets and the datagram kept; nothing else is done until ``take``, which
checks every kept skeleton in one batched numpy operation — joint names compared as 32-bit words
against a template with the floats masked out, numbers finite, confidences in [0, 1] — and says,
in arrival order, which one of each track is the newest good frame. Everything else (other
layouts, other messages) goes the ordinary way, and the caller takes the kept skeletons first
so that the order of a sender's messages never changes.

``Datagrams`` is the whole input side of a step: every datagram, in arrival order, as kept
skeletons, messages decoded the ordinary way, or whole packets left for ``decode_packet`` (which
names what is wrong with them).

The checks and the kinds of bad input are exactly ``checked_joints``' (the client id's length,
then ``wire.protocol.joints_from_values``), which checks a skeleton of the fast decoder. What the
core gets of all of them is the same: checked skeletons (``SkeletonIn``, through
``FusionCore.receive_skeleton``; the server hands a run of good ones over as one ``SkeletonBatch``,
``JointIntake.batch``, issue 19). ``frame_input`` does the same for an in-process sensor's frame.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from itertools import repeat
from operator import itemgetter
from typing import TypeVar

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.errors import BadInput
from kuatro.fusion.inputs import SkeletonBatch, SkeletonIn
from kuatro.fusion.tracks import TrackKey
from kuatro.skeleton import HANDS, JOINTS, HandState
from kuatro.wire.osc import MAX_PACKET, OscMessage, decode_message, encode_string, ntp_to_unix
from kuatro.wire.peers import MAX_CLIENT_ID, short
from kuatro.wire.protocol import (
    BLOCK_WORDS,
    JOINT_BLOCK,
    MAX_CLIENT_USER_ID,
    NUMBER_WORDS,
    check_body_frame,
    decode_joint_blocks,
    joints_from_values,
)

ADDRESS = encode_string("/jointCoordinates")
HEAD = ADDRESS + encode_string(",si" + "sffff" * len(JOINTS))
BLOCK_LEN = len(JOINT_BLOCK)
#: ``n`` joint blocks joined → their numbers ``(n, 25, 4)`` and whether all are good
Decode = Callable[[bytes, int], tuple[np.ndarray, bool]]
# A block matches SPEC's joint names when, with its number words (``NUMBER_WORDS``, 100 of its
# ``BLOCK_WORDS``) masked out, it equals the template.
NAME_MASK = np.full(BLOCK_WORDS, 0xFFFFFFFF, dtype=np.uint32)
NAME_MASK[NUMBER_WORDS] = 0
NAME_WORDS = np.frombuffer(JOINT_BLOCK, dtype=np.uint32) & NAME_MASK


@dataclass(slots=True)
class Skeleton:
    """One kept ``/jointCoordinates``, checked by ``take``.

    ``status`` is ``"new"`` (the newest good frame of its track: the one to use), ``"old"``
    (good, but a newer frame of its track came in the same batch), ``"layout"`` (the joint
    names are not SPEC's in order: decode ``element`` the ordinary way) or the kind of bad
    input it is, with ``reason``."""

    client_id: str
    user_id: int
    timetag: float | None
    arrival: float
    sender: str
    element: bytes  # the datagram that holds the message, from ``start`` to ``stop``
    start: int = 0
    stop: int | None = None
    status: str = ""
    reason: str = ""
    values: np.ndarray | None = None  # (25, 4) x, y, z, confidence once checked
    index: int = -1  # its row in the ``JointIntake.values`` of the ``take`` that checked it

    @property
    def message(self) -> bytes:
        """The ``/jointCoordinates`` message's own bytes."""
        return self.element[self.start : self.stop] if self.start or self.stop is not None else self.element

    @property
    def good(self) -> bool:
        """Checked and good (``"new"`` or ``"old"``): ``checked`` is the core's input."""
        return self.status == "new" or self.status == "old"

    def checked(self) -> SkeletonIn:
        """What the core takes of a good skeleton (an ``"old"`` one marked superseded)."""
        v = self.values
        assert v is not None
        return SkeletonIn(
            self.client_id,
            self.user_id,
            v[:, :3],
            v[:, 3],
            self.timetag,
            self.arrival,
            self.sender,
            superseded=self.status == "old",
        )


@dataclass(slots=True)
class Run:
    """The skeletons of a sensor's usual bundle, its frame (issue 19): one client's, an element
    each, every skeleton element the size and header of the first, kept as one item, with the
    client's ``/handState`` messages between them as ``kuatro client`` sends them (``hands``).
    ``take`` checks the skeletons with the rest; when every skeleton kept is good and its
    track's only frame, the run stays whole and goes to the core as part of one batch;
    otherwise ``items`` holds it as the ``Skeleton``s and hand-state messages (``Other``) it
    is, each skeleton with its status, and they take its place."""

    client_id: str
    users: list[int]
    timetag: float | None
    arrival: float
    sender: str
    element: bytes  # the bundle
    joints_at: int  # where the first skeleton's joints start; the others' every ``step`` bytes
    step: int  # a skeleton element's size, with its size word
    index: int = -1  # its first row in the ``JointIntake.values`` of the ``take`` that checked it
    items: list[Skeleton | Other] | None = None
    #: where each skeleton's message starts when hand states lie between them (None: every ``step`` bytes from 20)
    starts: list[int] | None = None
    #: its ``/handState`` messages in order, as columns (issue 19: read once, never rebuilt as tuples):
    #: the run's skeleton each follows, its user, hand, state, and where it starts
    hand_columns: tuple[Sequence[int], Sequence[int], Sequence[int], Sequence[int], Sequence[int]] | None = None
    hand_size: int = 0  # a hand-state message's size
    #: where each skeleton's joints start, and that their names are SPEC's, when its layout says so (``RunLayout``)
    joints: list[int] | None = None
    #: read through a layout whose joint names are SPEC's, its client id's length good, its users in
    #: range and distinct: its skeletons are tracks of their own, good once their numbers are (``take``)
    plain: bool = False
    #: its skeletons' joint blocks, as bytes, in order (a ``plain`` run's layout's getter)
    blocks: Callable[[bytes], tuple[bytes, ...]] | None = None

    @property
    def hands(self) -> list[tuple[int, int, int, int, int]] | None:
        """Its ``/handState`` messages in order: (the run's skeleton it follows, user, hand, state,
        where it starts)."""
        columns = self.hand_columns
        return None if columns is None else list(zip(*columns))

    def expand(self) -> list[Skeleton | Other]:
        """Its skeletons and hand-state messages, one by one, in order, as ``Datagrams`` keeps
        each: a skeleton as ``JointIntake.keep`` does, a hand state decoded."""
        size = self.step - 4
        starts = self.starts if self.starts is not None else range(20, 20 + self.step * len(self.users), self.step)
        skeletons = [
            Skeleton(self.client_id, u, self.timetag, self.arrival, self.sender, self.element, a, a + size)
            for u, a in zip(self.users, starts)
        ]
        hands = self.hands
        if not hands:
            return skeletons  # type: ignore[return-value]
        out: list[Skeleton | Other] = []
        h, data = 0, self.element
        for k, skeleton in enumerate(skeletons):
            out.append(skeleton)
            while h < len(hands) and hands[h][0] == k:
                at = hands[h][4]
                message = decode_message(data[at : at + self.hand_size], self.timetag)
                out.append(Other(self.arrival, self.sender, message=message))
                h += 1
        return out

    def offsets(self) -> Sequence[int]:
        """Where each skeleton's joints start."""
        if self.joints is not None:
            return self.joints
        if self.starts is not None:
            into = self.joints_at - 20
            return [a + into for a in self.starts]
        return range(self.joints_at, self.joints_at + self.step * len(self.users), self.step)

    def hand_messages(self) -> int:
        """How many ``/handState`` messages it carries."""
        return 0 if self.hand_columns is None else len(self.hand_columns[0])


K = TypeVar("K", Skeleton, Run)


def checked_joints(
    client_id: str, user_id: int, values: np.ndarray, timetag: float | None, arrival: float, sender: str
) -> SkeletonIn:
    """A skeleton of the fast decoder (``wire.osc.FastJoints``: ``(25, 4)`` values) checked as the
    batch checks them. Raises ``BadInput``."""
    if len(client_id) > MAX_CLIENT_ID:
        raise BadInput(
            "long-client-id",
            f"/jointCoordinates: client id {short(client_id)} is longer than {MAX_CLIENT_ID} characters",
        )
    joints = joints_from_values(client_id, user_id, values)
    return SkeletonIn(client_id, user_id, joints.positions, joints.confidence, timetag, arrival, sender)


def frame_input(client_id: str, frame: BodyFrame, tracked: Iterable[TrackKey]) -> tuple[list[int], list[SkeletonIn]]:
    """An in-process sensor's body frame as what its messages would be (``kuatro.wire.client``):
    the user ids of ``client_id``'s ``tracked`` bodies that it ends (absent, or reassigned: lost
    first), and each body that reports a joint as a checked skeleton with its hands (unreported
    joints NaN with confidence 0, as the wire has them). The checks are the wire's
    (``check_body_frame``); raises ``BadInput``."""
    reported = check_body_frame(frame)
    ids = frame.ids.tolist()
    present = set(ids)
    lost = [k[1] for k in tracked if k[0] == client_id and (k[1] not in present or k[1] in frame.reassigned)]
    rows = np.flatnonzero(reported.any(axis=1)).tolist()
    if not rows:
        return lost, []
    if reported.all():
        positions, confidence = frame.positions, frame.confidence
    else:
        positions = np.where(reported[..., None], frame.positions, np.nan)
        confidence = np.where(reported, frame.confidence, 0.0)
    parts = [-1] * len(ids) if frame.parts is None else frame.parts.tolist()  # a simulation's casting
    skeletons = [
        SkeletonIn(
            client_id, ids[i], positions[i], confidence[i], frame.timetag, frame.t, hands=frame.hands[i], part=parts[i]
        )
        for i in rows
    ]
    return lost, skeletons


class JointIntake:
    """Keeps the skeletons of the common layout as they come; ``take`` checks them all at once."""

    def __init__(self) -> None:
        self._kept: list[Skeleton | Run] = []
        self._offsets: list[int] = []  # each kept skeleton's joints (a run's first)
        self._plain = 0  # how many of the kept are ``plain`` runs
        self._clients: dict[bytes, str | None] = {}  # client id bytes → str (None: not UTF-8)
        #: the last ``take``'s skeletons' values, (taken, 25, 4) x, y, z, confidence
        self.values = np.zeros((0, len(JOINTS), 4))
        self.expanded = False  # whether the last ``take`` expanded a run into its skeletons
        #: client id → arrival of its newest kept skeleton (what a step trigger waits for)
        self.latest: dict[str, float] = {}

    def __len__(self) -> int:
        return len(self._kept)

    def check(self, data: bytes, at: int = 0, stop: int | None = None) -> tuple[str, int, int] | None:
        """``(client_id, user_id, offset of the joints)`` if ``data[at:stop]`` is one OSC
        message, a skeleton in the common layout with a UTF-8 client id; None otherwise."""
        if not data.startswith(HEAD, at):
            return None
        i = at + len(HEAD)
        end = data.find(b"\x00", i, stop)
        if end < 0:
            return None
        j = end + 4 - (end - at) % 4  # past the NUL and the padding
        if (len(data) if stop is None else stop) != j + 4 + BLOCK_LEN:
            return None
        raw = data[i:end]
        client_id = self._clients.get(raw, "")
        if client_id == "":
            try:
                client_id = raw.decode("utf-8")
            except UnicodeDecodeError:
                client_id = None
            if len(self._clients) < 4096:  # a flood of made-up ids must not grow this forever
                self._clients[raw] = client_id
        if client_id is None:
            return None  # the ordinary decoder names the problem
        return client_id, int.from_bytes(data[j : j + 4], "big", signed=True), j + 4

    def keep(
        self,
        data: bytes,
        checked: tuple[str, int, int],
        timetag: float | None,
        arrival: float,
        sender: str,
        start: int = 0,
        stop: int | None = None,
    ) -> Skeleton:
        """Keep a skeleton that ``check`` recognised (``data[start:stop]``)."""
        client_id, user_id, at = checked
        return self._keep(Skeleton(client_id, user_id, timetag, arrival, sender, data, start, stop), at)

    def keep_run(self, run: Run) -> Run:
        """Keep the skeletons of a bundle's elements as one ``Run`` (``Datagrams._skeletons_of_one_client``)."""
        if run.plain:
            self._plain += 1
        return self._keep(run, run.joints_at)

    def _keep(self, kept: K, at: int) -> K:
        """Keep a skeleton or a run whose (first) joints start at ``at``."""
        self._kept.append(kept)
        self._offsets.append(at)
        if kept.client_id:
            self.latest[kept.client_id] = kept.arrival
        return kept

    def offer(self, data: bytes, timetag: float | None, arrival: float, sender: str) -> Skeleton | None:
        """Keep ``data`` (one OSC message, as bytes) if it is a skeleton in the common layout;
        None (nothing kept) for anything else, which the caller decodes the ordinary way."""
        checked = self.check(data)
        return None if checked is None else self.keep(data, checked, timetag, arrival, sender)

    def take(self, decode: Decode = decode_joint_blocks) -> list[Skeleton | Run]:
        """Every kept skeleton in arrival order, checked in one batched operation (``decode``:
        ``wire.protocol.decode_joint_blocks`` or a kernel's, ``StepKernel.decode_joints``), and forget
        them. Marks the newest good frame of each ``(client, user, sender)`` ``"new"``: the
        latest capture time (timetag; arrival without one), the later arrival on a tie. Runs
        stay whole when every skeleton is good and its track's only one; otherwise each is
        expanded (``Run.items``) and its skeletons and hand states are in the list in its place."""
        kept, offsets = self._kept, self._offsets
        plain = self._plain == len(kept)  # (the usual burst: only plain runs, ``Run.plain``)
        self._kept, self._offsets, self._plain = [], [], 0
        self.latest.clear()
        self.expanded = False
        if not kept:
            return kept
        parts: list[bytes | memoryview] = []
        for s, o in zip(kept, offsets):
            if isinstance(s, Run):
                if s.blocks is not None:
                    parts += s.blocks(s.element)
                else:
                    view = memoryview(s.element)
                    parts += [view[at : at + BLOCK_LEN] for at in s.offsets()]
            else:
                parts.append(memoryview(s.element)[o : o + BLOCK_LEN])
        n = len(parts)
        raw = b"".join(parts)
        names_ok = None  # (None: every name SPEC's, their layouts compared them)
        if not plain and not all(type(s) is Run and s.joints is not None for s in kept):
            words = np.frombuffer(raw, dtype=np.uint32).reshape(n, BLOCK_WORDS)
            names_ok = ((words & NAME_MASK) == NAME_WORDS).all(axis=1)
        # Every skeleton good, checked at once (the numbers; the names above, or by their layouts).
        values, numbers_ok = decode(raw, n)
        self.values = values
        conf = values[:, :, 3]
        good_all = numbers_ok and (names_ok is None or bool(names_ok.all()))
        if good_all and (  # the usual burst: every one good, each track once
            # (plain runs of distinct clients or senders: tracks of their own; two of one sender's
            # client, its users distinct across them: the general look at the tracks says so)
            (plain and len({(s.client_id, s.sender) for s in kept}) == len(kept)) or self._all_new(kept, n)
        ):
            k = 0
            for s in kept:
                if isinstance(s, Run):
                    s.index = k
                    k += len(s.users)
                else:
                    s.status, s.values, s.index = "new", values[k], k
                    k += 1
            return kept
        if names_ok is None:
            names_ok = np.ones(n, dtype=bool)
        # (each skeleton's: the same checks, row by row)
        finite = np.isfinite(values.sum(axis=(1, 2)))
        checks = names_ok & finite & ((conf >= 0) & (conf <= 1)).all(axis=1)
        singles: list[Skeleton] = []  # runs one by one, each skeleton with its status
        for s in kept:
            if isinstance(s, Run):
                self.expanded = True
                s.items = s.expand()
                singles += [x for x in s.items if isinstance(x, Skeleton)]
            else:
                singles.append(s)
        good = checks.tolist()
        best: dict[tuple[str, int, str], tuple[float, int]] = {}
        for k, s in enumerate(singles):
            if good[k] and 0 <= s.user_id <= MAX_CLIENT_USER_ID and 0 < len(s.client_id) <= MAX_CLIENT_ID:
                s.status, s.values, s.index = "old", values[k], k
                key = (s.client_id, s.user_id, s.sender)
                t = s.arrival if s.timetag is None else s.timetag
                if key not in best or t >= best[key][0]:
                    best[key] = (t, k)
            elif not names_ok[k]:
                s.status = "layout"
            elif len(s.client_id) > MAX_CLIENT_ID:
                s.status, s.reason = (
                    "long-client-id",
                    f"/jointCoordinates: client id {short(s.client_id)} is longer than {MAX_CLIENT_ID} characters",
                )
            elif not s.client_id:
                s.status, s.reason = "wrong-types", "/jointCoordinates: empty client_id"
            elif not 0 <= s.user_id <= MAX_CLIENT_USER_ID:
                s.status, s.reason = (
                    "bad-user-id",
                    f"/jointCoordinates: user_id {s.user_id} out of range 0..{MAX_CLIENT_USER_ID}",
                )
            elif not finite[k]:
                s.status, s.reason = "non-finite", "/jointCoordinates: NaN or infinite number"
            else:
                s.status, s.reason = "bad-confidence", "/jointCoordinates: confidence outside [0, 1]"
        for _, k in best.values():
            singles[k].status = "new"
        return [*singles]

    @staticmethod
    def _all_new(kept: list[Skeleton | Run], n: int) -> bool:
        """Whether ``n`` skeletons (kept alone or in runs) whose joints are good are all good and
        each the only one of its track (client, user, sender), so that each is its track's newest."""
        if not all(0 < len(c) <= MAX_CLIENT_ID for c in {s.client_id for s in kept}):
            return False
        if all(type(s) is Run for s in kept) and len({(s.client_id, s.sender) for s in kept}) == len(kept):
            # Runs of distinct clients or senders: tracks of two never meet.
            for s in kept:
                users = s.users  # type: ignore[union-attr]
                if not 0 <= min(users) <= max(users) <= MAX_CLIENT_USER_ID or len(set(users)) < len(users):
                    return False
            return True
        tracks: set[tuple[str, int, str]] = set()
        low, high = 0, MAX_CLIENT_USER_ID
        for s in kept:
            if isinstance(s, Run):
                users = s.users
                if not low <= min(users) <= max(users) <= high:
                    return False
                tracks.update(zip(repeat(s.client_id), users, repeat(s.sender)))
            else:
                if not low <= s.user_id <= high:
                    return False
                tracks.add((s.client_id, s.user_id, s.sender))
        return len(tracks) == n

    def checked(self, good: list[Skeleton | Run]) -> list[SkeletonIn | Other]:
        """Good skeletons and whole runs of the last ``take`` as what the core takes one by one, in
        order: each skeleton's ``checked()``, a run's skeletons as theirs would be, its hand states
        as the decoded messages they are (``Other``)."""
        out: list[SkeletonIn | Other] = []
        for s in good:
            if isinstance(s, Run):
                values = self.values[s.index : s.index + len(s.users)]
                skeletons = [
                    SkeletonIn(s.client_id, u, v[:, :3], v[:, 3], s.timetag, s.arrival, s.sender)
                    for u, v in zip(s.users, values)
                ]
                if not s.hand_messages():
                    out += skeletons
                    continue
                items = iter(skeletons)
                for item in s.expand():
                    out.append(next(items) if isinstance(item, Skeleton) else item)
            else:
                out.append(s.checked())
        return out

    def batch(self, good: list[Skeleton | Run]) -> SkeletonBatch:
        """Good skeletons and whole runs of the last ``take`` (in arrival order) as the core's
        batch: what their ``checked()`` say, the joints gathered in one operation, the runs' hand
        states as the batch's ``hand_states`` (``FusionCore.receive_skeletons``)."""
        cids: list[str] = []
        users: list[int] = []
        stamps: list[float | None] = []
        arrivals: list[float] = []
        senders: list[str] = []
        superseded: list[bool] = []
        rows: list[int] = []
        hand_states: list[tuple[int, int, int, int]] = []
        groups: list[tuple[int, int]] = []  # (the core's groups: a datagram's, merged as its groupby would)
        key: tuple[str, str, float | None, float] | None = None
        for s in good:
            if isinstance(s, Run):
                n = len(s.users)
                if s.hand_columns is not None and s.hand_columns[0]:
                    first = len(cids)
                    ks, us, sides, states, _ = s.hand_columns
                    hand_states += zip(map(first.__add__, ks), us, sides, states)
                cids += [s.client_id] * n
                users += s.users
                stamps += [s.timetag] * n
                arrivals += [s.arrival] * n
                senders += [s.sender] * n
                superseded += [False] * n
                rows += range(s.index, s.index + n)
            else:
                cids.append(s.client_id)
                users.append(s.user_id)
                stamps.append(s.timetag)
                arrivals.append(s.arrival)
                senders.append(s.sender)
                superseded.append(s.status == "old")
                rows.append(s.index)
            this = (s.client_id, s.sender, s.timetag, s.arrival)
            if this == key:
                groups[-1] = (len(cids), len(hand_states))
            else:
                groups.append((len(cids), len(hand_states)))
                key = this
        contiguous = rows[-1] - rows[0] == len(rows) - 1
        values = self.values[rows[0] : rows[-1] + 1] if contiguous else self.values[rows]
        return SkeletonBatch(
            cids,
            users,
            values[:, :, :3],
            values[:, :, 3],
            stamps,
            arrivals,
            senders,
            superseded,
            hand_states=hand_states or None,
            groups=groups,
        )


__all__ = ["Datagrams", "JointIntake", "Other", "Run", "Skeleton", "checked_joints", "frame_input"]


@dataclass(slots=True)
class Other:
    """Input that is not a kept skeleton: ``message`` (decoded, with its timetag) or a whole
    ``packet`` to decode the ordinary way."""

    arrival: float
    sender: str
    message: OscMessage | None = None
    packet: bytes | None = None


_BUNDLE = b"#bundle\x00"
# A ``/handState`` the core takes, as ``encode_message`` writes it: the address and types, then
# the client id, the user id, and a hand and a state of 8 bytes each (every name is 4 to 7 letters).
_HAND_HEAD = encode_string("/handState") + encode_string(",siss")
_HAND_SIDES = {encode_string(name): k for k, name in enumerate(HANDS)}
_HAND_STATES = {encode_string(state.label): int(state) for state in HandState}
assert all(len(b) == 8 for b in (*_HAND_SIDES, *_HAND_STATES))
#: a hand and a state's 16 bytes → (hand, state): one look-up a message
_HAND_WORDS = {h + v: (k, state) for h, k in _HAND_SIDES.items() for v, state in _HAND_STATES.items()}


#: a state's 8 bytes (its name, padded) → the state: what follows a hand's side in a hand state
_STATE_OF = {encode_string(state.label): int(state) for state in HandState}
#: learned layouts kept at most (a flood of senders and sizes must not grow the cache forever)
MAX_LAYOUTS = 256
#: datagrams read through layouts and compared at once at most (``Datagrams.settle``): a burst
#: of many sensors, but a flood in one read is compared in parts, never joined whole
MAX_UNSETTLED = 32


@dataclass(slots=True)
class _Joined:
    """Layouts of one burst's datagrams joined, for ``Datagrams.settle``'s one comparison, kept
    while the next burst's are the same (no allocation per burst: a burst's 46 kB joined and
    freed each time cost more than the comparisons it saved)."""

    ids: tuple[int, ...]  # the layouts' ids ...
    layouts: tuple[RunLayout, ...]  # ... and the layouts, kept alive so that an id is never another's
    mask: np.ndarray  # their masks, joined (uint32)
    template: bytes  # their templates, joined
    buffer: bytearray  # a buffer of their size: the datagrams copied in, masked in place ...
    words: np.ndarray  # ... through this uint32 view of it
    spans: list[slice]  # where each datagram goes in it

    @classmethod
    def of(cls, ids: tuple[int, ...], layouts: tuple[RunLayout, ...]) -> _Joined:
        mask = np.concatenate([layout.mask for layout in layouts])
        buffer = bytearray(mask.nbytes)
        ends = list(itertools.accumulate(len(layout.template) for layout in layouts))
        return cls(
            ids,
            layouts,
            mask,
            b"".join([layout.template for layout in layouts]),
            buffer,
            np.frombuffer(buffer, dtype=np.uint32),
            [slice(a, b) for a, b in zip([0, *ends], ends)],
        )


@dataclass(slots=True)
class RunLayout:
    """Where the parts of one sender's usual bundle lie, learned from one that
    ``Datagrams._skeletons_of_one_client`` read element by element (issue 19: that read was 30 µs
    of a burst's datagram, the most of any part). A datagram of the same size whose fixed words
    (``mask``: the bundle's and elements' heads and sizes, the client id, the joint names, the
    hands' sides) equal the learned one's (``template``) reads as that one did, with its own
    timetag, user ids and hand states, in one numpy comparison and two ``struct`` reads; anything
    else (another layout, a hand state the core refuses, a user id out of range in one) goes the
    element-by-element way, which names what it is."""

    mask: np.ndarray  # (words,) uint32: the fixed bits of every word
    template: bytes  # the learned datagram's words, masked
    users: struct.Struct  # the skeletons' user ids, in order
    hand_fields: struct.Struct | None  # each hand state's user id and state (8 bytes), in order
    client_id: str
    joints_at: int
    step: int
    starts: list[int] | None
    #: each hand state's skeleton it follows, hand, and where it starts, as three columns
    hand_slots: tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]
    hand_size: int
    joints: list[int] | None  # where each skeleton's joints start, when their names are SPEC's (else None)
    #: its runs' joint blocks (``Run.blocks``), when their names are SPEC's and the client id's length good
    blocks: Callable[[bytes], tuple[bytes, ...]] | None

    @classmethod
    def learn(cls, run: Run) -> RunLayout:
        """The layout of ``run``'s bundle (as ``_skeletons_of_one_client`` kept it)."""
        data = run.element
        words = len(data) // 4
        mask = np.full(words, 0xFFFFFFFF, dtype=np.uint32)
        mask[2:4] = 0  # the timetag
        user_at = [at - 4 for at in run.offsets()]
        for at in run.offsets():
            mask[at // 4 - 1] = 0  # the user id
            mask[at // 4 + NUMBER_WORDS] = 0
        slots: list[tuple[int, int, int]] = []
        hand_at: list[int] = []
        if run.hands:
            into = len(_HAND_HEAD) + len(data[20 + len(HEAD) : run.joints_at - 4])  # to the user id
            for k, _, side, _, at in run.hands:
                user = at + into
                mask[user // 4] = 0
                mask[user // 4 + 3 : user // 4 + 5] = 0  # the state, after the hand's 8 bytes
                slots.append((k, side, at))
                hand_at.append(user)
        fields = None
        if hand_at:
            fmt, pos = ">", 0
            for user in hand_at:
                fmt += f"{user - pos}xi8x8s"
                pos = user + 20
            fields = struct.Struct(fmt)
        fmt, pos = ">", 0
        for at in user_at:
            fmt += f"{at - pos}xi"
            pos = at + 4
        template = (np.frombuffer(data, dtype=np.uint32, count=words) & mask).tobytes()
        # (the names are part of the template: a run read through it has SPEC's when this one has)
        joints = list(run.offsets())
        blocks = np.frombuffer(data, dtype=np.uint32)[np.add.outer(np.array(joints) // 4, np.arange(BLOCK_WORDS))]
        names_ok = bool(((blocks & NAME_MASK) == NAME_WORDS).all())
        getter = None
        if names_ok and 0 < len(run.client_id) <= MAX_CLIENT_ID:
            spans = [slice(at, at + BLOCK_LEN) for at in joints]
            # (``itemgetter`` of one item gives the item, not a tuple of it)
            getter = itemgetter(*spans) if len(spans) > 1 else lambda data, one=spans[0]: (data[one],)
        return cls(
            mask,
            template,
            struct.Struct(fmt),
            fields,
            run.client_id,
            run.joints_at,
            run.step,
            run.starts,
            tuple(zip(*slots)) if slots else ((), (), ()),  # type: ignore[arg-type]
            run.hand_size,
            joints if names_ok else None,
            getter,
        )

    def read(self, data: bytes, timetag: float | None, arrival: float, sender: str) -> Run | None:
        """``data`` as the run the element-by-element read would keep, or None when it is not
        this layout or would not be kept as a run (then that read decides)."""
        return self.parse(data, timetag, arrival, sender) if self.matches(data) else None

    def matches(self, data: bytes) -> bool:
        """Whether ``data`` (of the learned size) has the learned datagram's fixed words."""
        return (np.frombuffer(data, dtype=np.uint32) & self.mask).tobytes() == self.template

    def parse(self, data: bytes, timetag: float | None, arrival: float, sender: str) -> Run | None:
        """``read`` without looking at the fixed words (``matches``: for a datagram whose words
        are compared with others', ``Datagrams.settle``): the run, or None when it would not be
        kept as one."""
        hands = None
        if self.hand_fields is not None:
            got = self.hand_fields.unpack_from(data)
            users, states = got[::2], tuple(map(_STATE_OF.get, got[1::2]))
            if None in states or not 0 <= min(users) <= max(users) <= MAX_CLIENT_USER_ID:
                return None
            ks, sides, ats = self.hand_slots
            hands = (ks, users, sides, states, ats)
        ids = list(self.users.unpack_from(data))
        plain = (
            self.blocks is not None and 0 <= min(ids) <= max(ids) <= MAX_CLIENT_USER_ID and len(set(ids)) == len(ids)
        )
        return Run(
            self.client_id,
            ids,
            timetag,
            arrival,
            sender,
            data,
            self.joints_at,
            self.step,
            -1,
            None,
            self.starts,
            hands,
            self.hand_size,
            self.joints,
            plain,
            self.blocks if plain else None,
        )


class Datagrams:
    """The datagrams since the last step, in arrival order, split cheaply: the skeletons of a
    datagram (bare, or elements of a bundle) go to a ``JointIntake``; a bundle's other elements
    are decoded at once (a bundle with one bad element is bad as a whole, as before); anything
    else is kept whole. ``take`` returns everything in order, the skeletons checked."""

    def __init__(self) -> None:
        self.skeletons = JointIntake()
        self._items: list[Skeleton | Run | Other] = []
        #: (sender, size) → the layout of its last bundle read element by element (``RunLayout``)
        self._layouts: dict[tuple[str, int], RunLayout] = {}
        #: the runs read through a layout since the last ``settle``, their fixed words not compared
        #: yet (they are the last of ``_items``, and kept nowhere else)
        self._unsettled: list[tuple[RunLayout, Run]] = []
        #: the last ``settle``'s layouts joined (``_Joined``): one burst's, the next's too
        self._joined: _Joined | None = None

    def __len__(self) -> int:
        return len(self._items)

    def add(self, data: bytes, arrival: float, sender: str, *, skeletons: bool = True) -> None:
        """One datagram. ``skeletons=False``: keep it whole (a sender whose skeletons must be
        refused one by one, as the ordinary path does).

        A datagram of a sender's learned layout (``RunLayout``) is read as that layout's run at
        once, but its fixed words are compared with the layout's in ``settle``, with those of
        the others that came meanwhile, in one operation (issue 19: three numpy calls for a
        burst, not for each datagram); until then it is not kept (``JointIntake.latest`` knows
        nothing of it). Anything else settles those first, so that what is kept, learned or
        decoded happens in arrival order, as if each were compared as it came."""
        if skeletons and len(data) <= MAX_PACKET:
            layout = self._layouts.get((sender, len(data)))
            if layout is not None:
                # A sender's usual bundle: what ``_skeletons_of_one_client`` would keep (a datagram
                # of its layout is nothing that ``_add`` keeps otherwise), once ``settle`` says so.
                run = layout.parse(data, ntp_to_unix(int.from_bytes(data[8:16], "big")), arrival, sender)
                if run is not None:
                    self._unsettled.append((layout, run))
                    self._items.append(run)
                    if len(self._unsettled) >= MAX_UNSETTLED:  # (a flood must not join without end)
                        self.settle()
                    return
        if self._unsettled:
            self.settle()
        self._add(data, arrival, sender, skeletons, False)

    def settle(self) -> None:
        """Compare the fixed words of the runs read through layouts since the last ``settle`` with
        their layouts', all in one operation, and keep them; when one does not match (junk of a
        layout's size, another layout), every one of them goes again the way it would have gone
        alone, in arrival order (``_add``: the same checks, counts and errors). Call it before
        looking at what was kept (``JointIntake.latest``: the step trigger); ``take`` does."""
        unsettled = self._unsettled
        if not unsettled:
            return
        self._unsettled = []
        layouts = tuple([layout for layout, _ in unsettled])
        ids = tuple(map(id, layouts))
        joined = self._joined
        if joined is None or joined.ids != ids:
            joined = self._joined = _Joined.of(ids, layouts)
        buffer, words = joined.buffer, joined.words
        for span, (_, run) in zip(joined.spans, unsettled):
            buffer[span] = run.element  # (the same size: a copy into place)
        keep_run = self.skeletons.keep_run
        # (masked in place, compared as bytes: no array made, no copy of it)
        np.bitwise_and(words, joined.mask, out=words)
        if buffer == joined.template:
            for _, run in unsettled:
                keep_run(run)
            return
        del self._items[len(self._items) - len(unsettled) :]
        for _, run in unsettled:
            self._add(run.element, run.arrival, run.sender, True, True)

    def _add(self, data: bytes, arrival: float, sender: str, skeletons: bool, learned: bool) -> None:
        """``add``'s ordinary way, everything before it settled; ``learned``: first through the
        sender's learned layout, if any, compared alone (``settle``'s way for a burst with one
        that does not match)."""
        items = self._items
        if skeletons and len(data) <= MAX_PACKET:
            intake = self.skeletons
            layout = self._layouts.get((sender, len(data))) if learned else None
            if layout is not None:
                run = layout.read(data, ntp_to_unix(int.from_bytes(data[8:16], "big")), arrival, sender)
                if run is not None:
                    items.append(intake.keep_run(run))
                    return
            if (
                data.startswith(HEAD, 20)
                and data.startswith(_BUNDLE)
                and int.from_bytes(data[16:20], "big", signed=True) == len(data) - 20
            ):
                # The usual datagram: one skeleton in a bundle that says when it was captured.
                # Its client, user and timetag read at fixed offsets, the datagram kept whole.
                checked = intake.check(data, 20)
                if checked is not None:
                    items.append(
                        intake.keep(data, checked, ntp_to_unix(int.from_bytes(data[8:16], "big")), arrival, sender, 20)
                    )
                    return
            elif data.startswith(HEAD):
                kept = intake.offer(data, None, arrival, sender)
                if kept is not None:
                    items.append(kept)
                    return
            if data.startswith(_BUNDLE) and self._bundle(data, arrival, sender):
                return
        items.append(Other(arrival, sender, packet=data))

    def _bundle(self, data: bytes, arrival: float, sender: str) -> bool:
        """A bundle of messages (not nested) whose skeletons are kept and other elements
        decoded; False (nothing kept) when it is anything else, malformed or nested."""
        n = len(data)
        if n < 16:
            return False
        timetag = ntp_to_unix(int.from_bytes(data[8:16], "big"))
        check = self.skeletons.check
        if self._skeletons_of_one_client(data, timetag, arrival, sender):
            return True
        # Every element's span and what it is, before anything is kept: one bad element makes
        # the whole packet bad, counted once, as before.
        pending: list[tuple[int, int, OscMessage | tuple[str, int, int]]] = []
        i = 16
        while i < n:
            if i + 4 > n:
                return False
            size = int.from_bytes(data[i : i + 4], "big", signed=True)
            a, b = i + 4, i + 4 + size
            if size <= 0 or size % 4 or b > n:
                return False
            if data.startswith(HEAD, a) and (checked := check(data, a, b)) is not None:
                pending.append((a, b, checked))
            else:
                element = data[a:b]
                if element.startswith(_BUNDLE):
                    return False  # nested: the ordinary decoder
                try:
                    pending.append((a, b, decode_message(element, timetag)))
                except BadInput:
                    return False
            i = b
        keep, items = self.skeletons.keep, self._items
        for a, b, what in pending:
            if isinstance(what, tuple):
                items.append(keep(data, what, timetag, arrival, sender, a, b))
            else:
                items.append(Other(arrival, sender, message=what))
        return True

    def _skeletons_of_one_client(self, data: bytes, timetag: float | None, arrival: float, sender: str) -> bool:
        """A sensor's usual bundle, its frame (issue 19): skeletons of one client, every skeleton
        element the size of the first and with its header (size, address, types, client id), so
        that the first's ``check`` says what each one's would, with the client's ``/handState``
        messages after any of them (``kuatro client``'s layout: each body's skeleton, then its
        hands), each hand, state and user id one the core takes; kept, True. False (nothing
        kept) otherwise: anything else, a hand state the core refuses among them, goes the
        ordinary way."""
        n = len(data)
        if n < 20 or not data.startswith(HEAD, 20):
            return False
        # (one of a learned layout was kept by ``add`` already: this one is new, or other)
        run = self._read_run(data, timetag, arrival, sender)
        if run is None:
            return False
        if len(self._layouts) >= MAX_LAYOUTS:
            self._layouts.clear()
        self._layouts[(sender, n)] = RunLayout.learn(run)
        self._items.append(self.skeletons.keep_run(run))
        return True

    def _read_run(self, data: bytes, timetag: float | None, arrival: float, sender: str) -> Run | None:
        """``_skeletons_of_one_client``'s read, element by element: the run, or None."""
        n = len(data)
        size = int.from_bytes(data[16:20], "big", signed=True)
        step = size + 4
        if size <= 0 or size % 4 or 16 + step > n:
            return None
        checked = self.skeletons.check(data, 20, 20 + size)
        if checked is None:
            return None
        client_id, _, joints_at = checked
        head = data[16 : joints_at - 4]  # up to the user id
        user_at = joints_at - 4 - 16
        if not (n - 16) % step:
            starts = range(16, n, step)
            if all(data.startswith(head, i) for i in starts):
                users = [int.from_bytes(data[i + user_at : i + user_at + 4], "big", signed=True) for i in starts]
                return Run(client_id, users, timetag, arrival, sender, data, joints_at, step)
        # Hand states among them: every element is one of the two.
        client = data[20 + len(HEAD) : joints_at - 4]  # the client id, padded
        hand_size = len(_HAND_HEAD) + len(client) + 4 + 16
        hand_head = hand_size.to_bytes(4, "big") + _HAND_HEAD + client
        hand_step, at_user = hand_size + 4, len(hand_head)
        users: list[int] = []
        skeleton_at: list[int] = []
        hands: list[tuple[int, int, int, int, int]] = []
        i = 16
        while i < n:
            if data.startswith(head, i):
                if i + step > n:
                    return None
                users.append(int.from_bytes(data[i + user_at : i + user_at + 4], "big", signed=True))
                skeleton_at.append(i + 4)
                i += step
            elif data.startswith(hand_head, i):
                if i + hand_step > n:
                    return None
                a = i + at_user
                user = int.from_bytes(data[a : a + 4], "big", signed=True)
                what = _HAND_WORDS.get(data[a + 4 : a + 20])
                if what is None or not 0 <= user <= MAX_CLIENT_USER_ID:
                    return None
                hands.append((len(users) - 1, user, *what, i + 4))
                i += hand_step
            else:
                return None
        columns = tuple(zip(*hands)) if hands else ((), (), (), (), ())
        return Run(
            client_id, users, timetag, arrival, sender, data, joints_at, step, -1, None, skeleton_at, columns, hand_size
        )

    def take(self, decode: Decode = decode_joint_blocks) -> list[Skeleton | Run | Other]:
        """Everything since the last ``take``, in arrival order; the skeletons checked (a run left
        whole is all good: see ``Run``; ``decode``: ``JointIntake.take``'s)."""
        self.settle()
        items, self._items = self._items, []
        self.skeletons.take(decode)
        if self.skeletons.expanded:
            items = [s for i in items for s in (i.items if type(i) is Run and i.items is not None else (i,))]
        return items
