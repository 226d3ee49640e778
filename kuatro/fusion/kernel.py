"""The seam of the fusion step: what ``FusionCore.step`` asks of a step kernel, and its numpy form.

A step kernel does the step's arithmetic on the track table (``kuatro.fusion.tracks``): it notes
which tracks have a new frame and which are fresh, takes the fresh ones into the output frame
(their views and body centres), makes the identity's steady-state test, and fuses each person's
views (mirror check, fusion, hand votes, fused centres). It also does the intake's arithmetic,
which the same argument makes worth compiling (issue 19: a synchronised burst's 48 skeletons cost
some 25 numpy calls between the datagrams and the table): a burst's joint blocks decoded and
checked at once (``decode_joints``) and a batch's frames written into their rows (``write_frames``).
Two kernels implement it:
``NumpyKernel`` here, the reference, and ``kuatro.fusion.compiled.CompiledKernel`` (Numba),
which must give the same results (``tests/fusion/test_compiled.py``) and is the one a core uses
when Numba is installed. Everything the compiled kernel computes exists here once, in numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from kuatro.fusion import instant
from kuatro.fusion.fuse import OUTLIER_M, fuse_many, mirror_flips, swap_hands, swap_sides, vote_hands_many
from kuatro.fusion.tracks import TrackTable
from kuatro.skeleton import body_centres
from kuatro.wire.protocol import decode_joint_blocks

#: A track's state after a step noted its arrivals (``StepStart.state``).
STALE, FRESH, EXPIRED = 0, 1, 2


@dataclass(slots=True)
class SteadyLayout:
    """What the identity's steady-state test needs of the assignment (``IdentityTracker.steady_layout``)."""

    start: np.ndarray  # (persons, 3) each person's centre before the step
    source: np.ndarray  # (sensors + 1, persons) the track whose centre a person has for each sensor, -1: its own
    sens: np.ndarray  # (tracks,) each track's sensor row
    cols: np.ndarray  # (tracks,) each track's person column


@dataclass(slots=True)
class People:
    """Each person's views as rows of the fresh tracks, to fuse."""

    weight: np.ndarray  # (fresh + 1,) each fresh track's fusion weight, then the padding row's
    gather: np.ndarray  # (people, slots) fresh-track index of each view; ``len(fresh)`` (padding) in empty slots
    views: np.ndarray  # (people,) views per person, in the first slots
    previous: np.ndarray  # (people, 25, 3) each person's last fused skeleton (NaN for someone new)


@dataclass(slots=True)
class Views:
    """The fresh tracks in the output frame, and one padding row last (NaN, confidence 0, unknown hands)."""

    positions: np.ndarray  # (fresh + 1, 25, 3)
    confidence: np.ndarray  # (fresh + 1, 25)
    hands: np.ndarray  # (fresh + 1, 2) int8


@dataclass(slots=True)
class Fused:
    """Each person fused."""

    positions: np.ndarray  # (people, 25, 3), NaN where no view reports
    confidence: np.ndarray  # (people, 25)
    hands: np.ndarray  # (people, 2) int8, the views' vote
    centres: np.ndarray  # (people, 3) body centres of the fused skeletons


@dataclass(slots=True)
class StepInput:
    """What a step's start needs besides the track table."""

    now: float
    stale_s: float  # a track whose newest frame arrived longer ago than this does not see its body
    expire_s: float  # ... and one that got nothing for this long is removed
    sticky_m: float  # the identity's margins (``IdentityTracker``)
    match_m: float
    last_state: np.ndarray | None = None  # the last step's states, when the table's rows are the same
    layout: SteadyLayout | None = None  # the assignment the steady-state test checks (None: no test)
    people: People | None = None  # the last step's people, fused in the same pass when the step is steady
    gather_views: bool = False  # the step's ``Views`` are wanted (the drift monitor reads them)
    instant: tuple[float, ...] | None = None  # ``InstantSettings.numbers()``: bring the rows to ``now`` first


@dataclass(slots=True)
class StepStart:
    """A step's start: which tracks are fresh, where their bodies are, whether the assignment holds."""

    state: np.ndarray  # (rows,) int8 per row: STALE, FRESH or EXPIRED
    centres: np.ndarray  # (fresh, 3) body centres of the fresh tracks in the output frame
    steady: int  # the steady-state test: 1 holds, 0 does not, -1 not made
    views: Views | None  # the fresh tracks in the output frame, when ``gather_views`` (or the kernel had them)
    fused: Fused | None  # ``StepInput.people`` fused, when given and the step is steady


