"""The monitor's state (SPEC.md §8): one JSON-ready snapshot of the run, built in the loop
thread from the fusion core, the network server and the performance, then handed to the HTTP
thread as an immutable value (nobody changes a snapshot after it is built).

Coordinates are the output frame (the calibration's stage when it has one: x right, y up, z
towards the back; else the reference sensor's camera space), metres, rounded to millimetres;
a joint that is not seen is ``null``.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from kuatro.music.pitch import pitch_name
from kuatro.plugins.views.monitor.recent import RecentTracks, loss_fraction
from kuatro.scene import SceneFrame
from kuatro.skeleton import BONES, JOINTS

if TYPE_CHECKING:
    from kuatro.faces import PerformanceFace, PieceFace
    from kuatro.view import Show

RECEIVING_S = 1.0  # SPEC §8: a frame within the last second


def client_state(age_s: float, gone_s: float) -> str:
    """``receiving`` (a frame within the last second), ``silent`` or ``gone`` (SPEC §8)."""
    if not math.isfinite(age_s) or age_s >= gone_s:
        return "gone"
    return "receiving" if age_s <= RECEIVING_S else "silent"


def _num(x: Any, digits: int = 4) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return round(v, digits) if math.isfinite(v) else None


def joints_json(positions: np.ndarray, confidence: np.ndarray) -> list[Any]:
    """``(n, 25, 3)`` → nested lists in metres (mm precision), ``null`` for unseen joints."""
    p = np.asarray(positions, dtype=np.float64)
    ok = np.isfinite(p).all(axis=-1) & (np.asarray(confidence) > 0)
    out = np.round(np.where(ok[..., None], p, 0.0), 3).astype(object)
    out[~ok] = None
    return out.tolist()


class WarningLog(logging.Handler):
    """Keeps the last ``size`` warnings (and errors) of the ``kuatro`` loggers for the page."""

    def __init__(self, size: int = 50) -> None:
        super().__init__(level=logging.WARNING)
        self.records: deque[dict[str, Any]] = deque(maxlen=size)
        self._lock = threading.Lock()

    def emit(self, record: logging.LogRecord) -> None:
        try:
            entry = {
                "t": record.created,
                "level": record.levelname.lower(),
                "name": record.name,
                "message": record.getMessage()[:500],
            }
        except Exception:  # a bad format string in someone's log call must not break logging
            return
        with self._lock:
            self.records.append(entry)

    def entries(self) -> list[dict[str, Any]]:
        with self._lock:
            return list(self.records)


def zones_of(piece: PieceFace | None) -> list[dict[str, Any]]:
    """The piece's zones (``inside`` gestures, however deeply composed), once each."""
    seen: list[Any] = []
    stack: list[Any] = list(piece.gestures()) if piece is not None else []
    names: dict[int, str] = {}
    while stack:
        g = stack.pop()
        zone = getattr(g, "zone", None)
        if zone is not None and all(zone is not z for z in seen):
            seen.append(zone)
            names[id(zone)] = getattr(g, "name", "")
        children = getattr(g, "children", None)
        if callable(children):
            stack.extend(children())
    out: list[dict[str, Any]] = []
    for z in seen:  # by shape (kuatro.piece.zones: Box, Cylinder), not by class: no layer above
        if hasattr(z, "low") and hasattr(z, "high"):
            out.append(
                {
                    "kind": "box",
                    "name": names[id(z)],
                    "low": np.round(np.asarray(z.low, float), 3).tolist(),
                    "high": np.round(np.asarray(z.high, float), 3).tolist(),
                }
            )
        elif all(hasattr(z, a) for a in ("centre", "radius", "bottom", "top")):
            out.append(
                {
                    "kind": "cylinder",
                    "name": names[id(z)],
                    "centre": [round(float(v), 3) for v in z.centre],
                    "radius": round(float(z.radius), 3),
                    "bottom": float(z.bottom),
                    "top": float(z.top),
                }
            )
    return out


def speakers_of(views: Iterable[Any]) -> list[dict[str, Any]]:
    """Speakers of the first view with a ``layout`` (a spatial view): ``layout.speakers`` as
    objects or mappings with a name and a position, or ``layout.positions`` (+ ``names``)."""
    for view in views:
        layout = getattr(view, "layout", None)
        if layout is None:
            continue
        out = []
        items = getattr(layout, "speakers", None)
        if items is not None:
            for i, s in enumerate(items):
                name = s.get("name") if isinstance(s, dict) else getattr(s, "name", None)
                pos = s.get("position") if isinstance(s, dict) else getattr(s, "position", None)
                out.append((name or f"S{i + 1}", pos))
        else:
            positions = getattr(layout, "positions", layout)
            names = list(getattr(layout, "names", []) or [])
            for i, pos in enumerate(np.asarray(positions, dtype=float).reshape(-1, 3)):
                out.append((names[i] if i < len(names) else f"S{i + 1}", pos))
        speakers = []
        for name, pos in out:
            p = np.asarray(pos, dtype=float).reshape(-1)
            if p.shape == (3,) and np.isfinite(p).all():
                speakers.append({"name": str(name), "position": p.round(3).tolist()})
        return speakers
    return []


