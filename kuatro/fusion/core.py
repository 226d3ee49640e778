"""The fusion core: everything the server does between receiving messages and sending the scene,
with no sockets, so that it runs the same on stage, in tests and under a virtual clock.

receive → (per client) map capture time onto the server clock → keep each sensor body as a
*track* in sensor space → on ``step``: transform tracks into the output frame, assign them to
persons (``identity``), fuse each person (``fusion``), vote hand states → ``SceneFrame``.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.calibration.file import CalibrationSet
from kuatro.errors import BadInput
from kuatro.fusion.fuse import fuse_many
from kuatro.fusion.identity import IdentityTracker, TrackKey
from kuatro.fusion.smoothing import OneEuro, SmoothingSettings
from kuatro.fusion.tracks import Track, TrackTable, TrackView
from kuatro.scene import SceneFrame
from kuatro.server.trust import DEFAULT_MAX_BODIES, IDLE_S, MAX_CLIENT_ID, host_of, short
from kuatro.skeleton import N_JOINTS
from kuatro.wire.protocol import (
    Hand,
    Joints,
    LostUser,
    NewUser,
    RegisterDevice,
    ViewRegistration,
    check_body_frame,
    joints_from_values,
    parse_client_message,
)

log = logging.getLogger("kuatro.server.server")

STALE_S = 0.25  # a track none of whose frames *arrived* for this long no longer sees its body
MAX_CLIENTS = 64
# The server allows each client's clock to run this much faster than its own, per second,
# before the capture-time offset estimate follows it (it follows a slower clock at once).
CLOCK_DRIFT_ALLOWANCE = 1e-3
# A client whose every frame arrives this much later than its offset says, for this long, has
# fallen behind (a queue, a slower network path): its offset follows at once (issue 10).
FALL_BEHIND_MARGIN_S = 0.02
FALL_BEHIND_S = 2.0
# A capture-time offset that changes by more than this at once is the client's clock jumping.
CLOCK_JUMP_S = 60.0

_NAN_BODY = np.full((N_JOINTS, 3), np.nan)


class DriftMonitorLike(Protocol):
    def observe(
        self, t: float, client_id: str, sensor_positions: np.ndarray, confidence: np.ndarray,
        others_positions: np.ndarray, others_confidence: np.ndarray,
    ) -> None: ...  # fmt: skip

    def weight(self, client_id: str) -> float: ...

    def poll(self, t: float) -> list[Any]: ...


@dataclass
class ClientState:
    client_id: str
    sensor_type: str
    sender: str
    offset_s: float | None = None  # server time − client capture time (min over arrivals)
    last_arrival: float = float("nan")
    frames: int = 0
    first_arrival: float = float("nan")
    rate_hz: float = 0.0
    behind_since: float | None = None  # first arrival of a spell later than the offset allows
    behind_min: float = 0.0  # the least delay in that spell
    registered_at: float = float("nan")  # arrival time of the (latest) /registerDevice
    last_data: float = float("nan")  # arrival time of its latest data message

    @property
    def host(self) -> str:
        return host_of(self.sender)  # cached: this runs for every message

    def idle(self, now: float) -> bool:
        """Sent no data for ``IDLE_S`` (and registered that long ago): may make room."""
        last = self.last_data if self.last_data == self.last_data else self.registered_at
        return not (now - last < IDLE_S)


@dataclass
class Stats:
    """Counters for the monitor and the logs."""

    messages: int = 0
    frames_in: int = 0  # skeletons accepted: what the output follows (SPEC.md §9)
    late: int = 0  # skeletons older than the body's newest one (dropped: the newest data wins)
    frames_out: int = 0
    bad: Counter[str] = field(default_factory=Counter)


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
    ) -> None:
        """:param monitor: live re-calibration (``kuatro.calibration.live.DriftMonitor``); it
            sees each sensor beside the others' fusion every ``monitor_every_s``.
        :param on_recalibration: called with each ``Recalibration`` the monitor makes.
        :param smoothing: the One Euro filter's settings for the output (``kuatro.fusion.smoothing``);
            none by default. Identity and fusion go on with the unsmoothed skeletons.
        :param max_bodies: bodies a sensor type may report at once (default 6, SPEC.md §9).
        :param first_id: the first server user id; ``reserve_ids`` as ``IdentityTracker``'s.
        :param compiled: False: the numpy step even with Numba installed (the reference the
            compiled one is tested against)."""
        self.calibration = calibration or CalibrationSet()
        # The compiled step (kuatro.fusion.compiled) when Numba is installed; imported here, not
        # with the module, so that commands that build no core do not pay for Numba.
        from kuatro.fusion import compiled as fusion_kernel

        self._kernel = fusion_kernel
        self.compiled = compiled and fusion_kernel.AVAILABLE
        if self.compiled:
            fusion_kernel.warm_up()
        self.identity = IdentityTracker(grace_s, first_id=first_id, reserve=reserve_ids, compiled=self.compiled)
        self.max_bodies = dict(max_bodies or {})
        self.stale_s = stale_s
        self.monitor = monitor
        self.monitor_every_s = monitor_every_s
        self.on_recalibration = on_recalibration
        self.smoother = None if smoothing is None else OneEuro(smoothing)
        self._last_observe = -np.inf
        self.clients: dict[str, ClientState] = {}
        self._table = TrackTable()
        #: every track (one client's view of one body), read-only: copies of the table's rows
        self.tracks = TrackView(self._table)
        self.stats = Stats()
        self._logged: set[str] = set()
        self._previous_by_id: dict[int, np.ndarray] = {}  # each person's last fused skeleton ...
        self._last: tuple[tuple[int, ...], np.ndarray] = ((), np.zeros((0, N_JOINTS, 3)))  # ... the last step's not yet in it
        self._matrices: dict[str, np.ndarray] = {}
        self._matrices_changed = False  # the table's row matrices need refreshing
        # the last step's selection (table version, fresh rows → keys, rows, a name for them)
        self._selection: tuple[int, bytes, list[TrackKey], np.ndarray, int] | None = None
        self._selections = 0
        self._last_state = np.zeros(0, dtype=np.int8)
        self._ones = np.ones(1)
        # the last step's gather of people (identity version, selection name → ids, ...)
        # (and the ids as a tuple: the last step's output is of these people when its ids are it)
        self._people: tuple[int, int, np.ndarray, list[list[TrackKey]], np.ndarray, np.ndarray, tuple[int, ...]] | None = None
        #: the time of the last ``step``: "now" for the core's arrivals and tracks (the monitor
        #: measures ages against it; a loop running late must not make every sensor look silent)
        self.last_step_t = float("nan")

    # ------------------------------------------------------------------ input

    def bad_input(self, error: BadInput, sender: str) -> None:
        """Count a bad message; log the first of each kind with its sender."""
        self.stats.bad[error.kind] += 1
        if error.kind not in self._logged:
            self._logged.add(error.kind)
            log.warning("bad input from %s: %s (further %s input is counted, not logged)", sender, error, error.kind)

    def receive_message(
        self, address: str, args: tuple[Any, ...], *, timetag: float | None, arrival_t: float, sender: str = "local",
        keyed: bool = False,
    ) -> None:  # fmt: skip
        """Take one Client→Server message. Bad input is counted and dropped.
        ``keyed``: a registration that carried the installation key (SPEC.md §9)."""
        self.stats.messages += 1
        try:
            if args and isinstance(args[0], str) and len(args[0]) > MAX_CLIENT_ID and address != "/registerView":
                raise BadInput("long-client-id", f"{address}: client id {short(args[0])} is longer than {MAX_CLIENT_ID} characters")
            record = parse_client_message(address, args)
            self._receive(record, timetag, arrival_t, sender, keyed)
        except BadInput as e:
            self.bad_input(e, sender)

    def receive_joints(
        self, client_id: str, user_id: int, values: np.ndarray, *, timetag: float | None, arrival_t: float, sender: str = "local"
    ) -> None:
        """A full skeleton from the fast decoder; the same checks and path as a message."""
        self.stats.messages += 1
        try:
            if len(client_id) > MAX_CLIENT_ID:
                raise BadInput("long-client-id", f"/jointCoordinates: client id {short(client_id)} is longer than {MAX_CLIENT_ID} characters")
            self._receive(joints_from_values(client_id, user_id, values), timetag, arrival_t, sender)
        except BadInput as e:
            self.bad_input(e, sender)

    def register_client(self, client_id: str, sensor_type: str, *, sender: str = "local") -> None:
        """What ``/registerDevice`` does, for an in-process sensor. Bad input is counted."""
        try:
            self._receive(RegisterDevice(client_id, sensor_type), None, float("nan"), sender)
        except BadInput as e:
            self.bad_input(e, sender)

    def receive_frame(self, client_id: str, frame: BodyFrame, *, sender: str = "local") -> None:
        """One body frame of an in-process sensor, with no OSC round trip: the same checks as
        the wire (``check_body_frame``) and the same effect as the messages ``kuatro.wire.client``
        makes of it — a track of ``client_id`` whose id is absent (or reassigned) is lost; each body that
        reports a joint updates its track (a late frame only its hands). Bad input is counted
        and the frame dropped."""
        self.stats.messages += 1
        try:
            self._receive_frame(client_id, frame, sender)
        except BadInput as e:
            self.bad_input(e, sender)

    def _receive_frame(self, client_id: str, frame: BodyFrame, sender: str) -> None:
        client = self.clients.get(client_id)
        if client is None:
            raise BadInput("unregistered-client", f"{client_id!r} sent data before /registerDevice")
        reported = check_body_frame(frame)
        ids = frame.ids.tolist()
        present = set(ids)
        table = self._table
        lost = [k for k in table.row if k[0] == client_id and (k[1] not in present or k[1] in frame.reassigned)]
        rows = np.flatnonzero(reported.any(axis=1)).tolist()
        if not lost and not rows:
            return  # nothing the wire would have sent
        t = self._server_time(client, frame.timetag, frame.t)
        for key in lost:
            table.remove(key)
        if reported.all():  # as the wire has them: unreported joints NaN with confidence 0
            positions, confidence = frame.positions, frame.confidence
        else:
            positions = np.where(reported[..., None], frame.positions, np.nan)
            confidence = np.where(reported, frame.confidence, 0.0)
        hands = frame.hands.tolist()
        for i in rows:
            key = (client_id, ids[i])
            r = table.row.get(key)
            if r is None:
                r = table.add(key, self._output_matrix(client_id))
            elif self._late(r, t, frame.timetag):
                table.hands[r] = hands[i]  # a late skeleton is dropped, its hands are not
                continue
            table.positions[r], table.confidence[r], table.t[r] = positions[i], confidence[i], t
            table.stamp[r] = math.nan if frame.timetag is None else frame.timetag
            table.hands[r] = hands[i]
            client.frames += 1
            self.stats.frames_in += 1

    def receive_checked_joints(
        self, client_id: str, user_id: int, positions: np.ndarray, confidence: np.ndarray, *,
        timetag: float | None, arrival_t: float, sender: str = "local",
    ) -> None:  # fmt: skip
        """A full skeleton whose message checks (types, range, finite, confidence) were done
        already, in a batch (``kuatro.server.intake``); the sender's checks and the track as for any."""
        self.stats.messages += 1
        client = self.clients.get(client_id)
        if client is None or client.host != host_of(sender):
            try:
                self._receive(Joints(client_id, user_id, positions, confidence), timetag, arrival_t, sender)
            except BadInput as e:
                self.bad_input(e, sender)
            return
        # what _receive does for a Joints record of a known sender, without building one
        client.last_data = arrival_t
        t = self._server_time(client, timetag, arrival_t)
        table = self._table
        r = table.row.get((client_id, user_id))
        if r is None:
            limit = self.max_bodies.get(client.sensor_type, DEFAULT_MAX_BODIES)
            if table.per_client.get(client_id, 0) >= limit:
                self.bad_input(BadInput("too-many-bodies", f"client {short(client_id)} reports more than {limit} bodies ({client.sensor_type})"), sender)
                return
            r = table.add((client_id, user_id), self._output_matrix(client_id))
        elif self._late(r, t, timetag):
            self.stats.late += 1
            return  # a late frame: the newest data wins (STYLE.md, time)
        table.positions[r], table.confidence[r], table.t[r] = positions, confidence, t
        table.stamp[r] = math.nan if timetag is None else timetag
        client.frames += 1
        self.stats.frames_in += 1

    def superseded_joints(self, client_id: str, sender: str, arrival_t: float) -> None:
        """A good skeleton that a newer one of its track replaced before any step used it:
        counted, and refused as the track's own would be if the sender may not send it."""
        self.stats.messages += 1
        client = self.clients.get(client_id)
        if client is not None and client.host == host_of(sender):
            client.last_data = arrival_t
            return
        if client is None:
            self.bad_input(BadInput("unregistered-client", f"{short(client_id)} sent data before /registerDevice"), sender)
        elif client.host != host_of(sender):  # SPEC.md §9: a client id belongs to its address
            self.bad_input(BadInput("wrong-sender", f"data for client {short(client_id)} from {sender}; it registered from {client.sender}"), sender)

    def _receive(self, record: Any, timetag: float | None, arrival_t: float, sender: str, keyed: bool = False) -> None:
        if isinstance(record, ViewRegistration):  # the server handles these before the core
            raise BadInput("view-message", f"{'/registerView' if record.register else '/unregisterView'} is for a server, not the fusion core")
        if isinstance(record, RegisterDevice):
            self._register(record, arrival_t, sender, keyed)
            return
        client = self.clients.get(record.client_id)
        if client is None:
            raise BadInput("unregistered-client", f"{short(record.client_id)} sent data before /registerDevice")
        if client.host != host_of(sender):  # SPEC.md §9: a client id belongs to its address
            raise BadInput("wrong-sender", f"data for client {short(record.client_id)} from {sender}; it registered from {client.sender}")
        client.last_data = arrival_t
        t = self._server_time(client, timetag, arrival_t)
        key = (record.client_id, record.user_id)
        table = self._table
        if isinstance(record, Joints):
            r = table.row.get(key)
            if r is None:
                limit = self.max_bodies.get(client.sensor_type, DEFAULT_MAX_BODIES)
                if table.per_client.get(record.client_id, 0) >= limit:
                    raise BadInput("too-many-bodies", f"client {short(record.client_id)} reports more than {limit} bodies ({client.sensor_type})")
                r = table.add(key, self._output_matrix(record.client_id))
            elif self._late(r, t, timetag):
                self.stats.late += 1
                return  # a late frame: the newest data wins (STYLE.md, time)
            table.positions[r], table.confidence[r], table.t[r] = record.positions, record.confidence, t
            table.stamp[r] = math.nan if timetag is None else timetag
            client.frames += 1
            self.stats.frames_in += 1
        elif isinstance(record, Hand):
            r = table.row.get(key)
            if r is not None:
                table.hands[r, record.hand] = int(record.state)
        elif isinstance(record, LostUser):
            table.remove(key)
        elif isinstance(record, NewUser):
            pass  # the track starts with its first skeleton; the centre alone says too little

    def _register(self, record: RegisterDevice, arrival_t: float, sender: str, keyed: bool) -> None:
        """A ``/registerDevice``. A client id registered from another host is taken over only
        with the installation key or when its owner has been idle for ``IDLE_S``; a full server
        makes room by dropping the registration idle longest (SPEC.md §9)."""
        client = self.clients.get(record.client_id)
        if client is not None:
            if client.host != host_of(sender):
                if not (keyed or client.idle(arrival_t)):
                    raise BadInput("client-id-taken", f"/registerDevice {short(record.client_id)} from {sender}: registered from {client.sender}")
                log.info("client %s now registered from %s (was %s)", short(record.client_id), sender, client.sender)
            client.sender = sender
            client.registered_at = arrival_t
            return
        if len(self.clients) >= MAX_CLIENTS:
            idle = [c for c in self.clients.values() if c.idle(arrival_t)]
            if not idle:
                raise BadInput("too-many-clients", f"client {short(record.client_id)} refused: {MAX_CLIENTS} clients, none idle")
            oldest = min(idle, key=lambda c: c.last_data if c.last_data == c.last_data else c.registered_at)
            self.forget_client(oldest.client_id, f"idle for {IDLE_S:g} s, making room for {short(record.client_id)}")
        log.info("client %s (%s) registered from %s", short(record.client_id), short(record.sensor_type), sender)
        self.clients[record.client_id] = ClientState(record.client_id, record.sensor_type, sender, registered_at=arrival_t)

    def forget_client(self, client_id: str, why: str) -> None:
        """Drop a client and its bodies."""
        if self.clients.pop(client_id, None) is not None:
            log.info("client %s dropped: %s", short(client_id), why)
        for key in [k for k in self._table.row if k[0] == client_id]:
            self._table.remove(key)
        self._matrices.pop(client_id, None)

    def _late(self, r: int, t: float, timetag: float | None) -> bool:
        """Whether a frame captured at ``t`` (server clock; ``timetag`` on the client's) is older
        than row ``r``'s. Two frames of one client are ordered by the client's own clock: the
        offset onto the server clock may have dropped between them (a frame with less network
        delay), which would make the newer one look older. The server clock decides when either
        has no timetag, or the client's clock jumped between them (as ``_server_time`` sees it)."""
        stamp = self._table.stamp[r]
        if timetag is not None and abs(timetag - stamp) <= CLOCK_JUMP_S:  # False while stamp is NaN
            return timetag < stamp
        return not t >= self._table.t[r]

    def _server_time(self, client: ClientState, timetag: float | None, arrival_t: float) -> float:
        """A capture time on the server clock. Bundled frames carry the client's capture time;
        the offset between the two clocks is the smallest seen (least network delay), allowed to
        drift slowly."""
        if client.frames == 0 and math.isnan(client.first_arrival):
            client.first_arrival = arrival_t
        since = arrival_t - client.last_arrival  # NaN for the first arrival
        if since > 0:  # False while it is NaN
            client.rate_hz += (min(1.0 / since, 1000.0) - client.rate_hz) * min(1.0, since * 2)
        client.last_arrival = arrival_t
        if timetag is None:
            return arrival_t
        sample = arrival_t - timetag
        if client.offset_s is None or abs(sample - client.offset_s) > CLOCK_JUMP_S:
            client.offset_s = sample  # first frame, or the client's clock jumped
        else:
            # The allowance grows with the time since this client's previous datagram, not per
            # datagram: the six skeletons of one frame allow one frame's drift, not six.
            client.offset_s = min(sample, client.offset_s + CLOCK_DRIFT_ALLOWANCE * (since if since > 0 else 0.0))
        # A client that falls behind (every frame for FALL_BEHIND_S later than the best latency
        # by more than the margin) gets the best latency of that spell as its new offset.
        if sample <= client.offset_s + FALL_BEHIND_MARGIN_S:
            client.behind_since = None
        elif client.behind_since is None:
            client.behind_since, client.behind_min = arrival_t, sample
        else:
            client.behind_min = min(client.behind_min, sample)
            if arrival_t - client.behind_since >= FALL_BEHIND_S:
                client.offset_s, client.behind_since = client.behind_min, None
        return min(timetag + client.offset_s, arrival_t)

    _stashed_monitor: DriftMonitorLike | None = None  # the drift monitor while it is switched off

    @property
    def live_recalibration(self) -> bool:
        """Whether live re-calibration is on (a drift monitor watches the sensors). Setting False
        stashes the drift monitor; True restores it, starting over against the calibration in use
        (or starts one, writing no file, when the core never had one)."""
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

    def set_calibration(self, calibration: CalibrationSet) -> None:
        """Use ``calibration`` from the next ``step`` on (the monitor's Accept); the live
        re-calibration, if any, starts over against it."""
        self.calibration = calibration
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
        users that appeared or were lost since the last step."""
        self.last_step_t = now
        kernel, compiled, table = self._kernel, self.compiled, self._table
        if self._matrices_changed:
            self._refresh_matrices()
        all_keys, all_rows = table.order()
        # The last step's fresh rows, and what the identity needs to test whether its
        # assignment holds, go into the same compiled call (kuatro.fusion.compiled.step_in).
        last = self._selection
        same_rows = last is not None and last[0] == table.version
        layout = self.identity.steady_layout(last[4]) if same_rows and compiled else None  # type: ignore[index]
        # Stale by arrival, not by capture time: frames that come late still see the body
        # (issue 10: half a second of network delay ended every person).
        # The newest frame of each sensor, as it is: carrying views forward by their velocity
        # amplifies tracking noise more than it removes lag (measured on the simulator).
        # One padding row (NaN, confidence 0) at the end, for the empty view slots below.
        # Compiled (and with no drift monitor, which wants the gathered views), the step reads
        # the views from the table as they are; when the identity may be steady, the last
        # step's gather of people and its output (the mirror check's previous) go in too, and a
        # steady step's fusion comes out of the same call.
        from_table = compiled and self.monitor is None
        people = self._people
        fused = None
        if from_table:
            ready = layout is not None and people is not None and people[0] == self.identity.version \
                and people[1] == last[4] and self._last[0] is people[6] and len(self._ones) == len(last[2]) + 1  # type: ignore[index]
            state, pos, conf, hands, centres, steady, fused = kernel.step_fused(
                all_rows, table.t, table.seen_t, table.arrived, table.positions, table.confidence, table.matrix,
                table.hands, now, self.stale_s, max(self.identity.grace_s, 5.0), self._last_state if same_rows else None,
                layout, self.identity.sticky_m, self.identity.match_m,
                *((self._ones, people[5], people[4], self._last[1]) if ready else ()),  # type: ignore[index]
            )  # fmt: skip
        else:
            state, pos, conf, hands, centres, steady = kernel.step_in(
                all_rows, table.t, table.seen_t, table.arrived, table.positions, table.confidence, table.matrix,
                table.hands, now, self.stale_s, max(self.identity.grace_s, 5.0), self._last_state if same_rows else None,
                layout, self.identity.sticky_m, self.identity.match_m, compiled,
            )  # fmt: skip
        self._last_state = state
        keys, rows, selection = self._select(table.version, state, all_keys, all_rows)
        if state.max(initial=0) == 2:  # a body whose client went silent without /lostUser
            for i in np.flatnonzero(state == 2).tolist():
                table.remove(all_keys[i])  # (never fresh: the selection stands)
        n = len(keys)
        if np.isfinite(centres).all():
            new, lost = self.identity.update(now, keys, centres, selection, steady)
        else:
            ok = np.isfinite(centres).all(axis=1)
            new, lost = self.identity.update(now, [k for k, good in zip(keys, ok.tolist()) if good], centres[ok])
        if lost:
            self._flush_previous()
            for pid in lost:
                self._previous_by_id.pop(pid, None)

        # Every person's views in one padded (people, views, 25, 3) array: one mirror check,
        # one fusion, one hand vote for all (issue 10).
        ids, person_keys, views, gather = self._gather(keys, selection)
        people_now = self._people
        assert people_now is not None
        if fused is not None and people_now is people:  # the gather that went in stands
            out_pos, out_conf, out_hands, out_centres = fused
        elif from_table:
            weight = self._ones if len(self._ones) == n + 1 else np.ones(n + 1)  # read only
            self._ones = weight
            out_pos, out_conf, out_hands, out_centres = kernel.fuse_table(
                table.positions, table.confidence, table.matrix, table.hands, rows, weight, gather, views, self._previous_of(ids)
            )  # fmt: skip
        else:
            weight = self._ones if len(self._ones) == n + 1 else np.ones(n + 1)  # read only
            self._ones = weight
            if self.monitor is not None:
                weight = np.ones(n + 1)
                weight[:n] = [self.monitor.weight(k[0]) for k in keys]
            previous = self._previous_of(ids)
            out_pos, out_conf, out_hands, out_centres = kernel.fuse_gathered(pos, conf, weight, hands, gather, views, previous, compiled)
        self.identity.set_centres(ids, out_centres)
        self._last = (people_now[6], out_pos)
        if self.monitor is not None:
            if now - self._last_observe >= self.monitor_every_s:
                self._last_observe = now
                self._observe(person_keys, views, pos[gather], conf[gather], weight[gather])
            for change in self.monitor.poll(now):
                self._matrices.pop(change.client_id, None)
                self._matrices_changed = True
                if self.on_recalibration is not None:
                    self.on_recalibration(change)
        persons = self.identity.persons
        new_users = tuple(pid for pid in new if pid in persons)
        new_centres = tuple(tuple(float(v) for v in persons[pid].centre) for pid in new_users)
        self.stats.frames_out += 1
        if self.smoother is not None:
            out_pos = self.smoother(now, ids, out_pos)
        return SceneFrame(
            t=now, user_ids=ids, positions=out_pos, confidence=out_conf, hands=out_hands,
            new_users=new_users, lost_users=tuple(lost), new_user_centres=new_centres,
        )  # fmt: skip

    def _select(
        self, version: int, state: np.ndarray, all_keys: list[TrackKey], all_rows: np.ndarray
    ) -> tuple[list[TrackKey], np.ndarray, int]:
        """The fresh tracks (``state`` 1): their keys, table rows and a number naming this
        selection, kept while the tracks and which of them are fresh stay the same."""
        mask = state.tobytes()  # (an expired row changes the version too)
        cached = self._selection
        if cached is not None and cached[0] == version and cached[1] == mask:
            return cached[2], cached[3], cached[4]
        fresh = state == 1
        self._selections += 1
        keys = [k for k, f in zip(all_keys, fresh.tolist()) if f]
        rows = np.ascontiguousarray(all_rows[fresh])
        self._selection = (version, mask, keys, rows, self._selections)
        return keys, rows, self._selections

    def _gather(self, keys: list[TrackKey], selection: int) -> tuple[np.ndarray, list[list[TrackKey]], np.ndarray, np.ndarray]:
        """The persons with tracks, by id: ``(people,)`` ids, each one's track keys (sorted),
        ``(people,)`` view counts and ``(people, slots)`` rows of the selection (``len(keys)``,
        the padding row, in empty slots); kept while the identity and the selection stay."""
        identity = self.identity
        cached = self._people
        if cached is not None and cached[0] == identity.version and cached[1] == selection:
            return cached[2], cached[3], cached[4], cached[5]
        people = sorted((p for p in identity.persons.values() if p.tracks), key=lambda p: p.id)
        ids = np.array([p.id for p in people], dtype=np.int64)
        row_of = {k: i for i, k in enumerate(keys)}
        person_keys = [sorted(p.tracks) for p in people]
        views = np.array([len(tk) for tk in person_keys], dtype=np.intp)
        slots = int(views.max()) if len(people) else 1
        gather = np.full((len(people), slots), len(keys), dtype=np.intp)
        for j, tk in enumerate(person_keys):
            gather[j, : len(tk)] = [row_of[k] for k in tk]
        self._people = (identity.version, selection, ids, person_keys, views, gather, tuple(ids.tolist()))
        return ids, person_keys, views, gather

    def _previous_of(self, ids: np.ndarray) -> np.ndarray:
        """The last fused skeleton of each of ``ids`` (NaN for someone new) ``(people, 25, 3)``:
        the last step's output as it is when the people are the same."""
        last_ids, last_pos = self._last
        people = self._people
        if people is not None and people[2] is ids and last_ids is people[6]:
            return last_pos
        if len(ids) == len(last_ids) and tuple(ids.tolist()) == last_ids:
            return last_pos
        self._flush_previous()
        return np.array([self._previous_by_id.get(pid, _NAN_BODY) for pid in ids.tolist()]).reshape(len(ids), N_JOINTS, 3)

    @property
    def _previous(self) -> dict[int, np.ndarray]:
        """Each person's last fused skeleton, by id (what the mirror check and a two-view
        disagreement look back to)."""
        self._flush_previous()
        return self._previous_by_id

    def _flush_previous(self) -> None:
        """Keep the last step's fused skeletons in ``_previous`` (they are held apart from it
        while the people stay the same, to spare a dict update per person and step)."""
        last_ids, last_pos = self._last
        for j, pid in enumerate(last_ids):
            self._previous_by_id[pid] = last_pos[j]
        self._last = ((), last_pos[:0])

    def _observe(
        self, person_keys: list[list[TrackKey]], views: np.ndarray, pos: np.ndarray, conf: np.ndarray, weight: np.ndarray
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
            self.monitor.observe(float(table.t[r]), key[0], table.positions[r].copy(), table.confidence[r].copy(), o_pos[q], o_conf[q])


__all__ = ["FusionCore", "Stats", "Track"]
