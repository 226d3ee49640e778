"""Joint names as a composer writes them: ``"HandLeft"``, ``"hand_left"``, ``"left-hand"`` and
``"left hand"`` all name the Kinect v2 joint ``HandLeft`` (``kuatro.skeleton.JOINTS``)."""

from __future__ import annotations

from kuatro.piece.where import Where, did_you_mean
from kuatro.skeleton import JOINT_INDEX, JOINTS


def _normalise(name: str) -> str:
    return "".join(ch for ch in name.lower() if ch.isalnum())


_ALIASES: dict[str, str] = {}
for _joint in JOINTS:
    _ALIASES[_normalise(_joint)] = _joint
    for _side in ("Left", "Right"):
        if _joint.endswith(_side):
            _ALIASES[_normalise(_side + _joint[: -len(_side)])] = _joint


def lookup_joint(name: str) -> int | None:
    """The index in ``JOINTS`` of a joint name, None for an unknown one."""
    canonical = _ALIASES.get(_normalise(name)) if isinstance(name, str) else None
    return None if canonical is None else JOINT_INDEX[canonical]


def resolve_joint(name: str, where: Where) -> int:
    """The index in ``JOINTS`` of a joint name; ``PieceError`` at ``where`` for an unknown one."""
    if not isinstance(name, str):
        raise where.error(f"a joint is named by text like 'HandLeft', got {name!r}")
    canonical = _ALIASES.get(_normalise(name))
    if canonical is None:
        hint = did_you_mean(name, JOINTS) or f" (joints are {', '.join(JOINTS)})"
        raise where.error(f"unknown joint {name!r}{hint}")
    return JOINT_INDEX[canonical]