def sound_sources_of(views: Iterable[Any]) -> list[dict[str, Any]]:
    """Where a spatial view places its sources now (people and notes): from the first view
    with a ``layout`` and a ``snapshot()``."""
    for view in views:
        if getattr(view, "layout", None) is None or not callable(getattr(view, "snapshot", None)):
            continue
        out = []
        for src in view.snapshot().get("sources", []):
            p = np.asarray(src.get("position", ()), dtype=float).reshape(-1)
            if p.shape == (3,) and np.isfinite(p).all():
                out.append(
                    {
                        "object": int(src.get("object", 0)),
                        "kind": str(src.get("kind", "")),
                        "position": p.round(3).tolist(),
                    }
                )
        return out
    return []


def destination_of(view: Any) -> str | None:
    """Where an in-process view sends what it makes, in words (the MIDI port or file, the
    sound output, an OSC target), or None when it does not say."""
    name = getattr(view, "name", "")
    if name == "midi":
        port, file = getattr(view, "port_description", ""), getattr(view, "file", None)
        parts = [p for p in (port, f"file {file}" if file is not None else "") if p]
        return " and ".join(parts) or None
    if name == "sound":
        line = getattr(view, "description_line", "")
        return line.removeprefix("sound: ") or None
    target = getattr(view, "target", None)
    if isinstance(target, tuple) and len(target) >= 2:
        return f"OSC to {target[0]}:{target[1]}"
    return None


def residual_words(method: str | None, before_same_data: float | None) -> dict[str, Any]:
    """What the residual column should say beside its number: a simulated sensor's calibration
    is its scene's truth ("exact (simulated)", not a measured 0 mm), and after a calibration from
    live data, the residual the calibration before had on the same data."""
    out: dict[str, Any] = {}
    if method == "truth":
        out["rms_note"] = "exact (simulated)"
    if before_same_data is not None:
        out["rms_before_m"] = before_same_data
    return out


