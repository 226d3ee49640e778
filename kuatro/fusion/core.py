"""The fusion core: everything the server does between receiving messages and sending the scene,
with no sockets, so that it runs the same on stage, in tests and under a virtual clock.

Two doors take input: ``receive_skeleton`` for a body's skeleton whose message checks are done
(the server's intake, an in-process sensor's frame, a parsed message), with its batch twin
``receive_skeletons`` for a run of them (the same checks, a datagram at a time), ``receive`` for any
Client→Server message as (address, arguments); ``refuse`` counts and logs what is bad. Whether
a message's sender may send for its client id is asked first of the ``ClientBook``
(``kuatro.fusion.clients``: who owns an id, SPEC.md §9). A skeleton is kept in its *track*'s row
(``kuatro.fusion.tracks``) in sensor space, its capture time mapped onto the server clock.
``step`` then reads like docs/architecture.md's "Fusion, in order": the fresh tracks taken into
the output frame, assigned to persons (``identity``), each person fused (``fuse``, mirror check,
fusion, hand votes: one ``StepKernel`` call or two), then live re-calibration and the optional
smoothing → ``SceneFrame``.
"""

from __future__ import annotations

import difflib
import logging
import math
from bisect import bisect_left
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import groupby, repeat
from operator import itemgetter
from typing import Any, Protocol

import numpy as np

from kuatro.calibration.file import CalibrationSet
from kuatro.errors import BadInput
from kuatro.fusion.client_clock import CLOCK_DRIFT_ALLOWANCE as CLOCK_DRIFT_ALLOWANCE  # (re-exported)
from kuatro.fusion.client_clock import CLOCK_JUMP_S, server_time, server_times
from kuatro.fusion.clients import MAX_CLIENTS as MAX_CLIENTS  # (re-exported: where it was before)
from kuatro.fusion.clients import ClientBook, ClientState
from kuatro.fusion.fuse import fuse_many
from kuatro.fusion.identity import IdentityTracker
from kuatro.fusion.inputs import SkeletonBatch, SkeletonIn
from kuatro.fusion.instant import InstantSettings
from kuatro.fusion.kernel import EXPIRED, FRESH, FrameWrites, People, StepInput, StepKernel, Views, all_finite
from kuatro.fusion.smoothing import OneEuro, SmoothingSettings
from kuatro.fusion.tracks import Track, TrackKey, TrackTable, TrackView
from kuatro.scene import SceneFrame
from kuatro.skeleton import HANDS, N_JOINTS, HandState
from kuatro.wire.peers import DEFAULT_MAX_BODIES, IDLE_S, MAX_CLIENT_ID, short
from kuatro.wire.protocol import Hand, Joints, LostUser, NewUser, RegisterDevice, ViewRegistration, parse_client_message

log = logging.getLogger(__name__)
_first = itemgetter(0)

STALE_S = 0.25  # a track none of whose frames *arrived* for this long no longer sees its body
# Said out loud for a builder reading the log of an unattended show (issue 18):
SILENT_S = 1.0  # a client that sent no data this long is logged as silent, once
REGISTER_GRACE_S = 5.0  # after the first step, calibration entries not registered yet are named
PEOPLE_LOG_EVERY_S = 1.0  # the people count is logged at most once a second, summarising
STATES_EVERY_S = 0.1  # how often the clients' states are looked at (not at every step)

_NAN_BODY = np.full((N_JOINTS, 3), np.nan)
_NO_ROWS = np.zeros(0, dtype=np.intp)
_NO_TIMES = np.zeros((2, 0))
_NO_HANDS = np.zeros((3, 0), dtype=np.intp)  # (``StepKernel.write_frames``: no hand states)
_EXPIRED_BYTE = bytes([EXPIRED])  # (a step's states are int8: a row is one byte of the selection's mask)
DEFAULT_INSTANT = InstantSettings()  # each view brought to the step's instant (kuatro.fusion.instant)
_VIEW_ADDRESSES = frozenset(("/registerView", "/unregisterView"))  # the server's (their first argument is a host)


class DriftMonitorLike(Protocol):
    def observe(
        self,
        t: float,
        client_id: str,
        sensor_positions: np.ndarray,
        confidence: np.ndarray,
        others_positions: np.ndarray,
        others_confidence: np.ndarray,
    ) -> None: ...

    def weight(self, client_id: str) -> float: ...

    def poll(self, t: float) -> list[Any]: ...

    @property
    def proposals(self) -> Mapping[str, Any]: ...

    def accept(self, client_id: str) -> Any: ...


@dataclass
class Stats:
    """Counters for the monitor and the logs."""

    messages: int = 0
    frames_in: int = 0  # skeletons accepted: what the output follows (SPEC.md §9)
    late: int = 0  # skeletons older than the body's newest one (dropped: the newest data wins)
    frames_out: int = 0
    bad: Counter[str] = field(default_factory=Counter)


@dataclass(slots=True)
class _Pending:
    """A batch's writes into the track table not made yet (``FusionCore._write_pending``): the
    batch's index, row, capture time (server clock) and timetag of each, and the
    clients whose datagrams they came in, as ``(client, first, end)`` spans of these lists."""

    index: list[int] = field(default_factory=list)
    rows: list[int] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    timetags: list[float | None] = field(default_factory=list)
    spans: list[tuple[ClientState, int, int]] = field(default_factory=list)
    taken: set[int] = field(default_factory=set)  # ``rows`` as a set
    # hand states, in order: each one's row, hand and state
    hand_rows: list[int] = field(default_factory=list)
    hand_sides: list[int] = field(default_factory=list)
    hand_states: list[int] = field(default_factory=list)


