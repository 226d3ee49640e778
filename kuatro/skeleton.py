"""Skeletons as the whole of Kuatro sees them (SPEC.md §1).

Joint arrays always use the joint order of ``JOINTS``: ``(25, 3)`` positions in metres and
``(25,)`` confidences for one body, ``(users, 25, 3)`` and ``(users, 25)`` for many. A joint that
no sensor reported has NaN coordinates and confidence 0.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

JOINTS: tuple[str, ...] = (
    "SpineBase",
    "SpineMid",
    "Neck",
    "Head",
    "ShoulderLeft",
    "ElbowLeft",
    "WristLeft",
    "HandLeft",
    "ShoulderRight",
    "ElbowRight",
    "WristRight",
    "HandRight",
    "HipLeft",
    "KneeLeft",
    "AnkleLeft",
    "FootLeft",
    "HipRight",
    "KneeRight",
    "AnkleRight",
    "FootRight",
    "SpineShoulder",
    "HandTipLeft",
    "ThumbLeft",
    "HandTipRight",
    "ThumbRight",
)
N_JOINTS = len(JOINTS)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINTS)}

# Kinect v2 bone tree: (parent, child) joint indices, used by the simulator and by views.
BONES: tuple[tuple[int, int], ...] = tuple(
    (JOINT_INDEX[a], JOINT_INDEX[b])
    for a, b in (
        ("SpineBase", "SpineMid"),
        ("SpineMid", "SpineShoulder"),
        ("SpineShoulder", "Neck"),
        ("Neck", "Head"),
        ("SpineShoulder", "ShoulderLeft"),
        ("ShoulderLeft", "ElbowLeft"),
        ("ElbowLeft", "WristLeft"),
        ("WristLeft", "HandLeft"),
        ("HandLeft", "HandTipLeft"),
        ("WristLeft", "ThumbLeft"),
        ("SpineShoulder", "ShoulderRight"),
        ("ShoulderRight", "ElbowRight"),
        ("ElbowRight", "WristRight"),
        ("WristRight", "HandRight"),
        ("HandRight", "HandTipRight"),
        ("WristRight", "ThumbRight"),
        ("SpineBase", "HipLeft"),
        ("HipLeft", "KneeLeft"),
        ("KneeLeft", "AnkleLeft"),
        ("AnkleLeft", "FootLeft"),
        ("SpineBase", "HipRight"),
        ("HipRight", "KneeRight"),
        ("KneeRight", "AnkleRight"),
        ("AnkleRight", "FootRight"),
    )
)

# The trunk joints give a body's position for identity: they are the most stable ones.
TRUNK = np.array([JOINT_INDEX[n] for n in ("SpineBase", "SpineMid", "SpineShoulder", "Neck")])

_IN_TRUNK = np.isin(np.arange(N_JOINTS), TRUNK)
_ONES3 = np.ones(3)

TRACKED = 1.0
INFERRED = 0.5
NOT_TRACKED = 0.0


class HandState(IntEnum):
    """Hand states in tie-breaking order: unknown < open < closed < lasso (SPEC.md §1)."""

    UNKNOWN = 0
    OPEN = 1
    CLOSED = 2
    LASSO = 3

    @classmethod
    def parse(cls, text: str) -> HandState:
        """``"open"`` → ``HandState.OPEN``; raises ``ValueError`` for anything else."""
        try:
            return cls[text.upper()]
        except KeyError:
            raise ValueError(f"unknown hand state {text!r} (expected one of {HAND_STATE_NAMES})") from None

    @property
    def label(self) -> str:
        return self.name.lower()


HAND_STATE_NAMES: tuple[str, ...] = tuple(s.label for s in HandState)
HANDS: tuple[str, ...] = ("left", "right")


def body_centre(positions: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Centre of a body ``(25, 3)`` for identity: the mean of its reported trunk joints, or of all
    reported joints when no trunk joint is reported; NaN when nothing is reported."""
    ok = confidence > 0
    trunk = ok[TRUNK]
    if trunk.any():
        return positions[TRUNK][trunk].mean(axis=0)
    if ok.any():
        return positions[ok].mean(axis=0)
    return np.full(3, np.nan)


def body_centres(positions: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """``body_centre`` for ``(n, 25, 3)`` bodies at once → ``(n, 3)``."""
    # (Matrix products, not reductions over the short xyz axis: numpy is several times faster.)
    ok = (confidence > 0) & np.isfinite(positions @ _ONES3)  # NaN and inf propagate
    use = ok & (_IN_TRUNK | ~ok[:, TRUNK].any(axis=1, keepdims=True))
    count = use.sum(axis=1)
    filled = positions.copy()
    filled[~use] = 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        return (use[:, None, :] @ filled)[:, 0] / count[:, None]  # nothing reported: NaN
