"""The Server→View messages of SPEC.md §2, built from successive scene frames."""

from __future__ import annotations

import math

import numpy as np

from kuatro.scene import SceneFrame
from kuatro.skeleton import JOINTS, HandState
from kuatro.wire.osc import IMMEDIATELY, JointMessageEncoder, encode_message, encode_string, pack_bundles
from kuatro.wire.protocol import JOINT_BLOCK, JOINT_WORDS

_JOINTS_ADDRESS = "/jointCoordinates"


def _full_template() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A ``/jointCoordinates`` of one person with all 25 joints (``i user_id`` then
    ``s name, f x, f y, f z, f c`` per joint, SPEC §2) with zeros for the numbers, as big-endian
    32-bit words (every OSC field is whole words): the words, the word of the user id, and the
    words of x, y, z (75, joint by joint) and of the confidences (25)."""
    head = encode_string(_JOINTS_ADDRESS) + encode_string(",i" + "sffff" * len(JOINTS))
    template = np.frombuffer(head + b"\x00" * 4 + JOINT_BLOCK, dtype=">u4")
    block = JOINT_WORDS + len(head) // 4 + 1  # the joints follow the head and the user id
    return template, np.array([len(head) // 4]), block[:, :3].ravel(), block[:, 3].copy()


class SceneEncoder:
    """Server→View messages (SPEC.md §2) for successive frames.

    Hand states go out when they change, and again every ``hand_refresh_s`` so that a patch
    opened late learns them.

    Everyone whose 25 joints are all reported (the usual case once several sensors see a person)
    is encoded in one numpy operation: their user ids and floats are scattered into a copy of one
    constant template per person, and each message is a slice of the result. Anyone else goes
    through ``JointMessageEncoder`` (fewer joints, another layout). The bytes are the same either
    way (tests/wire/test_scene_encoder.py)."""

    def __init__(self, hand_refresh_s: float = 1.0) -> None:
        self._joints = JointMessageEncoder(JOINTS)
        self.hand_refresh_s = hand_refresh_s
        self._hands_sent: dict[int, tuple[int, int, float]] = {}
        self._template, self._id_word, self._xyz_words, self._conf_words = _full_template()
        self._words = len(self._template)
        self._size = 4 * self._words
        self._buffer = np.empty(0, dtype=">u4")  # grown to the most people seen
        self._index: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # k → flat word indices
        #: k → one bundle of k people's ``/jointCoordinates`` (``bundles``): its words and flat word indices
        self._bundle: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}

    def _hand_rows(self, frame: SceneFrame) -> list[int]:
        rows = []
        for i, (pid, left, right) in enumerate(
            zip(frame.user_ids.tolist(), frame.hands[:, 0].tolist(), frame.hands[:, 1].tolist())
        ):
            sent = self._hands_sent.get(pid)
            if sent is None or sent[0] != left or sent[1] != right or frame.t - sent[2] >= self.hand_refresh_s:
                self._hands_sent[pid] = (left, right, frame.t)
                rows.append(i)
        for pid in frame.lost_users:
            self._hands_sent.pop(pid, None)
        return rows

    def joint_messages(self, frame: SceneFrame) -> list[bytes]:
        """One ``/jointCoordinates`` per person, in the frame's order; joints with non-finite
        positions are left out."""
        n = len(frame.user_ids)
        if not n:
            return []
        ids = frame.user_ids
        full = np.isfinite(frame.positions).all(axis=(1, 2))
        # The template's "i" holds int32; larger ids (never made by the identity, but a frame
        # may come from anywhere) go the generic way, which picks "h".
        full &= (ids >= -(2**31)) & (ids < 2**31)
        k = int(full.sum())
        out: list[bytes] = []
        if k:
            rows = slice(None) if k == n else np.flatnonzero(full)
            index = self._index.get(k)
            if index is None:
                base = (np.arange(k) * self._words)[:, None]
                index = self._index[k] = (
                    (base + self._id_word).ravel(),
                    (base + self._xyz_words).ravel(),
                    (base + self._conf_words).ravel(),
                )
            if len(self._buffer) < k * self._words:
                self._buffer = np.empty(k * self._words, dtype=">u4")
            words = self._buffer[: k * self._words]
            words.reshape(k, self._words)[:] = self._template
            # The casts to big-endian int32 / float32 happen in the assignments.
            words.view(">i4")[index[0]] = ids[rows]
            floats = words.view(">f4")
            floats[index[1]] = frame.positions[rows].reshape(-1)
            floats[index[2]] = frame.confidence[rows].reshape(-1)
            raw = words.tobytes()
            size = self._size
            out = [raw[r * size : (r + 1) * size] for r in range(k)]
            if k == n:
                return out
        encoded = iter(out)
        return [
            next(encoded)
            if ok
            else self._joints.encode(_JOINTS_ADDRESS, [pid], frame.positions[i], frame.confidence[i])
            for i, (ok, pid) in enumerate(zip(full.tolist(), ids.tolist()))
        ]

    def encode(self, frame: SceneFrame) -> list[bytes]:
        """One datagram per message, in SPEC order: new users, skeletons, hands, lost users."""
        return self._encode(frame, self._hand_rows(frame))

    def bundles(self, frame: SceneFrame, limit: int) -> tuple[list[bytes], list[bytes] | None]:
        """``pack_bundles(self.encode(frame), limit)``, and the messages (``encode``'s). The usual
        frame of a show — everyone with all 25 joints, no one new or lost, no hand state to send,
        all in one bundle — is built as that bundle in one numpy operation (the messages None:
        ``bundle_elements`` reads them back), its bytes the same (tests/wire/test_scene_encoder.py)."""
        hand_rows = self._hand_rows(frame)
        n = len(frame.user_ids)
        if (
            n
            and not hand_rows
            and not len(frame.new_users)
            and not len(frame.lost_users)
            and 16 + n * (4 + self._size) <= limit
        ):
            ids = frame.user_ids.tolist()
            # (a finite sum: every number finite; one that overflows goes the messages' way)
            if math.isfinite(frame.positions.sum()) and min(ids) >= -(2**31) and max(ids) < 2**31:
                return [self._one_bundle(frame, n)], None
        messages = self._encode(frame, hand_rows)
        return pack_bundles(messages, limit), messages

    def _one_bundle(self, frame: SceneFrame, n: int) -> bytes:
        """The bundle (stamped "immediately") of the ``/jointCoordinates`` of ``n`` people, all joints reported."""
        layout = self._bundle.get(n)
        if layout is None:
            head = np.frombuffer(b"#bundle\x00" + IMMEDIATELY.to_bytes(8, "big"), dtype=">u4")
            element = np.concatenate([np.array([self._size], dtype=">u4"), self._template])
            base = (4 + 1 + np.arange(n) * len(element))[:, None]  # each message's first word
            layout = self._bundle[n] = (
                np.concatenate([head, np.tile(element, n)]).astype(">u4"),  # (concatenate gives native order)
                (base + self._id_word).ravel(),
                (base + self._xyz_words).ravel(),
                (base + self._conf_words).ravel(),
            )
        template, id_words, xyz_words, conf_words = layout
        words = template.copy()
        # The casts to big-endian int32 / float32 happen in the assignments, as in ``joint_messages``.
        words.view(">i4")[id_words] = frame.user_ids
        floats = words.view(">f4")
        floats[xyz_words] = frame.positions.reshape(-1)
        floats[conf_words] = frame.confidence.reshape(-1)
        return words.tobytes()

    def _encode(self, frame: SceneFrame, hand_rows: list[int]) -> list[bytes]:
        out = []
        for pid, centre in zip(frame.new_users, frame.new_user_centres):
            out.append(encode_message("/newUser", [int(pid), *map(float, centre)]))
        out += self.joint_messages(frame)
        if hand_rows:
            ids, hands = frame.user_ids.tolist(), frame.hands.tolist()
            for i in hand_rows:
                for hand, name in enumerate(("left", "right")):
                    out.append(encode_message("/handState", [ids[i], name, HandState(int(hands[i][hand])).label]))
        for pid in frame.lost_users:
            out.append(encode_message("/lostUser", [int(pid)]))
        return out


def bundle_elements(data: bytes) -> list[bytes]:
    """The elements of a bundle that ``pack_bundles`` made (not nested), in order."""
    out, at = [], 16
    while at < len(data):
        size = int.from_bytes(data[at : at + 4], "big")
        out.append(data[at + 4 : at + 4 + size])
        at += 4 + size
    return out


__all__ = ["SceneEncoder", "bundle_elements"]
