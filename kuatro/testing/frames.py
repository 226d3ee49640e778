"""Scene frames built by hand, for tests of views: standing people anywhere on stage."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kuatro.scene import SceneFrame
from kuatro.skeleton import JOINT_INDEX, N_JOINTS, HandState

# A standing adult, metres, feet at y = 0, facing the audience: towards −z of the stage frame
# (docs/coordinates.md), so the right hand is at +x, the toes and thumbs point to −z.
_STANDING = {
    "SpineBase": (0, 1.0, 0),
    "SpineMid": (0, 1.25, 0),
    "Neck": (0, 1.55, 0),
    "Head": (0, 1.7, 0),
    "ShoulderLeft": (-0.18, 1.45, 0),
    "ElbowLeft": (-0.2, 1.18, 0),
    "WristLeft": (-0.22, 0.93, 0),
    "HandLeft": (-0.22, 0.86, 0),
    "ShoulderRight": (0.18, 1.45, 0),
    "ElbowRight": (0.2, 1.18, 0),
    "WristRight": (0.22, 0.93, 0),
    "HandRight": (0.22, 0.86, 0),
    "HipLeft": (-0.09, 0.95, 0),
    "KneeLeft": (-0.1, 0.5, 0),
    "AnkleLeft": (-0.1, 0.08, 0),
    "FootLeft": (-0.1, 0.02, -0.1),
    "HipRight": (0.09, 0.95, 0),
    "KneeRight": (0.1, 0.5, 0),
    "AnkleRight": (0.1, 0.08, 0),
    "FootRight": (0.1, 0.02, -0.1),
    "SpineShoulder": (0, 1.47, 0),
    "HandTipLeft": (-0.22, 0.78, 0),
    "ThumbLeft": (-0.2, 0.85, -0.03),
    "HandTipRight": (0.22, 0.78, 0),
    "ThumbRight": (0.2, 0.85, -0.03),
}
STANDING = np.zeros((N_JOINTS, 3))
for _name, _p in _STANDING.items():
    STANDING[JOINT_INDEX[_name]] = _p
STANDING.setflags(write=False)


def standing_at(x: float, z: float) -> np.ndarray:
    """The standing skeleton ``(25, 3)`` with its feet at ``(x, 0, z)``, facing −z."""
    return STANDING + np.array([x, 0.0, z])


class FrameBuilder:
    """Builds ``SceneFrame``s the way the server sends them: ids appear once in ``new_users``
    and leave once in ``lost_users``.

    ``frame(t, {0: (x, z), 3: (x, z)})`` puts person 0 and person 3 there; a person missing
    from the next call is lost in that frame. ``noise_m`` adds seeded jitter.
    """

    def __init__(self, *, noise_m: float = 0.0, seed: int = 0) -> None:
        self.noise_m = noise_m
        self.rng = np.random.default_rng(seed)
        self._present: set[int] = set()

    def frame(
        self, t: float, people: dict[int, tuple[float, float]] | None = None, *, hands: Sequence[int] | None = None
    ) -> SceneFrame:
        people = people or {}
        ids = np.array(sorted(people), dtype=np.int64)
        positions = np.array([standing_at(*people[i]) for i in ids]).reshape(len(ids), N_JOINTS, 3)
        if self.noise_m:
            positions = positions + self.rng.normal(0.0, self.noise_m, positions.shape)
        state = hands if hands is not None else (HandState.OPEN, HandState.CLOSED)
        new = tuple(int(i) for i in ids if i not in self._present)
        lost = tuple(sorted(self._present - set(people)))
        self._present = set(people)
        centres = tuple(tuple(float(v) for v in positions[list(ids).index(i), JOINT_INDEX["SpineBase"]]) for i in new)
        return SceneFrame(
            t=t,
            user_ids=ids,
            positions=positions,
            confidence=np.ones((len(ids), N_JOINTS)),
            hands=np.tile(np.array(state, dtype=np.int8), (len(ids), 1)),
            new_users=new,
            lost_users=lost,
            new_user_centres=centres,
        )

    def scene(self, seconds: float = 2.0, *, fps: float = 30.0, people: int = 2) -> list[SceneFrame]:
        """A little scene: ``people`` walk across the stage, the last leaves half-way."""
        frames = []
        n = int(seconds * fps)
        for k in range(n):
            t = k / fps
            here = {i: (-1.5 + 3.0 * k / n, -1.0 + i) for i in range(people) if i < people - 1 or k < n // 2}
            frames.append(self.frame(t, here))
        return frames
