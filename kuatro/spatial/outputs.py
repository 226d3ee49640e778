"""What the ``spatial`` view sends (SPEC.md §6): ADM-OSC v1.0, the IEM Plug-in Suite's encoders,
or raw gains. Each output turns a source's life — it appears, moves, goes — into OSC datagrams.

Object numbers start at 1. Positions are in the output frame (stage: x right, y up, front −z).
"""

from __future__ import annotations

import struct

import numpy as np

# Through the public face: the OSC codec is moving into ``kuatro.wire``.
from kuatro import encode_message


def _head(address: str, args: list[object]) -> bytes:
    """The address and type tags of a message with ``args``' types: what precedes the payload."""
    data = encode_message(address, args)
    return data[: len(data) - 4 * len(args)]  # every argument here is 4 bytes (i or f)


# Stage → ADM axes (ADM-OSC v1.0: x right, y front, z up): ADM x = x, ADM y = −z, ADM z = y.
# A proper rotation (det +1): the sound's left and right are not mirrored.
STAGE_TO_ADM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
DEFAULT_ROOM_M = 5.0


def adm_xyz(positions: np.ndarray, room_m: float = DEFAULT_ROOM_M) -> np.ndarray:
    """ADM-OSC cartesian coordinates (each −1…1) of stage positions ``(S, 3)``: rotated, divided
    by the room's half-extent ``room_m`` and clipped."""
    return np.clip(np.asarray(positions, dtype=np.float64) @ STAGE_TO_ADM.T / room_m, -1.0, 1.0)


def azimuth_elevation_deg(positions: np.ndarray, listener: np.ndarray) -> np.ndarray:
    """``(S, 2)``: azimuth (0 in front, positive to the left, −180…180) and elevation (positive
    up) in degrees of each position seen from ``listener`` — the IEM convention."""
    v = np.asarray(positions, dtype=np.float64) - listener
    azimuth = np.degrees(np.arctan2(-v[:, 0], -v[:, 2]))  # left is −x, front is −z
    elevation = np.degrees(np.arctan2(v[:, 1], np.hypot(v[:, 0], v[:, 2])))
    return np.stack([azimuth, elevation], axis=1)


class Output:
    """One output format. ``appear``/``move``/``go`` return the datagrams to send for an object;
    ``moves`` are rate-limited by the view, ``appear`` and ``go`` never are."""

    #: the datagrams ``move`` returns per call (for the view's rate limit)
    messages_per_move = 1
    #: at most 50 messages per second per object (ADM-OSC, SPEC §6); raw gains go every frame
    rate_limited = True

    def appear(self, obj: int, position: np.ndarray, gains: np.ndarray) -> list[bytes]:
        return self.move(obj, position, gains)

    def move(self, obj: int, position: np.ndarray, gains: np.ndarray) -> list[bytes]:
        raise NotImplementedError

    def go(self, obj: int) -> list[bytes]:
        return []


class AdmOsc(Output):
    """ADM-OSC v1.0: ``/adm/obj/{n}/xyz [f, f, f]``; ``gain [f]`` and ``mute [i]`` as an object
    appears (1.0, 0) and goes (0.0, 1)."""

    def __init__(self, room_m: float = DEFAULT_ROOM_M) -> None:
        self.room_m = room_m
        self._prefix: dict[int, bytes] = {}

    def _xyz_prefix(self, obj: int) -> bytes:
        prefix = self._prefix.get(obj)
        if prefix is None:
            prefix = self._prefix[obj] = _head(f"/adm/obj/{obj}/xyz", [0.0, 0.0, 0.0])
        return prefix

    def appear(self, obj: int, position: np.ndarray, gains: np.ndarray) -> list[bytes]:
        return [
            encode_message(f"/adm/obj/{obj}/gain", [1.0]),
            encode_message(f"/adm/obj/{obj}/mute", [0]),
            *self.move(obj, position, gains),
        ]

    def move(self, obj: int, position: np.ndarray, gains: np.ndarray) -> list[bytes]:
        x, y, z = adm_xyz(position[None, :], self.room_m)[0].tolist()
        return [self._xyz_prefix(obj) + struct.pack(">fff", x, y, z)]

    def go(self, obj: int) -> list[bytes]:
        return [encode_message(f"/adm/obj/{obj}/gain", [0.0]), encode_message(f"/adm/obj/{obj}/mute", [1])]


class IemEncoders(Output):
    """The IEM Plug-in Suite: ``/MultiEncoder/azimuth{i}`` and ``elevation{i}`` (input i = object
    − 1, as MultiEncoder counts from 0), ``mute{i}`` as the object appears and goes; or, with
    ``encoder="stereo"``, ``/StereoEncoder/azimuth`` and ``elevation`` for object 1 alone.
    Degrees, azimuth positive to the left."""

    messages_per_move = 2

    def __init__(self, listener: np.ndarray, encoder: str = "multi") -> None:
        self.listener = np.asarray(listener, dtype=np.float64)
        self.encoder = encoder

    def _addresses(self, obj: int) -> tuple[str, str] | None:
        if self.encoder == "stereo":
            return ("/StereoEncoder/azimuth", "/StereoEncoder/elevation") if obj == 1 else None
        return f"/MultiEncoder/azimuth{obj - 1}", f"/MultiEncoder/elevation{obj - 1}"

    def appear(self, obj: int, position: np.ndarray, gains: np.ndarray) -> list[bytes]:
        unmute = [encode_message(f"/MultiEncoder/mute{obj - 1}", [0.0])] if self.encoder == "multi" else []
        return unmute + self.move(obj, position, gains)

    def move(self, obj: int, position: np.ndarray, gains: np.ndarray) -> list[bytes]:
        addresses = self._addresses(obj)
        if addresses is None:
            return []
        azimuth, elevation = azimuth_elevation_deg(position[None, :], self.listener)[0].tolist()
        return [encode_message(addresses[0], [azimuth]), encode_message(addresses[1], [elevation])]

    def go(self, obj: int) -> list[bytes]:
        return [encode_message(f"/MultiEncoder/mute{obj - 1}", [1.0])] if self.encoder == "multi" else []


class RawGains(Output):
    """``/kuatro/gains [i object, f g_1, ..., f g_N]``, one gain per speaker in channel order,
    every frame the source moves."""

    rate_limited = False

    def __init__(self, speakers: int) -> None:
        self._prefix = _head("/kuatro/gains", [0] + [0.0] * speakers)
        self._format = struct.Struct(f">i{speakers}f")

    def move(self, obj: int, position: np.ndarray, gains: np.ndarray) -> list[bytes]:
        return [self._prefix + self._format.pack(obj, *gains.tolist())]
