"""The hooks that Kuatro plugins implement. Each docstring is the hook's contract.

Registration hooks run once at start-up; no hook runs per frame (the fusion loop calls the
registered objects' methods directly). The lifecycle hooks are handed typed, read-only faces of
the run (``kuatro.faces``): what they name is what a plugin may rely on.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    import argparse

    from kuatro.faces import ServerFace

hookspec = pluggy.HookspecMarker("kuatro")


@hookspec
def register_sensors(register: Callable[[type], None]) -> None:
    """Register sensor plugins.

    :param register: call with each ``kuatro.sensor.Sensor`` subclass; its ``name`` is the
        SPEC name (``kuatro client --sensor NAME[:ARGUMENT]``).
    """


@hookspec
def register_calibrations(register: Callable[[type], None]) -> None:
    """Register calibration methods.

    :param register: call with each ``kuatro.calibration.Calibration`` subclass; its ``name`` is
        the method name (``kuatro calibrate --method NAME``).
    """


@hookspec
def register_views(register: Callable[[type], None]) -> None:
    """Register view plugins.

    :param register: call with each ``kuatro.view.View`` subclass; its ``name`` is the name used
        in installation files and ``--view``-style options.
    """


@hookspec
def register_pieces(register: Callable[[str, str | Path], None]) -> None:
    """Register pieces for ``kuatro perform NAME``.

    :param register: call as ``register(name, path)`` with the path of the piece script.
    """


@hookspec
def register_commands(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add subcommands to the ``kuatro`` command line.

    :param subparsers: an ``argparse`` sub-parser collection; add a parser and give it a handler
        with ``parser.set_defaults(handler=FUNC)``, where ``FUNC(args, plugins) -> int`` returns
        the exit status and raises ``KuatroError`` for errors that the user can fix.
    """


@hookspec
def server_started(server: ServerFace) -> None:
    """Called once when a fusion server is listening (under ``kuatro server``, and ``kuatro
    perform --listen``), after its views are open.

    :param server: the running server, as a ``kuatro.faces.ServerFace``: its ``address``, its
        OSC ``views``, its ``core`` (a ``CoreFace``), its ``clock``. Read it; do not block, and
        keep no reference that outlives ``server_stopped``.
    """


@hookspec
def server_stopped(server: ServerFace) -> None:
    """Called once when a fusion server shuts down, after its views are closed.

    :param server: the server that stopped (the same ``ServerFace``); its counters are final.
    """


@hookspec
def calibration_changed(client_id: str, before_rms_m: float, after_rms_m: float, path: str | Path | None) -> None:
    """Called when live re-calibration replaces a sensor's matrix.

    :param client_id: the sensor that was re-calibrated.
    :param before_rms_m: its residual against the fused skeletons before, metres.
    :param after_rms_m: its residual after, metres.
    :param path: where the new calibration file was written (before this is called), or
        ``None`` when it was not written (live re-calibration with no calibration file).
    """