@dataclass(slots=True)
class Selection:
    """A step's fresh tracks, kept while the table's rows and which of them are fresh stay the same."""

    version: int  # the table's
    mask: bytes  # the step's states, as bytes
    keys: list[TrackKey]
    rows: np.ndarray  # (fresh,) their table rows
    name: int  # a number naming this selection (the identity's token for ``keys``)


@dataclass(slots=True)
class Gathering:
    """Each person's views as rows of a selection, kept while the identity and the selection stay."""

    identity_version: int
    selection: int  # ``Selection.name``
    ids: np.ndarray  # (people,) by id
    id_tuple: tuple[int, ...]  # the same (the last output is of these people when its ids are this object)
    person_keys: list[list[TrackKey]]  # each one's track keys, sorted
    views: np.ndarray  # (people,) view counts
    gather: np.ndarray  # (people, slots) rows of the selection; ``len(keys)`` (the padding row) in empty slots


@dataclass(slots=True)
class LastOutput:
    """The last step's fused skeletons, not yet in the by-id store (see ``FusionCore._flush_previous``)."""

    ids: tuple[int, ...]
    positions: np.ndarray  # (people, 25, 3)


class FusionCore:
    """Calibrate, align, identify and fuse. Not thread-safe: one loop drives it."""

    def __init__(
        self,
        calibration: CalibrationSet | None = None,
        *,
        grace_s: float = 1.0,
        stale_s: float = STALE_S,
        monitor: DriftMonitorLike | None = None,
        monitor_every_s: float = 0.1,
        on_recalibration: Any = None,
        smoothing: SmoothingSettings | None = None,
        max_bodies: dict[str, int] | None = None,
        first_id: int = 0,
        reserve_ids: Any = None,
        compiled: bool = True,
        reenter_s: float = 0.0,
        instant: InstantSettings | None = DEFAULT_INSTANT,
    ) -> None:
        """:param reenter_s: a person lost for less than this who comes back has her id again
            (``IdentityTracker.resolve``); 0, the library's default: never. The commands use
            the installation file's ``reenter_s`` (``REENTER_S``, 10 s, by default).
        :param monitor: live re-calibration (``kuatro.calibration.live.DriftMonitor``); it
            sees each sensor beside the others' fusion every ``monitor_every_s``.
        :param on_recalibration: called with each ``Recalibration`` the monitor makes.
        :param smoothing: the One Euro filter's settings for the output (``kuatro.fusion.smoothing``);
            none by default. Identity and fusion go on with the unsmoothed skeletons.
        :param max_bodies: bodies a sensor type may report at once (default 6, SPEC.md §9).
        :param first_id: the first server user id; ``reserve_ids`` as ``IdentityTracker``'s.
        :param compiled: False: the numpy step even with Numba installed (the reference the
            compiled one is tested against).
        :param instant: how each view is brought to the step's instant before it is fused
            (``kuatro.fusion.instant``); None: the newest frames fused as they are (the
            installation file's ``one_instant: false``)."""
        self.calibration = calibration or CalibrationSet()
        # The compiled kernel (kuatro.fusion.compiled) when Numba is installed; imported here, not
        # with the module, so that commands that build no core do not pay for Numba.
        from kuatro.fusion.compiled import make_kernel

        self.kernel: StepKernel = make_kernel(compiled)
        self.compiled = self.kernel.compiled
        self.identity = IdentityTracker(
            grace_s, first_id=first_id, reserve=reserve_ids, kernel=self.kernel, reenter_s=reenter_s
        )
        self.identity.left_to_right = self.calibration.stage is not None  # an audience to see them from
        self.max_bodies = dict(max_bodies or {})
        self.stale_s = stale_s
        self.monitor = monitor
        self._stashed_monitor: DriftMonitorLike | None = None  # while live re-calibration is off
        self.monitor_every_s = monitor_every_s
        self.on_recalibration = on_recalibration
        self.smoother = None if smoothing is None else OneEuro(smoothing)
        self._last_observe = -np.inf
        self.stats = Stats()
        #: the registered clients and who may send for each (SPEC.md §9, ``kuatro.fusion.clients``)
        self.book = ClientBook(
            stale_s,
            self.stats,
            log,
            count_bad=self._count_bad,
            write_skeleton=self._write_skeleton,
            apply_record=self._apply_record,
            drop_tracks=self._drop_tracks,
            forget=self.forget_client,
        )
        self.clients = self.book.clients
        self._table = TrackTable()
        self.instant = instant
        self._table.brought_forward = instant is not None
        self._instant_numbers = None if instant is None else instant.numbers()
        #: every track (one client's view of one body), read-only: copies of the table's rows
        self.tracks = TrackView(self._table)
        self._logged: set[str] = set()
        self._first_step = math.nan
        #: the track table's version, and the rows of (client, users) looked up at it (``_rows_of``)
        self._rows_known: tuple[int, dict[tuple[str, tuple[int, ...]], tuple[list[int | None], bool]]] = (-1, {})
        self._named_missing = False  # the calibration's entries that never registered: logged once
        self._states_at = -math.inf
        self._people_logged, self._people_at, self._people_changes, self._people_now = 0, -math.inf, 0, 0
        self._previous_by_id: dict[int, np.ndarray] = {}  # each person's last fused skeleton ...
        self._last = LastOutput((), np.zeros((0, N_JOINTS, 3)))  # ... the last step's not yet in it
        self._matrices: dict[str, np.ndarray] = {}
        self._matrices_changed = False  # the table's row matrices need refreshing
        self._selection: Selection | None = None  # the last step's
        self._selections = 0
        self._last_state = np.zeros(0, dtype=np.int8)
        self._ones = np.ones(1)  # the fusion weights without a drift monitor (read only)
        self._gathering: Gathering | None = None  # the last step's gather of people
        #: the time of the last ``step``: "now" for the core's arrivals and tracks (the monitor
        #: measures ages against it; a loop running late must not make every sensor look silent)
        self.last_step_t = float("nan")

    def use_kernel(self, kernel: StepKernel) -> None:
        """Step with ``kernel`` from the next step on (between two steps only): the server
        serves with the numpy step while the compiled twin loads, which gives the same people
        and ids (``kuatro.commands.server.CompiledLater``)."""
        self.kernel = self.identity.kernel = kernel
        self.compiled = kernel.compiled

    @property
    def live_recalibration(self) -> bool:
        """Whether a drift monitor (live re-calibration) is active. Setting False stashes it;
        True brings the stashed one back, started over against the calibration in use (with none
        stashed, a ``DriftMonitor`` of it, its refits in a worker thread)."""
        return self.monitor is not None

    @live_recalibration.setter
    def live_recalibration(self, on: bool) -> None:
        if on and self.monitor is None:
            monitor = self._stashed_monitor
            if monitor is None:
                from kuatro.calibration.live import DriftMonitor, worker_thread

                monitor = DriftMonitor(self.calibration, executor=worker_thread())
            use = getattr(monitor, "use", None)
            if use is not None:
                use(self.calibration)
            self.monitor, self._stashed_monitor = monitor, None
        elif not on and self.monitor is not None:
            self._stashed_monitor, self.monitor = self.monitor, None

    @property
    def recalibration_proposals(self) -> Mapping[str, Any]:
        """The re-calibrations live re-calibration proposes (``recalibrate: propose``), by
        sensor: each a ``Recalibration`` (new matrix, residuals before and after); empty when
        it is off or applies its refits itself."""
        return self.monitor.proposals if self.monitor is not None else {}

    def accept_recalibration(self, client_id: str) -> None:
        """Apply the re-calibration proposed for ``client_id``: saved (the previous file kept
        beside it) and used from the next step, announced as any re-calibration is. Raises
        ``KeyError`` when none is proposed."""
        if self.monitor is None:
            raise KeyError(client_id)
        self.monitor.accept(client_id)

    # ------------------------------------------------------------------ input

    def refuse(self, error: BadInput, sender: str) -> None:
        """Count a bad message (a message, and bad input of its kind); log the first of each
        kind with its sender."""
        self.stats.messages += 1
        self._count_bad(error, sender)

    def _count_bad(self, error: BadInput, sender: str) -> None:
        """``refuse`` for a message counted already (a candidate's held data)."""
        self.stats.bad[error.kind] += 1
        if error.kind not in self._logged:
            self._logged.add(error.kind)
            log.warning("bad input from %s: %s (further %s input is counted, not logged)", sender, error, error.kind)

    def receive(
        self,
        address: str,
        args: tuple[Any, ...],
        *,
        timetag: float | None,
        arrival_t: float,
        sender: str = "local",
        keyed: bool = False,
        views: Callable[[ViewRegistration, str], None] | None = None,
    ) -> None:
        """Take one Client→Server message (SPEC §2); bad input is refused (``refuse``). A
        skeleton goes on as ``receive_skeleton``'s. ``keyed``: a registration that carried the
        installation key (SPEC.md §9). ``views``: where ``/registerView`` and
        ``/unregisterView`` go (the server's; without it they are bad input)."""
        try:
            if args and isinstance(args[0], str) and len(args[0]) > MAX_CLIENT_ID and address not in _VIEW_ADDRESSES:
                raise BadInput(
                    "long-client-id", f"{address}: client id {short(args[0])} is longer than {MAX_CLIENT_ID} characters"
                )
            record = parse_client_message(address, args)
            if isinstance(record, Joints):
                self._skeleton(
                    SkeletonIn(
                        record.client_id,
                        record.user_id,
                        record.positions,
                        record.confidence,
                        timetag,
                        arrival_t,
                        sender,
                    )
                )
            elif isinstance(record, ViewRegistration):
                if views is None:
                    raise BadInput("view-message", f"{address} is for a server, not the fusion core")
                views(record, sender)
            else:
                self._record(record, timetag, arrival_t, sender, keyed)
        except BadInput as e:
            self.refuse(e, sender)
            return
        self.stats.messages += 1

    def receive_skeleton(self, skeleton: SkeletonIn) -> None:
        """Take one checked skeleton: its sender's checks (registered, from the address it
        registered from, SPEC.md §9), then its track's row, unless it is late (older than the
        row's, dropped: the newest data wins) or superseded. Bad input is refused."""
        try:
            self._skeleton(skeleton)
        except BadInput as e:
            self.refuse(e, skeleton.sender)
            return
        self.stats.messages += 1

    def receive_skeletons(self, batch: SkeletonBatch) -> None:
        """Take checked skeletons in arrival order, with exactly what ``receive_skeleton`` does to
        each one in turn (the same checks, counts, refusals, log lines and rows), but one pass per
        datagram (issue 19: a burst of 8 × 6 skeletons cost 48 rounds of Python). The skeletons of
        one datagram (consecutive, of one client, sender, timetag and arrival) whose client
        registered from that sender and whose tracks exist, each once, are checked as a group:
        the sender's check and the clock-offset bookkeeping once, then ``_late`` row by row and
        every group's row writes as array operations at the end. Any other group (an unregistered client,
        another address, a new track, a track twice) goes through ``receive_skeleton`` one by one,
        after the writes before it."""
        cids, uids, senders, stamps, arrivals, superseded = (
            batch.client_ids,
            batch.user_ids,
            batch.senders,
            batch.timetags,
            batch.arrivals,
            batch.superseded,
        )
        pending = _Pending()
        any_superseded = any(superseded)
        hand_states = batch.hand_states or ()
        if hand_states and batch.with_hands is not None:  # (their order against each other would be lost)
            raise ValueError("a SkeletonBatch carries hands with its skeletons or as hand states, not both")
        groups = batch.groups
        if groups is None:
            groups = self._groups(batch)
        h = 0  # the next hand state
        j = 0
        for end, hands_end in groups:
            i, j = j, end
            cid, sender, stamp, arrival = cids[i], senders[i], stamps[i], arrivals[i]
            hands_of, h = h, hands_end
            hands = hand_states[hands_of:h]  # the group's hand states (each after one of its skeletons)
            client = self.clients.get(cid)
            rows, distinct = self._rows_of(cid, tuple(uids[i:j]))
            writers: Sequence[int]
            if any_superseded:
                writers = [k for k in range(i, j) if not superseded[k]]
                written = [rows[k - i] for k in writers]
                distinct = None not in written and len(set(written)) == len(written)
            else:
                writers, written = range(i, j), rows
            if client is None or sender != client.sender or not distinct or None in rows:
                self._write_pending(batch, pending)
                g = 0
                for k in range(i, j):
                    self.receive_skeleton(batch.skeleton(k))
                    while g < len(hands) and hands[g][0] == k:
                        _, user, hand, state = hands[g]
                        self.receive(
                            "/handState",
                            (cid, user, HANDS[hand], HandState(state).label),
                            timetag=stamp,
                            arrival_t=arrival,
                            sender=sender,
                        )
                        g += 1
            else:
                if not pending.taken.isdisjoint(written):  # its late check must see the earlier write
                    self._write_pending(batch, pending)
                self.book.admit(cid, sender, arrival, count=j - i + len(hands))
                if hands:
                    # Each hand state runs the clock-offset estimator too, in its place among the
                    # skeletons: a writer's call comes after the writers and hand states before it.
                    # Its row is the one of its client and body, if there is one.
                    times = server_times(client, stamp, arrival, len(writers) + len(hands))
                    if any_superseded:
                        times = [times[w + bisect_left(hands, k, key=_first)] for w, k in enumerate(writers)]
                    elif times.count(times[0]) == len(times):  # (the usual: one estimate for every call)
                        times = times[: len(writers)]
                    elif times[1:].count(times[-1]) == len(times) - 1:  # (every call after the first the same)
                        times = times[:1] + [times[-1]] * (len(writers) - 1)
                    else:
                        times = [times[k - i + bisect_left(hands, k, key=_first)] for k in writers]
                    _, hand_users, sides, states = zip(*hands)
                    hand_rows = self._rows_of(cid, hand_users)[0]
                    if None in hand_rows:
                        kept = [k for k, r in enumerate(hand_rows) if r is not None]
                        hand_rows = [hand_rows[k] for k in kept]
                        sides, states = tuple(sides[k] for k in kept), tuple(states[k] for k in kept)
                    pending.hand_rows += hand_rows  # type: ignore[arg-type]
                    pending.hand_sides += sides
                    pending.hand_states += states
                elif writers:
                    times = server_times(client, stamp, arrival, len(writers))
                if writers:
                    first = len(pending.rows)
                    pending.index += writers
                    pending.rows += written  # type: ignore[arg-type]
                    pending.taken.update(written)  # type: ignore[arg-type]
                    pending.times += times
                    pending.timetags += [stamp] * len(writers)
                    pending.spans.append((client, first, len(pending.rows)))
                self.stats.messages += j - i + len(hands)
        self._write_pending(batch, pending)

    def _rows_of(self, cid: str, users: tuple[int, ...]) -> tuple[list[int | None], bool]:
        """The track table's rows of ``cid``'s ``users`` (None: no track yet) and whether they
        are distinct tracks that all exist, remembered while the table's tracks stay the same
        (the caller does not change the list)."""
        table = self._table
        version, known = self._rows_known
        if version != table.version:  # (tracks came or went, perhaps earlier in this batch)
            known = {}
            self._rows_known = (table.version, known)
        got = known.get((cid, users))
        if got is None:
            rows = list(map(table.row.get, zip(repeat(cid), users)))
            got = (rows, None not in rows and len(set(rows)) == len(rows))
            if len(known) < 4096:  # (bounded: a flood of made-up ids must not grow it)
                known[(cid, users)] = got
        return got

    @staticmethod
    def _groups(batch: SkeletonBatch) -> list[tuple[int, int]]:
        """``batch.groups`` as ``receive_skeletons`` finds them: runs of consecutive skeletons of
        one client, sender, timetag and arrival, and where the hand states that follow their
        skeletons end (each follows skeleton ``hs[0]``, ascending)."""
        hand_states = batch.hand_states or ()
        out: list[tuple[int, int]] = []
        h = j = 0
        for _, members in groupby(zip(batch.client_ids, batch.senders, batch.timetags, batch.arrivals)):
            j += len(list(members))
            h = bisect_left(hand_states, j, h, key=_first)
            out.append((j, h))
        return out

    def _write_pending(self, batch: SkeletonBatch, pending: _Pending) -> None:
        """``receive_skeletons``' writes so far, as ``_skeleton`` makes each: a late skeleton
        counted and dropped (its hands kept), the others into their rows, and the hand states
        taken so far into theirs; then none pending. The writes are the kernel's
        (``StepKernel.write_frames``: one call for the usual batch, none of whose frames is late)."""
        table, kernel = self._table, self.kernel
        hands = _NO_HANDS
        if pending.hand_rows:
            hands = np.array((pending.hand_rows, pending.hand_sides, pending.hand_states), dtype=np.intp)
            pending.hand_rows, pending.hand_sides, pending.hand_states = [], [], []
        if not pending.rows:
            if hands is not _NO_HANDS:
                only = FrameWrites(_NO_ROWS, _NO_ROWS, 0, batch.positions, batch.confidence, _NO_TIMES, hands)
                kernel.write_frames(table, only, 0.0)
            return
        first, n = pending.index[0], len(pending.index)
        # (the batch's skeletons in order, usually: from ``first`` on, not a gather)
        index = _NO_ROWS if pending.index[-1] - first == n - 1 else np.array(pending.index, dtype=np.intp)
        rows = np.array(pending.rows, dtype=np.intp)
        if batch.with_hands is not None:  # a late skeleton's hands are kept too
            at: Any = slice(first, first + n) if not len(index) else index
            given = batch.with_hands[at]
            table.hands[rows[given]] = batch.hands[at][given]  # type: ignore[index]
        times = np.array((pending.times, pending.timetags), dtype=np.float64)  # (a timetag None: NaN)
        spans = pending.spans
        # The usual: every frame's timetag later than its row's by less than a clock jump, so none
        # is late (one call: every array operation costs a few µs, issue 19); else each is checked.
        if kernel.write_frames(
            table, FrameWrites(rows, index, first, batch.positions, batch.confidence, times, hands), CLOCK_JUMP_S
        ):
            for client, a, b in spans:
                client.frames += b - a
            written = range(first, first + n) if not len(index) else pending.index
        else:
            late = self._late_rows(times[1] - table.stamp[rows], times[0], rows)
            counts = late.tolist()
            self.stats.late += sum(counts)
            for client, a, b in spans:
                client.frames += b - a - sum(counts[a:b])
            keep = ~late
            kept = (np.arange(first, first + n) if not len(index) else index)[keep]
            rows = rows[keep]
            kept_writes = FrameWrites(rows, kept, 0, batch.positions, batch.confidence, times[:, keep], _NO_HANDS)
            kernel.write_frames(table, kept_writes, math.inf)
            written = kept.tolist()
        if batch.parts is not None:
            parts, cids, uids = batch.parts, batch.client_ids, batch.user_ids
            for k in written:
                if parts[k] >= 0:
                    self.identity.track_parts[(cids[k], uids[k])] = parts[k]
        self.stats.frames_in += len(rows)
        pending.index, pending.rows, pending.times, pending.timetags, pending.spans = [], [], [], [], []
        pending.taken.clear()

    def _late_rows(self, ahead: np.ndarray, t: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``_late`` of each of ``rows`` (distinct), as array operations: ``ahead`` is each frame's
        timetag less its row's (NaN: either has none), ``t`` its capture time on the server clock."""
        by_client = np.abs(ahead) <= CLOCK_JUMP_S  # (NaN: never within the jump, as ``_late``)
        return np.where(by_client, ahead < 0, ~(t >= self._table.t[rows]))

    def _skeleton(self, s: SkeletonIn) -> None:
        """A skeleton's sender checked, then its one write into its track's row (held instead,
        for a candidate whose client's address may still be sending)."""
        client = self.book.admit(s.client_id, s.sender, s.arrival_t)
        if client is None:
            hands = None if s.hands is None else s.hands.copy()
            positions, confidence = s.positions.copy(), s.confidence.copy()  # (a batch's arrays are reused)
            held = SkeletonIn(s.client_id, s.user_id, positions, confidence, s.timetag, s.arrival_t, s.sender, hands)
            held.superseded, held.part = s.superseded, s.part
            self.book.hold(s.client_id, held)
        elif self._write_skeleton(client, s):
            client.frames += 1

    def _write_skeleton(self, client: ClientState, s: SkeletonIn) -> bool:
        """The one write of a skeleton into its track's row; False when it is not written (late:
        older than the row's, the newest data wins; or superseded)."""
        table = self._table
        key = (s.client_id, s.user_id)
        r = table.row.get(key)
        if s.superseded and r is not None:
            return False  # a newer one of its track came with it (a track's first frame is kept: what follows finds it)
        t = server_time(client, s.timetag, s.arrival_t)[0]
        if r is None:
            limit = self.max_bodies.get(client.sensor_type, DEFAULT_MAX_BODIES)
            if table.per_client.get(s.client_id, 0) >= limit:
                raise BadInput(
                    "too-many-bodies",
                    f"client {short(s.client_id)} reports more than {limit} bodies ({client.sensor_type})",
                )
            r = table.add(key, self._output_matrix(s.client_id))
        elif self._late(r, t, s.timetag):
            self.stats.late += 1
            if s.hands is not None:
                table.hands[r] = s.hands  # a late skeleton is dropped, its hands are not
            return False  # the newest data wins (STYLE.md, time)
        table.positions[r], table.confidence[r], table.t[r] = s.positions, s.confidence, t
        if s.part >= 0:
            self.identity.track_parts[key] = s.part  # (a simulated sensor's bodies only)
        table.stamp[r] = math.nan if s.timetag is None else s.timetag
        if s.hands is not None:
            table.hands[r] = s.hands
        self.stats.frames_in += 1
        return True

    def _record(self, record: Any, timetag: float | None, arrival_t: float, sender: str, keyed: bool) -> None:
        """A message other than a skeleton."""
        if isinstance(record, RegisterDevice):
            self._register(record, arrival_t, sender, keyed)
            return
        client = self.book.admit(record.client_id, sender, arrival_t)
        if client is None:
            self.book.hold(record.client_id, (record, timetag, arrival_t))
        else:
            self._apply_record(client, record, timetag, arrival_t)

    def _apply_record(self, client: ClientState, record: Any, timetag: float | None, arrival_t: float) -> None:
        """A data message other than a skeleton, its sender checked."""
        server_time(client, timetag, arrival_t)
        key = (record.client_id, record.user_id)
        table = self._table
        if isinstance(record, Hand):
            r = table.row.get(key)
            if r is not None:
                table.hands[r, record.hand] = int(record.state)
        elif isinstance(record, LostUser):
            table.remove(key)
        elif isinstance(record, NewUser):
            pass  # the track starts with its first skeleton; the centre alone says too little

    def _register(self, record: RegisterDevice, arrival_t: float, sender: str, keyed: bool) -> None:
        """A ``/registerDevice``: who may have the id is the book's (``ClientBook.register``, SPEC.md
        §9). A new client the calibration does not name is said, with a did-you-mean."""
        if not self.book.register(record, arrival_t, sender, keyed):
            return
        named = self._calibrated_ids()
        if named and record.client_id not in named:
            close = difflib.get_close_matches(record.client_id, sorted(named), n=1, cutoff=0.5)
            log.warning(
                "client %s is not in the calibration (which names %s)%s: its skeletons are used uncalibrated, "
                "and one dancer may become two people",
                short(record.client_id),
                ", ".join(sorted(named)),
                f"; did you mean {close[0]!r}?" if close else "",
            )

    def _calibrated_ids(self) -> set[str]:
        """The client ids the calibration names (its reference among them)."""
        cal = self.calibration
        return set(cal.sensors) | ({cal.reference} if cal.reference else set())

    def _log_states(self, now: float, people: int) -> None:
        """One line per state change an unattended show's log should tell: a client goes
        silent, goes (dropped when idle: ``forget_client``), comes back (``ClientBook.admit``);
        the people count, at most once a second; after a few seconds, calibration entries that
        never registered."""
        if now - self._states_at >= STATES_EVERY_S:
            self._states_at = now
            for client in self.clients.values():
                last = client.heard_at
                if not client.silent and now - last >= SILENT_S:
                    client.silent = True
                    log.warning("client %s silent for %g s (from %s)", short(client.client_id), SILENT_S, client.sender)
                elif client.silent and not client.gone and now - last >= IDLE_S:
                    client.gone = True
                    log.warning(
                        "client %s gone: silent for %g s (its id is free for another address)",
                        short(client.client_id),
                        IDLE_S,
                    )
            if not self._named_missing and now - self._first_step >= REGISTER_GRACE_S:
                self._named_missing = True
                missing = sorted(self._calibrated_ids() - set(self.clients))
                if missing:
                    log.warning(
                        "the calibration names %s, not registered after %g s (is its client running, with that --id?)",
                        ", ".join(map(repr, missing)),
                        REGISTER_GRACE_S,
                    )
        if people != self._people_now:
            self._people_now = people
            self._people_changes += 1
        if people != self._people_logged and now - self._people_at >= PEOPLE_LOG_EVERY_S:
            more = f", {self._people_changes} changes since the last line" if self._people_changes > 1 else ""
            log.info("people: %d (was %d%s)", people, self._people_logged, more)
            self._people_logged, self._people_at, self._people_changes = people, now, 0

    def forget_client(self, client_id: str, why: str) -> None:
        """Drop a client and its bodies."""
        self.book.remove(client_id, why)
        self._drop_tracks(client_id)
        self._matrices.pop(client_id, None)

    def _drop_tracks(self, client_id: str) -> None:
        """Remove every track of ``client_id`` from the track table."""
        for key in [k for k in self._table.row if k[0] == client_id]:
            self._table.remove(key)

    def _late(self, r: int, t: float, timetag: float | None) -> bool:
        """Whether a frame captured at ``t`` (server clock; ``timetag`` on the client's) is older
        than row ``r``'s. Two frames of one client are ordered by the client's own clock: the
        offset onto the server clock may have dropped between them (a frame with less network
        delay), which would make the newer one look older. The server clock decides when either
        has no timetag, or the client's clock jumped between them (as ``server_time`` sees it)."""
        stamp = self._table.stamp[r]
        if timetag is not None and abs(timetag - stamp) <= CLOCK_JUMP_S:  # False while stamp is NaN
            return timetag < stamp
        return not t >= self._table.t[r]

    def set_calibration(self, calibration: CalibrationSet) -> None:
        """Use ``calibration`` from the next ``step`` on (the monitor's Accept); the live
        re-calibration, if any, starts over against it."""
        self.calibration = calibration
        self.identity.left_to_right = calibration.stage is not None
        self._matrices.clear()
        self._matrices_changed = True
        use = getattr(self.monitor, "use", None)
        if use is not None:
            use(calibration)

    # ------------------------------------------------------------------ output

    def _output_matrix(self, client_id: str) -> np.ndarray:
        m = self._matrices.get(client_id)
        if m is None:
            m = self._matrices[client_id] = self.calibration.output_matrix(client_id)
        return m

    def _refresh_matrices(self) -> None:
        """Every row's output matrix again, after the calibration changed."""
        self._matrices_changed = False
        table = self._table
        for key, r in table.row.items():
            table.matrix[r] = self._output_matrix(key[0])

    def step(self, now: float) -> SceneFrame:
        """The fused scene at ``now``: every person seen within the grace period, with the
        users that appeared or were lost since the last step. In order (docs/architecture.md):"""
        self.last_step_t = now
        if math.isnan(self._first_step):
            self._first_step = now
        kernel, table, identity, monitor = self.kernel, self._table, self.identity, self.monitor
        if self.book.contested:  # (candidates whose client's address fell silent take over)
            self.book.settle(now)
        if self._matrices_changed:
            self._refresh_matrices()
        # 1. Each client's newest skeleton per body, transformed into the output frame: the fresh
        # tracks (stale by arrival, not by capture time: frames that come late still see the
        # body, issue 10), their centres, and the identity's steady-state test when the same
        # tracks are fresh again. Each view is first brought to the step's instant (issue 19,
        # kuatro.fusion.instant, in the kernel's same call): fused as they were, the newest frames
        # were 20–55 ms old, a mix of instants (noise-free, 4 sensors × 3 dancers dancing in place,
        # 4 seeds: 16.7 mm p95, 20 ms lag). The velocity of the last two frames removed the lag
        # but amplified the noise (fused median with the usual noise 16.2 → 27.0 mm); each joint's
        # constant-velocity Kalman filter, its noise estimated from its own innovations, and the
        # views weighed by their predicted variance at the step (the newest count most) give
        # 0.8 mm p95 and 0 ms lag noise-free, and 14.8 mm (from 16.2), 3 ms with noise
        # (bench/instant.py).
        all_keys, all_rows = table.order()
        last = self._selection
        step = StepInput(now, self.stale_s, max(identity.grace_s, 5.0), identity.sticky_m, identity.match_m)
        step.instant = self._instant_numbers  # (None: the frames fused as they are)
        if last is not None and last.version == table.version:  # the same rows: the same tracks may be fresh
            step.last_state, step.layout = self._last_state, identity.steady_layout(last.name)
        # A steady step fuses the last step's people in the same pass (issue 10: each call into
        # Numba costs several µs); the drift monitor weighs the views and reads them instead.
        step.gather_views = monitor is not None
        gathering = self._gathering
        if monitor is None and step.layout is not None and gathering is not None and last is not None:
            if (
                (gathering.identity_version, gathering.selection) == (identity.version, last.name)
                and self._last.ids is gathering.id_tuple
                and len(self._ones) == len(last.keys) + 1
            ):
                step.people = People(self._ones, gathering.gather, gathering.views, self._last.positions)
        start = kernel.begin(table, all_rows, step)
        self._last_state = state = start.state
        selection = self._select(table.version, state, all_keys, all_rows)
        if _EXPIRED_BYTE in selection.mask:  # a body whose client went silent without /lostUser
            for i in np.flatnonzero(state == EXPIRED).tolist():
                table.remove(all_keys[i])  # (never fresh: the selection stands)
        # 2. Identity: the fresh tracks assigned to persons; new and lost persons.
        keys, centres = selection.keys, start.centres
        # (one finiteness test for all the centres, then a test per centre only when it fails)
        if all_finite(centres):
            new, lost = identity.update(now, keys, centres, selection.name, start.steady)
        else:
            ok = np.isfinite(centres).all(axis=1)
            new, lost = identity.update(now, [k for k, good in zip(keys, ok.tolist()) if good], centres[ok])
        if lost:
            self._flush_previous()
            for pid in lost:
                self._previous_by_id.pop(pid, None)
        # Newcomers watched long enough: someone who left and came back has her id again.
        settled, returned, renames = identity.resolve(now)
        if renames:
            self._flush_previous()
            for pid, back in renames:
                previous = self._previous_by_id.pop(pid, None)
                if previous is not None:
                    self._previous_by_id[back] = previous
        if settled:
            new = [*new, *settled]
        # 3.–5. Every person's views in one padded (people, views, 25, 3) array: one mirror check,
        # one fusion, one hand vote for all (issue 10) — done already when the step was steady.
        gathering_now = self._gather(selection)
        fused = start.fused if start.fused is not None and gathering_now is gathering else None
        weight = None
        if fused is None:  # (a steady step's people were fused with the same weights and previous)
            people = People(
                self._weights(keys), gathering_now.gather, gathering_now.views, self._previous_of(gathering_now)
            )
            weight = people.weight
            fused = kernel.fuse(table, selection.rows, people, start.views)
        ids = gathering_now.ids
        identity.set_centres(ids, fused.centres)
        identity.observe(gathering_now.id_tuple, fused.positions)  # the signatures for re-entry
        self._last = LastOutput(gathering_now.id_tuple, fused.positions)
        # Live re-calibration: each sensor beside the others' fusion; its changes from the next step.
        if monitor is not None:
            self._recalibrate(
                now, monitor, gathering_now, start.views, self._weights(keys) if weight is None else weight
            )
        persons = identity.persons
        new_users = tuple(pid for pid in new if pid in persons) if new else ()
        new_centres = tuple(tuple(persons[pid].centre.tolist()) for pid in new_users) if new_users else ()
        self.stats.frames_out += 1
        positions, confidence, hands = fused.positions, fused.confidence, fused.hands
        if identity.provisional:
            # A newcomer who may be someone coming back is not shown until she is known (at most
            # SETTLE_S): views never see an id that would be taken back.
            shown = ~np.isin(ids, list(identity.provisional))
            ids, positions, confidence, hands = ids[shown], positions[shown], confidence[shown], hands[shown]
        self._log_states(now, len(ids))
        # 6. Optionally, the One Euro filter on the output only.
        if self.smoother is not None:
            positions = self.smoother(now, ids, positions)
        return SceneFrame(
            t=now,
            user_ids=ids,
            positions=positions,
            confidence=confidence,
            hands=hands,
            new_users=new_users,
            lost_users=tuple(lost),
            new_user_centres=new_centres,
            returned_users=tuple(returned),
        )

    def _weights(self, keys: list[TrackKey]) -> np.ndarray:
        """Each fresh track's fusion weight and the padding row's: ones (one array kept, read
        only) unless the drift monitor weighs a suspect sensor down."""
        n = len(keys)
        if len(self._ones) != n + 1:
            self._ones = np.ones(n + 1)
        if self.monitor is None:
            return self._ones
        weight = np.ones(n + 1)
        weight[:n] = [self.monitor.weight(k[0]) for k in keys]
        return weight

    def _recalibrate(
        self, now: float, monitor: DriftMonitorLike, gathering: Gathering, views: Views | None, weight: np.ndarray
    ) -> None:
        """Give the drift monitor its data every ``monitor_every_s``; take up its re-calibrations."""
        if now - self._last_observe >= self.monitor_every_s and views is not None:
            self._last_observe = now
            gather = gathering.gather
            self._observe(
                gathering.person_keys,
                gathering.views,
                views.positions[gather],
                views.confidence[gather],
                weight[gather],
            )
        for change in monitor.poll(now):
            self._matrices.pop(change.client_id, None)
            self._matrices_changed = True
            if self.on_recalibration is not None:
                self.on_recalibration(change)

    def _select(self, version: int, state: np.ndarray, all_keys: list[TrackKey], all_rows: np.ndarray) -> Selection:
        """The fresh tracks (``state`` FRESH), kept while the tracks and which of them are fresh
        stay the same."""
        mask = state.tobytes()  # (an expired row changes the version too)
        cached = self._selection
        if cached is not None and cached.version == version and cached.mask == mask:
            return cached
        fresh = state == FRESH
        self._selections += 1
        keys = [k for k, f in zip(all_keys, fresh.tolist()) if f]
        self._selection = Selection(version, mask, keys, np.ascontiguousarray(all_rows[fresh]), self._selections)
        return self._selection

    def _gather(self, selection: Selection) -> Gathering:
        """The persons with tracks, by id, and each one's views as rows of ``selection``; kept
        while the identity and the selection stay."""
        identity = self.identity
        cached = self._gathering
        if cached is not None and cached.identity_version == identity.version and cached.selection == selection.name:
            return cached
        keys = selection.keys
        people = sorted((p for p in identity.persons.values() if p.tracks), key=lambda p: p.id)
        ids = np.array([p.id for p in people], dtype=np.int64)
        row_of = {k: i for i, k in enumerate(keys)}
        person_keys = [sorted(p.tracks) for p in people]
        views = np.array([len(tk) for tk in person_keys], dtype=np.intp)
        slots = int(views.max()) if len(people) else 1
        gather = np.full((len(people), slots), len(keys), dtype=np.intp)
        for j, tk in enumerate(person_keys):
            gather[j, : len(tk)] = [row_of[k] for k in tk]
        self._gathering = Gathering(
            identity.version, selection.name, ids, tuple(ids.tolist()), person_keys, views, gather
        )
        return self._gathering

    def _previous_of(self, gathering: Gathering) -> np.ndarray:
        """The last fused skeleton of each of the gathering's people (NaN for someone new)
        ``(people, 25, 3)``: the last step's output as it is when the people are the same."""
        last = self._last
        ids = gathering.ids
        if last.ids is gathering.id_tuple or (len(ids) == len(last.ids) and gathering.id_tuple == last.ids):
            return last.positions
        self._flush_previous()
        return np.array([self._previous_by_id.get(pid, _NAN_BODY) for pid in ids.tolist()]).reshape(
            len(ids), N_JOINTS, 3
        )

    @property
    def _previous(self) -> dict[int, np.ndarray]:
        """Each person's last fused skeleton, by id (what the mirror check and a two-view
        disagreement look back to)."""
        self._flush_previous()
        return self._previous_by_id

    def _flush_previous(self) -> None:
        """Keep the last step's fused skeletons in ``_previous`` (they are held apart from it
        while the people stay the same, to spare a dict update per person and step)."""
        last = self._last
        for j, pid in enumerate(last.ids):
            self._previous_by_id[pid] = last.positions[j]
        self._last = LastOutput((), last.positions[:0])

    def _observe(
        self,
        person_keys: list[list[TrackKey]],
        views: np.ndarray,
        pos: np.ndarray,
        conf: np.ndarray,
        weight: np.ndarray,
    ) -> None:
        """Give the drift monitor each sensor's raw view beside the fusion of the *other*
        sensors (leave-one-out, so a drifted sensor cannot pull its own reference): every
        person seen by two or more, every left-out view, in one batched fusion. ``pos``,
        ``conf``, ``weight``: the padded ``(people, views, ...)`` arrays of the step."""
        assert self.monitor is not None
        person, left_out = np.nonzero(np.arange(pos.shape[1])[None, :] < np.where(views > 1, views, 0)[:, None])
        if not len(person):
            return
        keep = np.ones((len(person), pos.shape[1]))
        keep[np.arange(len(person)), left_out] = 0.0  # the left-out view weighs nothing
        o_pos, o_conf = fuse_many(pos[person], conf[person], weight[person] * keep)
        if self.calibration.stage is not None:  # the monitor works in the reference frame
            stage_inv = np.linalg.inv(self.calibration.stage)
            o_pos = o_pos @ stage_inv[:3, :3].T + stage_inv[:3, 3]
        table = self._table
        for q, (j, i) in enumerate(zip(person.tolist(), left_out.tolist())):
            key = person_keys[j][i]
            r = table.row[key]
            self.monitor.observe(
                float(table.t[r]),
                key[0],
                table.view_positions[r].copy(),
                table.confidence[r].copy(),
                o_pos[q],
                o_conf[q],
            )


__all__ = ["FusionCore", "SkeletonBatch", "SkeletonIn", "Stats", "Track"]
