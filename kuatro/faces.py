"""The faces of the run that a plugin sees: typed, read-only views of the fusion core, the
network server and the performance.

A view gets them through its ``Show`` (``show.core``, ``show.server``, ``show.performance``);
the lifecycle hooks get a ``ServerFace`` (``server_started(server)``). Each face names all that a
plugin may rely on; anything else on the objects behind it is Kuatro's to change. The faces are
``typing.Protocol``s: the real objects (``FusionCore``, ``FusionServer``, ``Performance``) satisfy
them without naming them, and a test may hand a view any object with these members.

Rules for every face:

- Read them in the host's loop (a view's ``open``/``update``/``play``/``tick``/``close``, a
  hook): the core is not thread-safe. Copy what another thread needs.
- Never write to what they return (arrays, mappings, the calibration): it is the run's own.
  The only writes are the two controls of ``CoreFace`` (``set_calibration``, and setting
  ``live_recalibration``), which the monitor page's buttons use.
- Times: the core's and the server's are on the run's clock (``show.clock``); what the host
  hands a view (``frame.t``, ``tick(t)``, ``event.t``) is show time, which starts at 0
  (``Show.t0`` is the clock's reading at show time 0).

To follow a performance's sections and triggers, subscribe (``PerformanceFace.subscribe``):
the listener is called ``listener(t, event, fields)`` for each event (SPEC.md §5's events:
``section``, ``transition``, ``trigger``, ``note``, ``near-miss``, ...), and the callable that
``subscribe`` returns ends the subscription.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np

    from kuatro.calibration.file import CalibrationSet
    from kuatro.clock import Clock

#: A track's key: (client id, the client's user id).
TrackKey = tuple[str, int]
#: ``(host, port)``.
Address = tuple[str, int]

PerformanceListener = Callable[[float, str, dict[str, Any]], None]
"""Called as ``listener(t, event, fields)``: performance time (seconds), the event's kind
(``section``, ``transition``, ``trigger``, ``note``, ...) and its fields (``section``, ``gesture``,
``phrase``, ``person``, ``position``, ...). It runs in the performance's loop: return quickly."""


# ---------------------------------------------------------------------- the core


class ClientFace(Protocol):
    """One registered sensor client, as the core sees it."""

    @property
    def client_id(self) -> str: ...
    @property
    def sensor_type(self) -> str: ...
    @property
    def sender(self) -> str:
        """``host:port`` it sends from (``local`` for an in-process sensor)."""

    @property
    def last_arrival(self) -> float:
        """Arrival of its latest frame, on the run's clock (NaN before the first)."""

    @property
    def frames(self) -> int:
        """Frames received from it."""

    @property
    def rate_hz(self) -> float:
        """Its frame rate, measured."""


class TrackFace(Protocol):
    """One client's view of one body, in the client's own camera space (a copy)."""

    @property
    def positions(self) -> np.ndarray:
        """``(25, 3)`` metres, NaN where unseen."""

    @property
    def confidence(self) -> np.ndarray:
        """``(25,)`` in [0, 1]."""

    @property
    def t(self) -> float:
        """Capture time on the run's clock."""


class StatsFace(Protocol):
    """The core's counters since it started."""

    @property
    def messages(self) -> int: ...
    @property
    def frames_in(self) -> int:
        """Skeletons accepted."""

    @property
    def late(self) -> int:
        """Skeletons dropped as older than the body's newest."""

    @property
    def frames_out(self) -> int:
        """Scene frames made."""

    @property
    def bad(self) -> Mapping[str, int]:
        """Bad input by kind (``kuatro.errors.BadInput.kind``)."""


class PersonFace(Protocol):
    """A person the identity tracker follows."""

    @property
    def id(self) -> int: ...
    @property
    def centre(self) -> np.ndarray:
        """``(3,)`` the body centre last seen, output frame, metres."""

    @property
    def last_seen(self) -> float: ...


class IdentityFace(Protocol):
    """Who is on stage, as the identity tracker has it."""

    @property
    def persons(self) -> Mapping[int, PersonFace]:
        """Server user id → person, including persons within their grace period."""

    @property
    def grace_s(self) -> float:
        """How long a person is kept through loss of tracking."""