@dataclass(slots=True)
class FrameWrites:
    """A batch's writes into the track table (``StepKernel.write_frames``)."""

    rows: np.ndarray  # (n,) intp: the distinct rows the frames go into
    index: np.ndarray  # (n,) intp: each one's skeleton in the batch; empty: ``first`` on, one a row
    first: int
    positions: np.ndarray  # (batch, 25, 3) the batch's skeletons
    confidence: np.ndarray  # (batch, 25)
    times: np.ndarray  # (2, n) each frame's capture time on the server clock, and its timetag (NaN: none)
    hands: np.ndarray  # (3, h) intp: hand states in order, each one's row, hand and state


class StepKernel(Protocol):
    """The step's arithmetic (see the module docstring). Implementations give the same results."""

    compiled: bool

    def bring_forward(self, table: TrackTable, rows: np.ndarray, now: float, numbers: tuple[float, ...]) -> None:
        """One instant (``kuatro.fusion.instant.bring_forward``): the filters of ``rows`` with
        a new frame updated, each row's view at ``now`` in ``table.instant``."""
        ...

    def begin(self, table: TrackTable, rows: np.ndarray, step: StepInput) -> StepStart:
        """With ``step.instant``, first ``bring_forward`` of the rows to ``step.now``. Note the
        arrivals of the table's ``rows`` (``seen_t``/``arrived`` updated in place:
        a capture time that changed since the last step arrived by ``step.now``) and sort them:
        EXPIRED where nothing arrived for ``expire_s``, FRESH where a frame arrived within
        ``stale_s`` and it reports a joint. Then the fresh rows' centres; when the fresh rows are
        the ones ``last_state`` had fresh and a layout is given, the steady-state test of them;
        when it holds and ``people`` is given, their fusion (a steady step in one pass)."""
        ...

    def fuse(self, table: TrackTable, fresh: np.ndarray, people: People, views: Views | None) -> Fused:
        """The table's ``fresh`` rows fused per person (``views``: those rows as ``begin`` gave
        them, if it did): ``fuse_many(unswap_many(...))`` (each mirrored joint's confidence and
        one-instant weight swapped with its position), ``vote_hands_many`` (a mirrored view's
        hands swapped with its arms) and the fused ``body_centres``."""
        ...

    def steady(self, centres: np.ndarray, layout: SteadyLayout, sticky_m: float, match_m: float) -> bool:
        """The identity's steady-state test: every track's own person, ahead by ``sticky_m``, is
        within ``match_m`` and nearer than any other (each person's centre as the sensors before
        the track's left it: track ``source[sensor, person]``'s, or ``start`` where -1)."""
        ...

    def sensors_steady(
        self,
        centres: np.ndarray,
        order: np.ndarray,
        starts: np.ndarray,
        s0: int,
        own: np.ndarray,
        pc: np.ndarray,
        follow: np.ndarray,
        sticky_m: float,
        match_m: float,
    ) -> int:
        """The sensors from ``s0`` on whose part of a full assignment holds as it is (tracks
        ``order[starts[s]:starts[s + 1]]`` on the persons ``own`` at the same places, -1: none;
        each track's own person ahead by ``sticky_m``, within ``match_m`` and strictly nearer
        than any other of ``pc``, no two on one person), up to the first that does not
        (returned; ``len(starts) - 1``: none). Those persons' rows of ``pc`` take their
        tracks' centres; ``follow[person]`` the last track that kept it."""
        ...

    def layout_source(self, sens: np.ndarray, cols: np.ndarray, n_sensors: int, n_persons: int) -> np.ndarray | None:
        """For tracks on sensor rows ``sens`` and person columns ``cols``: ``(sensors + 1,
        persons)`` the track whose centre a full assignment meets for each sensor (row 0: before
        any) and person (-1: the person's own), or None when two tracks of one sensor are on one
        person."""
        ...

    def decode_joints(self, raw: bytes, n: int) -> tuple[np.ndarray, bool]:
        """The intake's: ``n`` joint blocks joined in ``raw`` as ``wire.protocol.decode_joint_blocks``
        gives them (their numbers, and whether every one is good)."""
        ...

    def write_frames(self, table: TrackTable, writes: FrameWrites, jump_s: float) -> bool:
        """The intake's writes (``FusionCore.receive_skeletons``): first ``writes.hands`` (a later
        state of a row's hand winning); then each frame into its row, with its capture time and
        timetag as the row's ``t`` and ``stamp`` — unless a timetag is not within ``[0, jump_s]``
        after its row's (NaN: never), when no frame is written and it returns False (the caller
        then looks at each: ``FusionCore._late``)."""
        ...


def all_finite(values: np.ndarray) -> bool:
    """Whether every value of a small array (a step's body centres) is finite: the sum of its
    values as Python floats, which NaN and inf reach (about half the time of
    ``math.isfinite(values.sum())``, which goes through numpy's Python-level wrapper, and no
    floating-point warning). A sum that overflows says False: the caller's per-value path then
    decides, as it does for a NaN."""
    return math.isfinite(sum(values.ravel().tolist()))


