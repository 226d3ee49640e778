"""What ``kuatro server`` and ``kuatro perform`` share: views from ``--view`` and ``views:``
(SPEC.md §5), and the fusion core with live re-calibration reported through the hooks."""

from __future__ import annotations

import difflib
import logging
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, Future
from pathlib import Path
from typing import Any

from kuatro.calibration.file import CalibrationSet
from kuatro.errors import ConfigError, KuatroError
from kuatro.fusion.core import FusionCore
from kuatro.fusion.identity import REENTER_S
from kuatro.registry import Plugins
from kuatro.server.installation import PluginSpec
from kuatro.support.validate import destination, host_port
from kuatro.view import View
from kuatro.wire.address import Address

log = logging.getLogger("kuatro.server.server")


def parse_view_option(text: str, plugins: Plugins) -> tuple[type[View], str | None] | Address:
    """``--view NAME[:ARGUMENT]`` → ``(view class, argument)``; a plain ``HOST:PORT`` (or
    ``PORT``), which names no view plugin, → that address (the §2 OSC stream)."""
    name, sep, argument = text.partition(":")
    if name in plugins.views:
        return plugins.views[name], (argument or None) if sep else None
    try:
        host_port(text, "--view")
    except ConfigError as e:
        if "out of range" in str(e):  # an address, with a port 0 or past 65535
            raise
        known = ", ".join(sorted(plugins.views)) or "none"
        close = difflib.get_close_matches(name, sorted(plugins.views), n=1)
        if close:
            raise ConfigError(
                f"--view {text!r}: no view named {name!r} (did you mean {close[0]!r}?); installed: {known}"
            ) from None
        raise ConfigError(
            f"--view {text!r}: expected NAME[:ARGUMENT] with an installed view ({known}) or HOST:PORT"
        ) from None
    return destination(text, "--view")


def views_from_options(texts: Iterable[str], plugins: Plugins) -> tuple[list[View], list[Address]]:
    """The view plugins and the plain OSC addresses that ``--view`` options name."""
    views: list[View] = []
    addresses: list[Address] = []
    for text in texts:
        parsed = parse_view_option(text, plugins)
        if isinstance(parsed[0], str):
            addresses.append(parsed)  # type: ignore[arg-type]
            continue
        cls, argument = parsed  # type: ignore[misc]
        try:
            views.append(cls(argument))
        except KuatroError as e:
            raise ConfigError(f"--view {text}: {e}") from e
    return views, addresses


def views_from_specs(specs: Iterable[PluginSpec], plugins: Plugins) -> list[View]:
    """The view plugins of an installation file's ``views:`` list; errors name file:line."""
    views = []
    for spec in specs:
        try:
            cls = plugins.view(spec.name)
        except KuatroError as e:
            raise ConfigError(f"{spec.where}: {e}") from e
        views.append(spec.build(cls))
    return views


def with_mappings(inst: Any, views: list[View], plugins: Plugins, *, add_midi: bool = True) -> Any:
    """The installation's ``mappings:`` (SPEC §12) as a ``MappingView`` appended to ``views``
    (the caller sets its ``emit`` to the host's ``play``), or None. cc/bend mappings with no
    ``midi`` view get one (its default port, as under ``perform``) when ``add_midi``.

    :raises ConfigError: a kind of mapping with no view to go to (dmx, osc).
    """
    from kuatro.piece.mappings import mapping_view

    specs = getattr(inst, "mappings", None) or []
    if not specs:
        return None
    mapper = mapping_view(specs, views)
    if mapper is None:
        return None
    if add_midi and mapper.kinds() & {"midi", "bend", "aftertouch"} and not any(v.name == "midi" for v in views):
        log.info("mappings: cc/bend go to a midi view with its default port (name one: --view midi:PORT)")
        views.append(plugins.view("midi")())
    views.insert(0, mapper)  # first: its changes reach the other views in the same step
    return mapper


def monitor_views(args: Any, plugins: Plugins, inst: Any = None) -> list[View]:
    """The monitor (docs/spec.md §8) that ``--monitor [HOST:]PORT`` asks for, with the installation's key
    (SPEC §9: ``--key`` or ``key:`` in the installation file), or nothing."""
    address = getattr(args, "monitor", None)
    if not address:
        return []
    key = getattr(args, "key", None) or getattr(inst, "key", None)
    try:
        return [plugins.view("monitor")(argument=address, options={"key": key} if key else None)]
    except KuatroError as e:
        raise ConfigError(f"--monitor {address}: {e}") from e


def add_monitor_option(parser: Any) -> None:
    parser.add_argument(
        "--monitor",
        metavar="[HOST:]PORT",
        help="serve the monitor page (docs/spec.md §8) at http://HOST:PORT/ (host 127.0.0.1 unless given; "
        "beyond loopback it needs the installation's key)",
    )


def build_core(
    calibration: CalibrationSet,
    plugins: Plugins,
    *,
    calibration_path: str | Path | None = None,
    recalibrate: str = "propose",
    **options: Any,
) -> FusionCore:
    """A fusion core. With a calibration file of more than one sensor and ``recalibrate`` other
    than ``"off"``, live re-calibration (paper §3.4) watches: a bumped sensor is noticed and
    weighted down, and a refit from recent data is proposed (``"propose"``: logged and shown on
    the monitor, nothing changes until it is accepted) or applied (``"on"``: the file rewritten
    atomically, the previous one kept beside it, ``calibration_changed`` fired). With a
    calibration file the drift monitor is there but switched off otherwise, for the monitor
    page's switch (``core.live_recalibration``) to turn on; it then proposes unless ``"on"``."""
    monitor = None
    if calibration_path:
        from kuatro.calibration.live import DriftMonitor

        # Refits run on a worker thread: the step never waits for one (issue 10).
        mode = "on" if recalibrate == "on" else "propose"
        monitor = DriftMonitor(calibration, save_path=calibration_path, executor=_WorkerOnFirstFit(), mode=mode)

    def recalibrated(change: Any) -> None:
        log.warning(
            "sensor %s moved: re-calibrated, residual %.1f cm → %.1f cm; saved %s",
            change.client_id,
            change.before_rms_m * 100,
            change.after_rms_m * 100,
            calibration_path,
        )
        plugins.pm.hook.calibration_changed(
            client_id=change.client_id,
            before_rms_m=change.before_rms_m,
            after_rms_m=change.after_rms_m,
            path=calibration_path,
        )

    # A performer who steps out for a moment comes back as herself (issue 19): the installation
    # file's reenter_s, 10 s unless it says otherwise.
    options.setdefault("reenter_s", REENTER_S)
    core = FusionCore(calibration, monitor=monitor, on_recalibration=recalibrated, **options)
    core.live_recalibration = bool(calibration_path and recalibrate != "off" and len(calibration.sensors) > 1)
    return core


class _WorkerOnFirstFit(Executor):
    """``kuatro.calibration.live.worker_thread()``, made when the first fit is submitted: a run
    whose live re-calibration stays off starts no thread and keeps the interpreter's switch
    interval."""

    def __init__(self) -> None:
        self._worker: Executor | None = None

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        if self._worker is None:
            from kuatro.calibration.live import worker_thread

            self._worker = worker_thread()
        return self._worker.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if self._worker is not None:
            self._worker.shutdown(wait, cancel_futures=cancel_futures)


__all__ = [
    "add_monitor_option",
    "build_core",
    "monitor_views",
    "parse_view_option",
    "views_from_options",
    "views_from_specs",
    "with_mappings",
]
