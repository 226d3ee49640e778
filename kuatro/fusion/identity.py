"""One identity per person, whatever sensors see them.

Every sensor's body (a *track*: one client's user id) is assigned to a person by position in the
common frame, one sensor at a time, with an optimal assignment (Hungarian, not greedy) that
prefers the assignment a track already has. A person outlives a short loss of tracking (the grace
period), and ids are never reused within a run.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field

import numpy as np

from kuatro.fusion.kernel import SteadyLayout, StepKernel
from kuatro.fusion.tracks import TrackKey

MATCH_M = 0.6  # a body farther than this from every person is someone new
STICKY_M = 0.3  # an existing assignment wins unless another person is this much closer
# Two persons whose centres are this close, seen by different sensors only (no sensor sees both),
# are one body: joined (issue 18, the frozen-client split). Looked at every JOIN_EVERY_S.
JOIN_M = 0.15
JOIN_EVERY_S = 0.1


@dataclass
class Person:
    id: int
    centre: np.ndarray  # (3,) last known centre, common frame
    last_seen: float
    tracks: set[TrackKey] = field(default_factory=set)


@dataclass
class _Layout:
    """What the steady-state test needs of the tracks and the assignment (``_layout``)."""

    pids: list[int]
    cols: np.ndarray  # (tracks,) each track's person column
    sens: np.ndarray  # (tracks,) each track's sensor row
    source: np.ndarray  # (sensors + 1, persons) the track whose centre a person has, -1: its own
    followed: list[tuple[int, int]]  # (person, track) of the centres the update ends with


class IdentityTracker:
    """Assigns tracks to persons; reports persons that appear and that are lost."""

    def __init__(
        self,
        grace_s: float = 1.0,
        *,
        match_m: float = MATCH_M,
        sticky_m: float = STICKY_M,
        first_id: int = 0,
        reserve: Callable[[int], int] | None = None,
        compiled: bool = True,
        kernel: StepKernel | None = None,
    ) -> None:
        """:param first_id: the first person's id. :param reserve: called with the next id when
        it reaches the reserved limit; returns the new limit (``kuatro.server.trust.IdBlocks``), so
        that a restarted server never repeats ids. :param kernel: the steady-state tests'
        (``kuatro.fusion.kernel``; the core passes its own); by default the compiled one when
        Numba is installed and ``compiled``, else numpy."""
        # scipy.optimize takes a third of a second to import: pay it when a server starts, not
        # on every `kuatro` command.
        from scipy.optimize import linear_sum_assignment

        self._assign = linear_sum_assignment
        self.grace_s = grace_s
        self.match_m = match_m
        self.sticky_m = sticky_m
        self.persons: dict[int, Person] = {}
        self.assignment: dict[TrackKey, int] = {}
        self._next_id = first_id
        self._reserve = reserve
        self._limit = first_id if reserve is not None else None
        self.version = 0  # counts changes of the assignment or the persons
        self._cached: tuple[Hashable, int, _Layout | None] | None = None
        if kernel is None:
            from kuatro.fusion.compiled import make_kernel  # Numba loads with the first tracker

            kernel = make_kernel(compiled)
        self.kernel = kernel
        self._join_at = -np.inf

    def update(
        self, now: float, keys: Sequence[TrackKey], centres: np.ndarray, token: Hashable = None, steady: int = -1
    ) -> tuple[list[int], list[int]]:
        """Assign the tracks seen now (``keys`` with their ``(m, 3)`` centres, NaN-free).

        :param token: the caller's name for ``keys``: equal (non-None) tokens promise equal keys,
            which spares comparing them in the steady state.
        :param steady: the steady-state test already made of ``steady_layout(token)`` (1 or 0,
            in the step's ``StepKernel.begin``); -1: make it here.
        :returns: ``(new_person_ids, lost_person_ids)`` since the last update.
        """
        if len(self.assignment) > len(keys):
            # Tracks that ended leave first, as the full update has them leave; then the rest
            # may still be steady (issue 10: a sensor losing sight of one body is common).
            version = self.version
            self._forget_ended(set(keys))
            if self.version != version:
                steady = -1  # it was made against the assignment before
        if self._unchanged(now, keys, centres, token, steady):
            return [], self._join(now, []) + self._drop_lost(now)
        new: list[int] = []
        by_sensor: dict[Hashable, list[int]] = {}
        for i, key in enumerate(keys):
            by_sensor.setdefault(key[0], []).append(i)
        self._forget_ended(set(keys))
        persons, assignment = self.persons, self.assignment
        sensors = sorted(by_sensor)
        order_list = [i for client in sensors for i in by_sensor[client]]
        order = np.array(order_list, dtype=np.intp)  # the tracks sensor by sensor
        starts = np.zeros(len(sensors) + 1, dtype=np.intp)  # each sensor's first in ``order``
        starts[1:] = np.cumsum([len(by_sensor[client]) for client in sensors])
        s = 0
        while s < len(sensors):
            # The sensors whose tracks all keep their person by the steady test's margin need no
            # assignment (it would come out as it is): only a sensor with a new track, or a
            # track that moved, pays for one (issue 10: a new track made every sensor's).
            # ``_sensors_steady`` moves those persons' centres in ``pc`` to their tracks', as
            # the assignment would, up to the first sensor that needs one; the persons follow
            # before that assignment reads them.
            pids = list(persons)
            column = {pid: c for c, pid in enumerate(pids)}
            pc = np.array([persons[p].centre for p in pids], dtype=np.float64).reshape(len(pids), 3)
            own = np.array([column.get(assignment.get(keys[i], -1), -1) for i in order_list], dtype=np.intp)
            follow = np.full(len(pids), -1, dtype=np.intp)
            s_next = self._sensors_steady(centres, order, starts, s, own, pc, follow)
            for c in np.flatnonzero(follow >= 0).tolist():
                person = persons[pids[c]]
                person.last_seen = now
                person.centre = centres[follow[c]]  # refined to the fused centre by the caller
            if s_next == len(sensors):
                break
            s = s_next + 1
            client = sensors[s_next]
            rows = by_sensor[client]
            matched: dict[int, int] = {}
            if pids:
                cost = np.linalg.norm(centres[rows][:, None, :] - pc[None, :, :], axis=2)
                for r, i in enumerate(rows):
                    current = self.assignment.get(keys[i])
                    if current is not None:
                        cost[r, pids.index(current)] -= self.sticky_m
                # The gate keeps implausible matches out of the assignment itself.
                gated = np.where(cost <= self.match_m, cost, 1e6)
                rr, cc = self._assign(gated)
                for r, c in zip(rr, cc):
                    if gated[r, c] < 1e6:
                        matched[rows[r]] = pids[c]
            for i in rows:
                key = keys[i]
                pid = matched.get(i)
                if pid is None:
                    pid = self._new_person(now, centres[i])
                    new.append(pid)
                old = self.assignment.get(key)
                if old is not None and old != pid and old in self.persons:
                    self.persons[old].tracks.discard(key)
                self.assignment[key] = pid
                person = self.persons[pid]
                person.tracks.add(key)
                person.last_seen = now
                person.centre = centres[i]  # refined to the fused centre by the caller
        self.version += 1
        return new, self._join(now, new) + self._drop_lost(now)

    def _join(self, now: float, new: list[int]) -> list[int]:
        """Join persons that are one body: centres within ``JOIN_M``, and no sensor seeing both
        (two dancers in a hug are each seen by the same sensors). A sensor that catches up
        after a freeze (old frames, replayed) starts a second person away from the first and
        follows it back onto the body, where its assignment sticks: 1 cm apart for good. The
        younger person's tracks go to the older (the id the views have known longer); it is
        returned as lost (unless it is in ``new``, never announced, which loses it)."""
        if len(self.persons) < 2 or now - self._join_at < JOIN_EVERY_S:
            return []
        self._join_at = now
        persons = [p for p in self.persons.values() if p.tracks]
        if len(persons) < 2:
            return []
        c = np.array([p.centre for p in persons])
        d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=2)
        close = np.argwhere(np.triu(d < JOIN_M, 1))
        lost: list[int] = []
        for i, j in close.tolist():
            a, b = sorted((persons[i], persons[j]), key=lambda p: p.id)
            if a.id not in self.persons or b.id not in self.persons:
                continue  # joined already in this pass
            if {k[0] for k in a.tracks} & {k[0] for k in b.tracks}:
                continue  # a sensor sees both: two bodies
            for key in b.tracks:
                self.assignment[key] = a.id
            a.tracks |= b.tracks
            a.last_seen = max(a.last_seen, b.last_seen)
            del self.persons[b.id]
            if b.id in new:
                new.remove(b.id)
            else:
                lost.append(b.id)
            self.version += 1
        return lost

    def _sensors_steady(
        self,
        centres: np.ndarray,
        order: np.ndarray,
        starts: np.ndarray,
        s: int,
        own: np.ndarray,
        pc: np.ndarray,
        follow: np.ndarray,
    ) -> int:
        """The sensors from ``s`` on whose part of the update holds as it is (``StepKernel.sensors_steady``)."""
        return self.kernel.sensors_steady(centres, order, starts, s, own, pc, follow, self.sticky_m, self.match_m)

    def _forget_ended(self, live: set[TrackKey]) -> None:
        """Unassign every track not in ``live``."""
        ended = [track for track in self.assignment if track not in live]
        if not ended:
            return
        for person in self.persons.values():
            person.tracks &= live
        for track in ended:
            del self.assignment[track]
        self.version += 1

    def steady_layout(self, token: Hashable) -> SteadyLayout | None:
        """What the steady-state test of the tracks named ``token`` needs, when their layout is
        known; else None."""
        cached = self._cached
        if cached is None or cached[2] is None or cached[1] != self.version or cached[0] != ("token", token):
            return None
        return self._steady_layout(cached[2])

    def _steady_layout(self, layout: _Layout) -> SteadyLayout:
        start = np.array([self.persons[p].centre for p in layout.pids])
        return SteadyLayout(start, layout.source, layout.sens, layout.cols)

    def _unchanged(
        self, now: float, keys: Sequence[TrackKey], centres: np.ndarray, token: Hashable = None, steady: int = -1
    ) -> bool:
        """When the same tracks are seen again and each one's assignment is still the best one
        by a margin, the assignment would come out as it is: apply its effects (centres, last
        seen) without it, and return True (issue 10: eight assignments per step cost more than
        the fusion). The centres are followed sensor by sensor as the full update does."""
        layout = self._layout(keys, token)
        if layout is None:
            return False
        persons = self.persons
        if steady < 0:
            steady = self.kernel.steady(centres, self._steady_layout(layout), self.sticky_m, self.match_m)
        if not steady:
            return False
        for pid, i in layout.followed:
            person = persons[pid]
            person.last_seen = now
            person.centre = centres[i]  # refined to the fused centre by the caller
        return True

    def _layout(self, keys: Sequence[TrackKey], token: Hashable = None) -> _Layout | None:
        """For tracks that all have an assignment: the persons, each track's person column and
        sensor row, and for each sensor row and person the track whose centre the full update
        would be using (-1: the person's own). Kept while the tracks and the assignment stay."""
        name = tuple(keys) if token is None else ("token", token)
        if self._cached is not None and self._cached[1] == self.version and self._cached[0] == name:
            return self._cached[2]
        layout = None
        assignment = self.assignment
        if keys and len(keys) == len(assignment) and all(k in assignment for k in keys):
            pids = list(self.persons)
            column = {pid: c for c, pid in enumerate(pids)}
            cols = np.array([column[assignment[k]] for k in keys], dtype=np.intp)
            sensors = sorted({k[0] for k in keys})
            sensor_of = {s: i for i, s in enumerate(sensors)}
            sens = np.array([sensor_of[k[0]] for k in keys], dtype=np.intp)
            source = self.kernel.layout_source(sens, cols, len(sensors), len(pids))
            if source is not None:
                followed = [(pid, int(i)) for pid, i in zip(pids, source[-1].tolist()) if i >= 0]
                layout = _Layout(pids, cols, sens, source, followed)
        self._cached = (name, self.version, layout)
        return layout

    def _drop_lost(self, now: float) -> list[int]:
        lost = [p.id for p in self.persons.values() if now - p.last_seen > self.grace_s]
        for pid in lost:
            for track in self.persons[pid].tracks:
                self.assignment.pop(track, None)
            del self.persons[pid]
        if lost:
            self.version += 1
        return lost

    def set_centre(self, person_id: int, centre: np.ndarray) -> None:
        if person_id in self.persons and np.isfinite(centre).all():
            self.persons[person_id].centre = centre

    def set_centres(self, person_ids: np.ndarray, centres: np.ndarray) -> None:
        """``set_centre`` for ``(n,)`` ids and their ``(n, 3)`` centres."""
        persons = self.persons
        for pid, centre, good in zip(person_ids.tolist(), centres, np.isfinite(centres).all(axis=1).tolist()):
            person = persons.get(pid)
            if good and person is not None:
                person.centre = centre

    def _new_person(self, now: float, centre: np.ndarray) -> int:
        pid = self._next_id
        if self._reserve is not None and self._limit is not None and pid >= self._limit:
            self._limit = self._reserve(pid)
        self._next_id += 1
        self.persons[pid] = Person(pid, centre.copy(), now)
        return pid
