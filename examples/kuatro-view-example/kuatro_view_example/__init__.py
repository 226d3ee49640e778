"""Kuatro view ``trace``: the people on stage and the notes of a piece, as JSON Lines.

One line per sampled frame ``{"t", "kind": "people", "people": [{"id", "centre", "hands"}]}``
and one per note ``{"t", "kind": "note", "pitch", "velocity", "duration", "position"}``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

import kuatro

_HANDS = np.array([kuatro.JOINT_INDEX["HandLeft"], kuatro.JOINT_INDEX["HandRight"]])


@dataclass(frozen=True)
class TraceOptions:
    path: str = "kuatro-trace.jsonl"
    #: write one frame in ``every`` (30 fps / 3 = 10 lines a second)
    every: int = 3

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ValueError(f"every must be 1 or more, got {self.every}")


def _point(p: np.ndarray) -> list[float] | None:
    return None if np.isnan(p).any() else [round(float(v), 4) for v in p]


class TraceView(kuatro.View):
    """Writes people and notes to ``path`` as JSON Lines."""

    name = "trace"
    description = "writes the people on stage and the notes of a piece as JSON Lines"
    Options = TraceOptions
    accepts_sound = True

    _file: IO[str] | None = None

    def open(self) -> None:
        # The host calls open() before anything else, and close() once, also when open failed.
        try:
            self._file = Path(self.options.path).open("w", encoding="utf-8")
        except OSError as e:
            raise kuatro.ConfigError(f"views.trace: cannot write {self.options.path}: {e.strerror}") from e
        self._frames = 0

    def _write(self, obj: dict[str, Any]) -> None:
        assert self._file is not None
        self._file.write(json.dumps(obj) + "\n")

    def _update(self, frame: kuatro.SceneFrame) -> None:
        self._frames += 1
        if (self._frames - 1) % self.options.every:
            return
        # The whole frame at once: trunk centres (n, 3) and hands (n, 2, 3), no loop over joints.
        pos = np.where((frame.confidence > 0)[..., None], frame.positions, np.nan)
        with np.errstate(invalid="ignore"):
            centres = np.nanmean(pos[:, kuatro.TRUNK], axis=1) if len(frame) else np.zeros((0, 3))
        hands = pos[:, _HANDS]
        people = [
            {
                "id": int(uid),
                "centre": _point(centres[i]),
                "hands": {"left": _point(hands[i, 0]), "right": _point(hands[i, 1])},
                "hand_states": [kuatro.HandState(int(s)).label for s in frame.hands[i]],
            }
            for i, uid in enumerate(frame.user_ids)
        ]
        self._write({"t": round(frame.t, 6), "kind": "people", "people": people})

    def _play(self, event: kuatro.SoundEvent) -> None:
        if isinstance(event, kuatro.NoteEvent):
            pos = None if event.position is None or any(math.isnan(v) for v in event.position) else list(event.position)
            self._write(
                {
                    "t": round(event.t, 6),
                    "kind": "note",
                    "pitch": event.pitch,
                    "velocity": event.velocity,
                    "duration": round(event.duration_s, 6),
                    "position": pos,
                }
            )

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


@kuatro.hookimpl
def register_views(register: Any) -> None:
    register(TraceView)