def build_state(
    *,
    now: float,
    show: Show,
    frame: SceneFrame | None,
    recent: RecentTracks,
    warnings: WarningLog | None,
    gone_s: float,
    calibration: dict[str, Any],
    notes: Iterable[Any] = (),
    static: dict[str, Any] | None = None,
    timeline: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The snapshot of SPEC §8 and what the page draws. Reads the core; call it in the loop.
    ``timeline``: the performance against its plan (``monitor.timeline``), None without one."""
    core = show.core
    state: dict[str, Any] = {"t": _num(now, 3)}
    clients: list[dict[str, Any]] = []
    sensors: list[dict[str, Any]] = []
    bad: dict[str, int] = {}
    saved = (calibration or {}).get("saved") or {}
    before = {s["id"]: s.get("before_rms_m") for s in saved.get("sensors", ()) if not s.get("reference")}
    if core is not None:
        cal = core.calibration
        for cid, c in core.clients.items():
            age = now - c.last_arrival if math.isfinite(c.last_arrival) else math.inf
            st = client_state(age, gone_s)
            times = recent.times(cid, now - 2.0)
            # Frames with a body, per second; a client that sees nobody still sends: its rate.
            fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 and times[-1] > times[0] else c.rate_hz
            entry = cal.sensors.get(cid)
            origin = cal.output_matrix(cid)[:3, 3]
            clients.append(
                {
                    "id": cid,
                    "type": c.sensor_type,
                    "state": st,
                    "fps": _num(fps if st == "receiving" else 0.0, 1),
                    "last_frame_age_s": _num(age, 3),
                    "rms_m": _num(entry.rms_m if entry else None, 5),
                    "method": entry.method if entry else None,
                    "frames": c.frames,
                    "sender": c.sender,
                    "loss": _num(loss_fraction(recent.times(cid, now - 5.0)), 3),
                    "reference": cid == cal.reference,
                    "calibrated": entry is not None,
                    "origin": np.round(origin, 3).tolist(),
                    **residual_words(entry.method if entry else None, before.get(cid)),
                }
            )
        keys = [k for k, tr in core.tracks.items() if now - tr.t <= 0.5]
        if keys:
            raw = np.array([core.tracks[k].positions for k in keys])
            conf = np.array([core.tracks[k].confidence for k in keys])
            m = np.array([cal.output_matrix(k[0]) for k in keys])
            pos = np.einsum("nij,nkj->nki", m[:, :3, :3], raw) + m[:, None, :3, 3]
            for k, joints in zip(keys, joints_json(pos, conf)):
                sensors.append({"client": k[0], "user": int(k[1]), "joints": joints})
        bad = dict(core.stats.bad)
        state["messages"] = core.stats.messages
        state["frames_out"] = core.stats.frames_out
    state["clients"] = clients
    people: list[dict[str, Any]] = []
    fused: list[dict[str, Any]] = []
    if frame is not None and len(frame.user_ids):
        joints = joints_json(frame.positions, frame.confidence)
        persons = core.identity.persons if core is not None else {}
        for i, pid in enumerate(frame.user_ids.tolist()):
            person = persons.get(pid)
            if person is not None:  # the core keeps each person's body centre
                centre = np.asarray(person.centre, dtype=float)
            else:
                from kuatro.skeleton import body_centre

                centre = body_centre(frame.positions[i], frame.confidence[i])
            position = np.round(centre, 3).tolist() if np.isfinite(centre).all() else None
            people.append({"id": int(pid), "position": position})
            fused.append({"id": int(pid), "joints": joints[i]})
    state["people"] = people
    state["left_to_right"] = left_to_right(people)
    server = show.server
    views: list[dict[str, Any]] = []
    if server is not None:
        for target in list(server.views.values()):
            host, port = target.address[:2]
            views.append(
                {
                    "address": f"{host}:{port}",
                    "sent": target.sent,
                    "dropped": target.dropped,
                    "source": getattr(target, "source", ""),
                }
            )
    # The views in this process too (the page lists them), with where each one sends.
    in_process = [v for v in list(show.views) if getattr(v, "name", "") != "monitor"]
    for v in in_process:
        views.append(
            {
                "address": "in-process",
                "name": getattr(v, "name", type(v).__name__),
                "sent": None,
                "dropped": None,
                "destination": destination_of(v),
            }
        )
    state["views"] = views
    state["plugins"] = [
        {"name": getattr(v, "name", type(v).__name__), "destination": destination_of(v)} for v in list(show.views)
    ]
    state["calibration"] = calibration
    state["piece"] = piece_state(show.performance, notes)
    state["timeline"] = timeline
    state["skeletons"] = {"fused": fused, "sensors": sensors}
    state["sound_sources"] = sound_sources_of(list(show.views))
    state["bad"] = bad
    state["log"] = warnings.entries() if warnings is not None else []
    online = sum(1 for c in clients if c["state"] == "receiving")
    state["headline"] = {"online": online, "registered": len(clients), "people": len(people)}
    state.update(static or {})
    return state


def left_to_right(people: list[dict[str, Any]]) -> list[int]:
    """The people's ids left to right as the audience sees them (larger x first: the stage
    frame's +x is the audience's left), the order people who appear together are numbered in
    (``kuatro.fusion.identity``) and the one the terminal display shows; ties keep the frame's
    order, and a person without a position is left out."""
    placed = [(-float(p["position"][0]), k, int(p["id"])) for k, p in enumerate(people) if p["position"] is not None]
    return [pid for _, _, pid in sorted(placed)]


def piece_state(performance: PerformanceFace | None, notes: Iterable[Any] = ()) -> dict[str, Any] | None:
    """``{"title", "section", "t", ...}`` under ``kuatro perform``, else None."""
    if performance is None:
        return None
    status = performance.status
    triggers = [
        {"t": _num(tr.t, 2), "section": tr.section, "gesture": tr.gesture, "phrase": tr.phrase, "user": tr.user_id}
        for tr in list(status.triggers)
    ]
    return {
        "title": status.title,
        "section": status.section or None,
        "t": _num(status.t, 2),
        "section_index": status.section_index,
        "sections": status.sections,
        "section_t": _num(status.section_t, 2),
        "notes": status.notes,
        "ended": status.ended or None,
        "triggers": triggers[::-1],
        "last_notes": [
            {"t": _num(n.t, 2), "pitch": n.pitch, "name": pitch_name(n.pitch), "velocity": n.velocity}
            for n in list(notes)
        ][::-1],
    }


def static_state(show: Show) -> dict[str, Any]:
    """What changes rarely (recomputed on open and after a calibration change): the skeleton's
    bones, the stage's speakers and zones, whether there is a floor."""
    core = show.core
    performance = show.performance
    piece = performance.piece if performance is not None else None
    return {
        "bones": [list(b) for b in BONES],
        "joint_names": list(JOINTS),
        "stage": {
            "floor": bool(core is not None and core.calibration.stage is not None),
            "speakers": speakers_of(show.views),
            "zones": zones_of(piece),
        },
    }