def same_fresh(state: np.ndarray, last_state: np.ndarray | None) -> bool:
    """Whether the rows fresh in ``state`` are those ``last_state`` had fresh (then the last
    step's assignment may stand)."""
    return (
        last_state is not None
        and len(last_state) == len(state)
        and bool(((state == FRESH) == (last_state == FRESH)).all())
    )


class NumpyKernel:
    """The step in numpy: the reference, and what runs without Numba."""

    compiled = False

    @staticmethod
    def bring_forward(table: TrackTable, rows: np.ndarray, now: float, numbers: tuple[float, ...]) -> None:
        instant.bring_forward(table, rows, now, numbers)  # type: ignore[arg-type]

    decode_joints = staticmethod(decode_joint_blocks)

    @staticmethod
    def write_frames(table: TrackTable, writes: FrameWrites, jump_s: float) -> bool:
        rows, hands = writes.rows, writes.hands
        if hands.shape[1]:
            if len(set(zip(hands[0].tolist(), hands[1].tolist()))) == hands.shape[1]:  # (each row's hand once)
                table.hands[hands[0], hands[1]] = hands[2]
            else:  # (a row's hand twice: the later state stays)
                for r, hand, state in hands.T.tolist():
                    table.hands[r, hand] = state
        if not len(rows):
            return True
        t, stamps = writes.times
        if jump_s < math.inf:
            ahead = stamps - table.stamp[rows]
            if not (ahead.min() >= 0 and ahead.max() <= jump_s):  # (NaN fails both)
                return False
        first, index = writes.first, writes.index
        at = slice(first, first + len(rows)) if not len(index) else index
        table.positions[rows] = writes.positions[at]
        table.confidence[rows] = writes.confidence[at]
        table.t[rows] = t
        table.stamp[rows] = stamps
        return True

    def begin(self, table: TrackTable, rows: np.ndarray, step: StepInput) -> StepStart:
        if step.instant is not None:
            self.bring_forward(table, rows, step.now, step.instant)
        state = self.note_rows(table, rows, step.now, step.stale_s, step.expire_s)
        fresh = np.ascontiguousarray(rows[state == FRESH])
        views, centres = self.gather(table, fresh)
        steady, fused = -1, None
        layout = step.layout
        if layout is not None and same_fresh(state, step.last_state) and len(layout.sens) == len(fresh) > 0:
            steady = int(self.steady(centres, layout, step.sticky_m, step.match_m))
            people = step.people
            if steady == 1 and people is not None and len(people.weight) == len(fresh) + 1:
                fused = self.fuse(table, fresh, people, views)
        return StepStart(state, centres, steady, views, fused)

    @staticmethod
    def note_rows(table: TrackTable, rows: np.ndarray, now: float, stale_s: float, expire_s: float) -> np.ndarray:
        """``begin``'s states of ``rows`` (``seen_t`` and ``arrived`` updated in place)."""
        t, seen_t, arrived = table.t, table.seen_t, table.arrived
        changed = rows[~(t[rows] == seen_t[rows])]  # NaN: a new row
        seen_t[changed] = t[changed]
        arrived[changed] = now
        age = now - arrived[rows]
        fresh = (age <= stale_s) & (table.confidence[rows] > 0).any(axis=1)
        return np.where(age > expire_s, EXPIRED, fresh.astype(np.int8)).astype(np.int8)

    @staticmethod
    def gather(table: TrackTable, fresh: np.ndarray) -> tuple[Views, np.ndarray]:
        """The table's ``fresh`` rows in the output frame (each row's ``(4, 4)`` matrix applied),
        with the padding row, and their ``(n, 3)`` body centres."""
        n = len(fresh)
        m = table.matrix[fresh]
        pos = np.full((n + 1, table.positions.shape[1], 3), np.nan)
        pos[:n] = table.view_positions[fresh] @ m[:, :3, :3].transpose(0, 2, 1) + m[:, None, :3, 3]
        conf = np.zeros((n + 1, table.confidence.shape[1]))
        conf[:n] = table.confidence[fresh]
        hands = np.zeros((n + 1, 2), dtype=np.int8)
        hands[:n] = table.hands[fresh]
        return Views(pos, conf, hands), body_centres(pos[:n], conf[:n])

    def fuse(
        self, table: TrackTable, fresh: np.ndarray, people: People, views: Views | None, *, outlier_m: float = OUTLIER_M
    ) -> Fused:
        if views is None:
            views = self.gather(table, fresh)[0]
        gather = people.gather
        seen_pos, seen_conf, seen_weight = views.positions[gather], views.confidence[gather], people.weight[gather]
        previous = people.previous
        joint_weight = np.ones((len(fresh) + 1, table.instant_w.shape[1]))  # the padding row's: 1
        joint_weight[:-1] = table.instant_w[fresh]
        seen_jw = joint_weight[gather]
        # A mirrored view's limbs put back: with each joint's position go what the view says of
        # it, its confidence and its one-instant weight (the filter that followed that position),
        # and with its arms, its hands' states.
        seen_hands = views.hands[gather]
        flip = mirror_flips(seen_pos, people.views, previous)
        if flip is not None:
            seen_pos, seen_conf, seen_jw = (swap_sides(a, flip) for a in (seen_pos, seen_conf, seen_jw))
            seen_hands = swap_hands(seen_hands, flip)
        pos, conf = fuse_many(
            seen_pos, seen_conf, seen_weight, previous=previous, outlier_m=outlier_m, joint_weight=seen_jw
        )
        hands = vote_hands_many(seen_hands, gather < len(views.positions) - 1)
        return Fused(pos, conf, hands, body_centres(pos, conf))

    @staticmethod
    def steady(centres: np.ndarray, layout: SteadyLayout, sticky_m: float, match_m: float) -> bool:
        source, cols = layout.source, layout.cols
        ahead = np.where((source >= 0)[..., None], centres[np.maximum(source, 0)], layout.start[None])
        gap = centres[:, None, :] - ahead[layout.sens]
        cost = np.sqrt(np.einsum("tpd,tpd->tp", gap, gap))  # (tracks, persons)
        rows = np.arange(len(centres))
        current = cost[rows, cols] - sticky_m
        cost[rows, cols] = np.inf
        return bool(((current <= match_m) & (current < cost.min(axis=1, initial=np.inf))).all())

    def sensors_steady(
        self,
        centres: np.ndarray,
        order: np.ndarray,
        starts: np.ndarray,
        s0: int,
        own: np.ndarray,
        pc: np.ndarray,
        follow: np.ndarray,
        sticky_m: float,
        match_m: float,
    ) -> int:
        for sensor in range(s0, len(starts) - 1):
            rows, cols = order[starts[sensor] : starts[sensor + 1]], own[starts[sensor] : starts[sensor + 1]]
            if cols.min(initial=0) < 0 or not self.sensor_steady(centres, rows, pc, cols, sticky_m, match_m):
                return sensor
            follow[cols] = rows
        return len(starts) - 1

    @staticmethod
    def sensor_steady(
        centres: np.ndarray, rows: np.ndarray, pc: np.ndarray, own: np.ndarray, sticky_m: float, match_m: float
    ) -> bool:
        """Whether one sensor's assignment (its tracks ``rows`` of ``centres`` on the persons
        ``own`` columns of ``pc``) is the one the optimal assignment would give: each track's own
        person, ahead by ``sticky_m``, within ``match_m`` and strictly nearer than any other, no
        two tracks on one person (then the sum of the rows' minima is reached only so). When it
        holds, those persons' rows of ``pc`` take their tracks' centres."""
        if len(np.unique(own)) != len(own):
            return False
        gap = centres[rows][:, None, :] - pc[None, :, :]
        cost = np.sqrt(np.einsum("tpd,tpd->tp", gap, gap))
        at = np.arange(len(rows))
        current = cost[at, own] - sticky_m
        cost[at, own] = np.inf
        if not ((current <= match_m) & (current < cost.min(axis=1, initial=np.inf))).all():
            return False
        pc[own] = centres[rows]
        return True

    @staticmethod
    def layout_source(sens: np.ndarray, cols: np.ndarray, n_sensors: int, n_persons: int) -> np.ndarray | None:
        # The full update matches one sensor after the other, each against the centres the
        # sensors before it left: person c's centre for sensor s is that of its track from
        # the last sensor before s that sees it, or its centre now.
        track_of = np.full((n_sensors + 1, n_persons), -1, dtype=np.intp)
        track_of[sens + 1, cols] = np.arange(len(sens))
        # two tracks of one sensor on one person: let the assignment sort it out
        if (np.bincount(sens * n_persons + cols, minlength=n_sensors * n_persons) > 1).any():
            return None
        last = np.maximum.accumulate(np.where(track_of >= 0, np.arange(n_sensors + 1)[:, None], 0), axis=0)
        return np.ascontiguousarray(track_of[last, np.arange(n_persons)])


__all__ = [
    "EXPIRED",
    "FRESH",
    "STALE",
    "Fused",
    "NumpyKernel",
    "People",
    "SteadyLayout",
    "StepInput",
    "StepKernel",
    "StepStart",
    "Views",
    "same_fresh",
]
