"""Scene frames built by hand for the gesture tests: a standing body in stage coordinates
(y = height above the floor), moved joint by joint."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from kuatro.scene import SceneFrame
from kuatro.skeleton import JOINT_INDEX, N_JOINTS

# A 1.75 m person standing at the origin, facing the audience (-z): their left side is at -x (metres).
STANDING = {
    "SpineBase": (0.0, 1.00, 0.0),
    "SpineMid": (0.0, 1.25, 0.0),
    "Neck": (0.0, 1.55, 0.0),
    "Head": (0.0, 1.68, 0.0),
    "ShoulderLeft": (-0.2, 1.45, 0.0),
    "ElbowLeft": (-0.25, 1.18, 0.0),
    "WristLeft": (-0.27, 0.95, 0.0),
    "HandLeft": (-0.27, 0.88, 0.0),
    "ShoulderRight": (0.2, 1.45, 0.0),
    "ElbowRight": (0.25, 1.18, 0.0),
    "WristRight": (0.27, 0.95, 0.0),
    "HandRight": (0.27, 0.88, 0.0),
    "HipLeft": (-0.1, 0.95, 0.0),
    "KneeLeft": (-0.1, 0.50, 0.0),
    "AnkleLeft": (-0.1, 0.08, 0.0),
    "FootLeft": (-0.1, 0.03, 0.1),
    "HipRight": (0.1, 0.95, 0.0),
    "KneeRight": (0.1, 0.50, 0.0),
    "AnkleRight": (0.1, 0.08, 0.0),
    "FootRight": (0.1, 0.03, 0.1),
    "SpineShoulder": (0.0, 1.48, 0.0),
    "HandTipLeft": (-0.27, 0.80, 0.0),
    "ThumbLeft": (-0.24, 0.86, 0.03),
    "HandTipRight": (0.27, 0.80, 0.0),
    "ThumbRight": (0.24, 0.86, 0.03),
}


def body(x: float = 0.0, z: float = 2.0, **moved: tuple[float, float, float]) -> np.ndarray:
    """A standing body at (x, z) on the floor; ``moved`` joints at absolute positions."""
    p = np.zeros((N_JOINTS, 3))
    for name, xyz in STANDING.items():
        p[JOINT_INDEX[name]] = xyz
    p += (x, 0.0, z)
    for name, xyz in moved.items():
        p[JOINT_INDEX[name]] = xyz
    return p


def frame(
    t: float,
    bodies: dict[int, np.ndarray],
    *,
    hands: dict[int, tuple[int, int]] | None = None,
    new: tuple[int, ...] = (),
    lost: tuple[int, ...] = (),
) -> SceneFrame:
    ids = sorted(bodies)
    n = len(ids)
    pos = np.stack([bodies[i] for i in ids]) if n else np.zeros((0, N_JOINTS, 3))
    h = np.array([(hands or {}).get(i, (0, 0)) for i in ids], dtype=np.int8).reshape(n, 2)
    return SceneFrame(
        t=t,
        user_ids=np.array(ids, dtype=np.int64),
        positions=pos,
        confidence=np.where(np.isnan(pos[..., 0]), 0.0, 1.0),
        hands=h,
        new_users=new,
        lost_users=lost,
    )


class Stage:
    """Feeds frames at 30 Hz to a ``MotionTracker`` and collects a gesture's firings."""

    def __init__(self, hz: float = 30.0) -> None:
        from kuatro.piece.gestures import MotionTracker

        self.tracker = MotionTracker()
        self.t = 0.0
        self.dt = 1.0 / hz
        self.seen: set[int] = set()

    def motions(self, frames: Iterator[dict[int, np.ndarray]] | list[dict[int, np.ndarray]], **kw: object) -> Iterator:
        for item in frames:
            bodies, hands = item if isinstance(item, tuple) else (item, None)
            if hands is not None:
                kw = {**kw, "hands": hands}
            new = tuple(sorted(set(bodies) - self.seen))
            lost = tuple(sorted(self.seen - set(bodies)))
            self.seen = set(bodies)
            yield self.tracker.update(frame(self.t, bodies, new=new, lost=lost, **kw))  # type: ignore[arg-type]
            self.t += self.dt

    def run(self, gesture, frames, **kw: object) -> list:  # type: ignore[no-untyped-def]
        fired = []
        for m in self.motions(frames, **kw):
            fired.extend(gesture.fires(m))
        return fired


@pytest.fixture
def stage() -> Stage:
    return Stage()
