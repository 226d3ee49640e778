"""One identity per person, whatever sensors see them.

Every sensor's body (a *track*: one client's user id) is assigned to a person by position in the
common frame, one sensor at a time, with an optimal assignment (Hungarian, not greedy) that
prefers the assignment a track already has. A person outlives a short loss of tracking (the grace
period), and an id is never given to another person.

Casting (docs/pieces.md, "Choreography"): in a stage frame, people who appear in the same step
are numbered left to right as the audience sees them (the stage frame's +x is the audience's
left: larger x first); in a sensor's camera space, in the order their tracks arrive. Under
``cast(parts)`` the first ``parts`` ids are kept for the parts of a choreography: a body whose
sensor knows its part k (a simulation: ``BodyFrame.parts``) is ``person(k)``
whenever she enters, and the others' ids follow them.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field

import numpy as np

from kuatro.fusion.kernel import SteadyLayout, StepKernel, all_finite
from kuatro.fusion.tracks import TrackKey
from kuatro.skeleton import BONES

MATCH_M = 0.6  # a body farther than this from every person is someone new
STICKY_M = 0.3  # an existing assignment wins unless another person is this much closer
REENTER_S = 10.0  # a person lost for less than this who comes back has her id again
SETTLE_S = 1.0  # a newcomer who may be someone coming back is watched this long first
# The bone lengths are sampled every step until everyone has SIGNATURE_RIPE samples (and while a
# newcomer is watched), then every SIGNATURE_EVERY steps: the step's cost stays what it was.
SIGNATURE_EVERY = 8
SIGNATURE_RIPE = 30
# A newcomer is the person who left when the lengths of their long bones differ by less than
# this share, as a median over the bones (the same dancer: 1–1.5 % in the simulator, noise
# and outliers on; dancers' sizes differ by several per cent). Hands, feet, the neck and the
# head are left out: their joints are the noisiest and their bones the shortest.
BONE_TOLERANCE = 0.03
_LONG = np.array([0, 1, 4, 5, 6, 10, 11, 12, 16, 17, 18, 20, 21, 22], dtype=np.intp)  # of BONES
_A = np.array([BONES[i][0] for i in _LONG], dtype=np.intp)
_B = np.array([BONES[i][1] for i in _LONG], dtype=np.intp)
N_SIGNATURE = len(_LONG)
# Between two absent people who both fit: this much farther from where she left weighs as much
# as the whole bone tolerance.
WHERE_SCALE_M = 4.0


@dataclass
class Absent:
    """A person lost for the grace period, who may come back within ``reenter_s``."""

    id: int
    signature: np.ndarray  # (N_SIGNATURE,) mean lengths of the long bones, NaN where never seen
    centre: np.ndarray  # (3,) where she was last seen
    last_seen: float


# Two persons whose centres are this close, seen by different sensors only (no sensor sees both),
# are one body: joined (issue 18, the frozen-client split). Looked at every JOIN_EVERY_S: a split
# lasts that much longer, where a look every 0.1 s cost the steady step a fifth of its time.
JOIN_M = 0.15
JOIN_EVERY_S = 0.5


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
        reenter_s: float = 0.0,
    ) -> None:
        """:param first_id: the first person's id. :param reserve: called with the next id when
        it reaches the reserved limit; returns the new limit (``kuatro.server.trust.IdBlocks``), so
        that a restarted server never repeats ids. :param kernel: the steady-state tests'
        (``kuatro.fusion.kernel``; the core passes its own); by default the compiled one when
        Numba is installed and ``compiled``, else numpy. :param reenter_s: a person lost for less
        than this who comes back has her id again (``resolve``); 0 (the default): never —
        the commands give the installation file's ``reenter_s``, ``REENTER_S`` by default."""
        # scipy.optimize takes a third of a second to import: pay it when a server starts, not
        # on every `kuatro` command.
        from scipy.optimize import linear_sum_assignment

        self._assign = linear_sum_assignment
        self.grace_s = grace_s
        self.match_m = match_m
        self.sticky_m = sticky_m
        self.persons: dict[int, Person] = {}
        self.assignment: dict[TrackKey, int] = {}
        #: the part each track's body dances, when its sensor says (the core writes it; ``cast``)
        self.track_parts: dict[TrackKey, int] = {}
        self.parts = 0  # ids kept for the parts of a choreography (``cast``)
        #: the common frame is a stage frame (the calibration has a stage): people who appear
        #: together are numbered left to right as the audience sees them; else in arrival order
        self.left_to_right = False
        #: a person lost for less than this (seconds) who comes back has her id again (0: never)
        self.reenter_s = reenter_s
        self.absent: dict[int, Absent] = {}
        #: newcomers watched before they are said (id → since when): views do not see them yet
        self.provisional: dict[int, float] = {}
        self._sums: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # id → bone length sums, counts
        self._sig_ids: tuple[int, ...] = ()  # the ids of the stacked arrays below
        self._sig_sum = np.zeros((0, N_SIGNATURE))
        self._sig_n = np.zeros((0, N_SIGNATURE))
        self._sig_step = 0
        self._sig_ripe = False
        self._returned: list[int] = []  # parts that came back in this update (``cast``)
        self._part_base = first_id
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
                    pid, said = self._new_person(now, centres[i], key)
                    if said:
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
        joined = self._join(now, new)
        if len(new) > 1 and self.left_to_right:
            new = self._left_to_right(new)
        return new, joined + self._drop_lost(now)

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
        d2 = np.square(c[:, None, :] - c[None, :, :]).sum(axis=2)
        near_i, near_j = np.nonzero(d2 < JOIN_M * JOIN_M)
        lost: list[int] = []
        for i, j in zip(near_i.tolist(), near_j.tolist()):
            if i >= j:
                continue  # each pair once, and not a person with herself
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

    def cast(self, parts: int) -> None:
        """Keep the next ``parts`` ids for the parts of a choreography: a body known to dance
        part k (``track_parts``) becomes ``person(base + k)`` whenever she enters, ``base`` the
        next id now (0 in a performance). Call before anyone is seen."""
        if parts <= 0:
            return
        self._part_base, self.parts = self._next_id, parts
        self._next_id += parts
        if self._reserve is not None and self._limit is not None and self._next_id > self._limit:
            self._limit = self._reserve(self._next_id - 1)

    def _left_to_right(self, new: list[int]) -> list[int]:
        """The ids of persons that appeared in one update, given again left to right as the
        audience sees them (larger x first; the stage frame's +x is the audience's left), so
        that the order of people entering together does not depend on which sensor saw whom
        first. A part's kept id stays as it is."""
        counted = [pid for pid in new if not self._part_base <= pid < self._part_base + self.parts]
        if len(counted) < 2:
            return new
        order = sorted(counted, key=lambda pid: (-float(self.persons[pid].centre[0]), pid))
        renamed = dict(zip(order, sorted(counted)))
        old = {pid: self.persons.pop(pid) for pid in counted}
        for pid, person in old.items():
            person.id = renamed[pid]
            self.persons[person.id] = person
        for track, pid in self.assignment.items():
            if pid in renamed:
                self.assignment[track] = renamed[pid]
        self.version += 1
        return sorted(renamed[pid] if pid in renamed else pid for pid in new)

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
        """Persons unseen for the grace period leave (their ids; a newcomer still watched leaves
        unsaid); each may come back within ``reenter_s``."""
        lost = [p.id for p in self.persons.values() if now - p.last_seen > self.grace_s]
        if not lost:
            return lost
        self._unstack()
        said = []
        for pid in lost:
            person = self.persons[pid]
            for track in person.tracks:
                self.assignment.pop(track, None)
            if self.provisional.pop(pid, None) is not None:
                self._sums.pop(pid, None)
            else:
                said.append(pid)
                if self.reenter_s > 0:
                    self.absent[pid] = Absent(pid, self.signature(pid), person.centre.copy(), person.last_seen)
            del self.persons[pid]
        self.version += 1
        return said

    def set_centre(self, person_id: int, centre: np.ndarray) -> None:
        if person_id in self.persons and np.isfinite(centre).all():
            self.persons[person_id].centre = centre

    def set_centres(self, person_ids: np.ndarray, centres: np.ndarray) -> None:
        """``set_centre`` for ``(n,)`` ids and their ``(n, 3)`` centres."""
        persons = self.persons
        if all_finite(centres):  # (every centre finite, as nearly always: no test per row)
            for pid, centre in zip(person_ids.tolist(), centres):
                person = persons.get(pid)
                if person is not None:
                    person.centre = centre
            return
        for pid, centre, good in zip(person_ids.tolist(), centres, np.isfinite(centres).all(axis=1).tolist()):
            person = persons.get(pid)
            if good and person is not None:
                person.centre = centre

    def _new_person(self, now: float, centre: np.ndarray, key: TrackKey | None = None) -> tuple[int, bool]:
        """A person for a body no one matched, and whether she is said now (``/newUser``): her
        part's kept id when her sensor knows her part (and no one has it now; a part that comes
        back is ``returned``), else the next id — provisional while someone who left may be
        coming back (``resolve``)."""
        part = self.track_parts.get(key, -1) if self.parts and key is not None else -1
        pid = self._part_base + part
        said = True
        if 0 <= part < self.parts and pid not in self.persons:
            if pid in self.absent or pid in self._sums:
                self.absent.pop(pid, None)
                self._returned.append(pid)
                said = False
        else:
            pid = self._next_id
            if self._reserve is not None and self._limit is not None and pid >= self._limit:
                self._limit = self._reserve(pid)
            self._next_id += 1
            if self.absent:
                self.provisional[pid] = now
                said = False
        self.persons[pid] = Person(pid, centre.copy(), now)
        return pid, said

    # ------------------------------------------------------------------ re-entry

    def observe(self, ids: tuple[int, ...], positions: np.ndarray) -> None:
        """Take the bone lengths of the fused ``(people, 25, 3)`` skeletons of ``ids`` into each
        person's signature: every ``SIGNATURE_EVERY`` steps, every step while a newcomer is
        watched; a length far from the mean so far (an outlier, a swapped limb) is left out."""
        if self.reenter_s <= 0 or not ids:
            return
        self._sig_step += 1
        if not self.provisional and self._sig_ripe and ids == self._sig_ids and self._sig_step % SIGNATURE_EVERY:
            return
        if ids != self._sig_ids:
            self._unstack()
            zero = np.zeros(N_SIGNATURE)
            got = [self._sums.get(pid, (zero, zero)) for pid in ids]
            self._sig_sum = np.array([g[0] for g in got])
            self._sig_n = np.array([g[1] for g in got])
            self._sig_ids = ids
        d = positions[:, _A] - positions[:, _B]
        lengths = np.sqrt(np.einsum("pbk,pbk->pb", d, d))
        n = self._sig_n
        mean = self._sig_sum / np.maximum(n, 1)
        # (a NaN length, a joint not seen, compares False: left out)
        ok = (lengths == lengths) & ((n < 5) | (np.abs(lengths - mean) <= 0.15 * mean))
        lengths[~ok] = 0.0
        self._sig_sum += lengths
        n += ok
        # Everyone's trunk measured SIGNATURE_RIPE times: from now on a sample every few steps.
        self._sig_ripe = bool(n[:, 0].min() >= SIGNATURE_RIPE)

    def _unstack(self) -> None:
        """The stacked signatures back into ``_sums`` (by id)."""
        for j, pid in enumerate(self._sig_ids):
            if pid in self.persons:
                self._sums[pid] = (self._sig_sum[j].copy(), self._sig_n[j].copy())
        self._sig_ids = ()

    def signature(self, pid: int) -> np.ndarray:
        """Person ``pid``'s mean lengths of the long bones ``(N_SIGNATURE,)``, NaN where none was seen."""
        if pid in self._sig_ids:
            j = self._sig_ids.index(pid)
            total, n = self._sig_sum[j], self._sig_n[j]
        else:
            zero = np.zeros(N_SIGNATURE)
            total, n = self._sums.get(pid, (zero, zero))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n >= 2, total / n, np.nan)

    def resolve(self, now: float) -> tuple[list[int], list[int], list[tuple[int, int]]]:
        """Newcomers watched for ``SETTLE_S``: each is the absent person whose signature she
        matches (within ``BONE_TOLERANCE``, the nearest to where that one left among several) and
        has her id again, or a new person. Absences older than ``reenter_s`` are forgotten.

        :returns: ``(new ids, returned ids, renames (provisional id, id given back))``."""
        returned, self._returned = self._returned, []
        if self.absent:
            # (within reenter_s of being seen again: a newcomer may still be watched SETTLE_S)
            old = [
                pid for pid, a in self.absent.items() if now - a.last_seen - self.grace_s > self.reenter_s + SETTLE_S
            ]
            for pid in old:
                del self.absent[pid]
                self._sums.pop(pid, None)
        if not self.provisional:
            return [], returned, []
        since_of = self.provisional
        ready = [pid for pid, since in since_of.items() if now - since >= SETTLE_S - 1e-9]
        if not ready:
            return [], returned, []
        self._unstack()
        pairs: list[tuple[float, int, int]] = []
        for pid in ready:
            mine = self.signature(pid)
            for a in self.absent.values():
                if since_of[pid] - a.last_seen - self.grace_s > self.reenter_s:
                    continue  # lost (her /lostUser) longer than reenter_s before she was seen again
                ratio = np.abs(mine - a.signature) / a.signature
                ratio = ratio[np.isfinite(ratio)]
                if len(ratio) < N_SIGNATURE // 2:
                    continue  # too little of one of them was seen to tell
                bone = float(np.median(ratio))
                if bone < BONE_TOLERANCE:
                    where = float(np.linalg.norm(self.persons[pid].centre - a.centre))
                    pairs.append((bone / BONE_TOLERANCE + where / WHERE_SCALE_M, pid, a.id))
        new: list[int] = []
        renames: list[tuple[int, int]] = []
        taken: set[int] = set()
        given: set[int] = set()
        for _, pid, aid in sorted(pairs):
            if pid in taken or aid in given:
                continue
            taken.add(pid)
            given.add(aid)
            self._rename(pid, aid)
            renames.append((pid, aid))
            returned.append(aid)
        for pid in ready:
            self.provisional.pop(pid, None)
            if pid not in taken:
                new.append(pid)
        self.version += 1
        return sorted(new), returned, renames

    def _rename(self, pid: int, aid: int) -> None:
        """Provisional person ``pid`` is ``aid`` coming back: her tracks, signature and id."""
        absent = self.absent.pop(aid)
        person = self.persons.pop(pid)
        person.id = aid
        self.persons[aid] = person
        for track, owner in self.assignment.items():
            if owner == pid:
                self.assignment[track] = aid
        total, n = self._sums.pop(pid, (np.zeros(N_SIGNATURE), np.zeros(N_SIGNATURE)))
        known = np.isfinite(absent.signature)
        before = self._sums.get(aid)
        if before is not None:
            self._sums[aid] = (before[0] + total, before[1] + n)
        else:
            self._sums[aid] = (np.where(known, absent.signature, 0.0) + total, known + n)
