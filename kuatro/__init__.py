"""Kuatro: interactive music installations driven by full-body motion capture.

``import kuatro`` is the whole public face for plugin authors::

    import kuatro

    class Lights(kuatro.View):
        name = "lights"
        def _update(self, frame: kuatro.SceneFrame) -> None: ...

    @kuatro.hookimpl
    def register_views(register):
        register(Lights)

The names are loaded on first use, so ``import kuatro`` stays cheap and plugin modules may
import it while Kuatro itself is still starting.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

import pluggy

__version__ = "0.1.0"

hookimpl = pluggy.HookimplMarker("kuatro")
"""Decorate a plugin's hook implementations with this (``@kuatro.hookimpl``)."""

# public name -> the module that defines it
_EXPORTS: dict[str, str] = {
    # plugin base classes and what flows through them
    "View": "kuatro.view",
    "ViewHost": "kuatro.viewhost",
    "Show": "kuatro.view",
    # the typed, read-only faces of the run that a view and a hook read (kuatro.faces)
    "CoreFace": "kuatro.faces",
    "ServerFace": "kuatro.faces",
    "PerformanceFace": "kuatro.faces",
    "PerformanceListener": "kuatro.faces",
    "ClientFace": "kuatro.faces",
    "TrackFace": "kuatro.faces",
    "StatsFace": "kuatro.faces",
    "IdentityFace": "kuatro.faces",
    "PersonFace": "kuatro.faces",
    "ViewTargetFace": "kuatro.faces",
    "PieceFace": "kuatro.faces",
    "SectionFace": "kuatro.faces",
    "StatusFace": "kuatro.faces",
    "TriggerFace": "kuatro.faces",
    "Sensor": "kuatro.sensor",
    "BodyFrame": "kuatro.bodyframe",
    "Capture": "kuatro.wire.client",
    "Calibration": "kuatro.calibration.base",
    "CalibrationResult": "kuatro.calibration.base",
    "PointPairs": "kuatro.calibration.base",
    "SceneFrame": "kuatro.scene",
    "NoteEvent": "kuatro.sound",
    "ControlEvent": "kuatro.sound",
    "SoundEvent": "kuatro.sound",
    # skeletons and time
    "JOINTS": "kuatro.skeleton",
    "JOINT_INDEX": "kuatro.skeleton",
    "N_JOINTS": "kuatro.skeleton",
    "TRUNK": "kuatro.skeleton",
    "HandState": "kuatro.skeleton",
    "Clock": "kuatro.clock",
    "RealClock": "kuatro.clock",
    "VirtualClock": "kuatro.clock",
    # errors
    "KuatroError": "kuatro.errors",
    "ConfigError": "kuatro.errors",
    "PluginError": "kuatro.errors",
    "CalibrationError": "kuatro.errors",
    "TakeError": "kuatro.errors",
    "SensorUnavailable": "kuatro.errors",
    "PieceError": "kuatro.errors",
    "BadInput": "kuatro.errors",
    # what a view needs to send OSC over UDP
    "encode_message": "kuatro.wire.osc",
    "encode_typed": "kuatro.wire.osc",
    "encode_bundle": "kuatro.wire.osc",
    "decode_packet": "kuatro.wire.osc",
    "parse_address": "kuatro.wire.address",
    "UdpSender": "kuatro.wire.udp",
}

__all__ = ["hookimpl", "__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'kuatro' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next lookup is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:
    from kuatro.bodyframe import BodyFrame
    from kuatro.calibration.base import Calibration, CalibrationResult, PointPairs
    from kuatro.clock import Clock, RealClock, VirtualClock
    from kuatro.errors import (
        BadInput,
        CalibrationError,
        ConfigError,
        KuatroError,
        PieceError,
        PluginError,
        SensorUnavailable,
        TakeError,
    )
    from kuatro.faces import (
        ClientFace,
        CoreFace,
        IdentityFace,
        PerformanceFace,
        PerformanceListener,
        PersonFace,
        PieceFace,
        SectionFace,
        ServerFace,
        StatsFace,
        StatusFace,
        TrackFace,
        TriggerFace,
        ViewTargetFace,
    )
    from kuatro.scene import SceneFrame
    from kuatro.sensor import Sensor
    from kuatro.skeleton import JOINT_INDEX, JOINTS, N_JOINTS, TRUNK, HandState
    from kuatro.sound import ControlEvent, NoteEvent, SoundEvent
    from kuatro.view import Show, View
    from kuatro.viewhost import ViewHost
    from kuatro.wire.address import parse_address
    from kuatro.wire.client import Capture
    from kuatro.wire.osc import decode_packet, encode_bundle, encode_message, encode_typed
    from kuatro.wire.udp import UdpSender