class CoreFace(Protocol):
    """The fusion core (``kuatro.fusion.core.FusionCore``): clients, tracks, people, the
    calibration, counters, and the time of its last step."""

    @property
    def calibration(self) -> CalibrationSet:
        """The calibration in use (do not modify it: ``set_calibration`` replaces it)."""

    @property
    def clients(self) -> Mapping[str, ClientFace]:
        """Every registered client by id."""

    @property
    def tracks(self) -> Mapping[TrackKey, TrackFace]:
        """Every track (one client's view of one body), read as copies."""

    @property
    def identity(self) -> IdentityFace: ...
    @property
    def stats(self) -> StatsFace: ...
    @property
    def last_step_t(self) -> float:
        """The clock time of the last step: "now" for the core's arrivals and tracks (NaN before
        the first step)."""

    @property
    def live_recalibration(self) -> bool:
        """Whether live re-calibration watches the sensors. Setting it is a control: False pauses
        it, True resumes it (starting over against the calibration in use)."""

    @live_recalibration.setter
    def live_recalibration(self, on: bool) -> None: ...

    def set_calibration(self, calibration: CalibrationSet) -> None:
        """Use ``calibration`` from the next step on (a control: the monitor's Accept)."""

    @property
    def recalibration_proposals(self) -> Mapping[str, Any]:
        """The re-calibrations that live re-calibration proposes, by sensor (``recalibrate:
        propose``): each with ``matrix``, ``before_rms_m`` and ``after_rms_m``."""

    def accept_recalibration(self, client_id: str) -> None:
        """Apply the re-calibration proposed for ``client_id`` (a control: the monitor's
        Accept); ``KeyError`` when none is."""


# ---------------------------------------------------------------------- the server


class ViewTargetFace(Protocol):
    """An OSC view the server sends the scene to (SPEC.md §2)."""

    @property
    def address(self) -> Address: ...
    @property
    def sent(self) -> int:
        """Datagrams sent to it."""

    @property
    def dropped(self) -> int:
        """Datagrams it lost (slow or gone)."""

    @property
    def source(self) -> str:
        """How it came: ``config`` (the command line or installation file) or ``registered``."""


class ServerFace(Protocol):
    """The network server (``kuatro.server.server.FusionServer``)."""

    @property
    def address(self) -> Address:
        """Where it listens."""

    @property
    def core(self) -> CoreFace: ...
    @property
    def clock(self) -> Clock:
        """The run's clock."""

    @property
    def views(self) -> Mapping[Address, ViewTargetFace]:
        """The OSC views it sends to, by address."""

    @property
    def datagrams(self) -> int:
        """Datagrams received, good or bad."""


# ---------------------------------------------------------------------- the performance


class SectionFace(Protocol):
    """A section of a piece."""

    @property
    def name(self) -> str: ...


class PieceFace(Protocol):
    """The piece being performed."""

    @property
    def title(self) -> str: ...
    @property
    def sections(self) -> Sequence[SectionFace]:
        """In the order of the score."""

    @property
    def tempo(self) -> float:
        """Beats per minute at the start."""

    @property
    def planned_starts(self) -> Mapping[str, float]:
        """The plan: when each section is expected to begin (seconds), for pieces whose
        choreography is timed by section; else empty."""

    def gestures(self) -> Sequence[object]:
        """Every gesture of the score (each with a ``name``; zones have a ``zone``)."""


class TriggerFace(Protocol):
    """A cue that fired."""

    @property
    def t(self) -> float: ...
    @property
    def section(self) -> str: ...
    @property
    def gesture(self) -> str: ...
    @property
    def phrase(self) -> str: ...
    @property
    def user_id(self) -> int | None: ...
    @property
    def position(self) -> tuple[float, float, float] | None: ...


class StatusFace(Protocol):
    """Where the performance is now (what the live display shows)."""

    @property
    def title(self) -> str: ...
    @property
    def section(self) -> str:
        """The current section's name ("" before the first)."""

    @property
    def section_index(self) -> int: ...
    @property
    def sections(self) -> int: ...
    @property
    def t(self) -> float:
        """Performance time."""

    @property
    def section_t(self) -> float:
        """Time in the current section."""

    @property
    def people(self) -> int: ...
    @property
    def notes(self) -> int: ...
    @property
    def triggers(self) -> Sequence[TriggerFace]:
        """The last few cues that fired, oldest first."""

    @property
    def ended(self) -> str:
        """Why it ended, or ""."""


class PerformanceFace(Protocol):
    """The performance under ``kuatro perform`` (``kuatro.piece.performance.Performance``)."""

    @property
    def piece(self) -> PieceFace: ...
    @property
    def section(self) -> SectionFace | None:
        """The section being played (None before the first)."""

    @property
    def status(self) -> StatusFace: ...
    @property
    def played(self) -> Sequence[tuple[str, float, str]]:
        """The sections so far: (name, performance time it began, how it ended or "")."""

    def subscribe(self, listener: PerformanceListener) -> Callable[[], None]:
        """Call ``listener(t, event, fields)`` for every event of the performance from now on;
        returns the callable that ends the subscription (calling it again does nothing). A view
        subscribes in ``open`` and ends it in ``close``."""


__all__ = [
    "Address",
    "ClientFace",
    "CoreFace",
    "IdentityFace",
    "PerformanceFace",
    "PerformanceListener",
    "PersonFace",
    "PieceFace",
    "SectionFace",
    "ServerFace",
    "StatsFace",
    "StatusFace",
    "TrackFace",
    "TrackKey",
    "TriggerFace",
    "ViewTargetFace",
]
