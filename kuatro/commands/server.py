"""``kuatro server``: the fusion server alone."""

from __future__ import annotations

import argparse
import gc
import logging
import signal
import sys
import threading
from typing import Any

from kuatro import hookimpl
from kuatro.calibration.file import CalibrationSet, load_calibration
from kuatro.calibration.live import RECALIBRATE_MODES
from kuatro.clock import RealClock
from kuatro.commands.hosting import (
    add_monitor_option,
    build_core,
    monitor_views,
    views_from_options,
    views_from_specs,
    with_mappings,
)
from kuatro.errors import ConfigError
from kuatro.fusion.core import FusionCore
from kuatro.registry import Plugins
from kuatro.server.installation import Installation, load_installation
from kuatro.server.pipeline import Pipeline
from kuatro.server.server import FusionServer
from kuatro.server.trust import IdBlocks
from kuatro.support.validate import destination, host_port, installation_key, positive_arg
from kuatro.viewhost import Show, ViewHost
from kuatro.wire.peers import DEFAULT_MAX_BODIES

log = logging.getLogger("kuatro.server.server")


def build_server(args: argparse.Namespace, plugins: Plugins) -> tuple[FusionServer, list[Any]]:
    """The server and the in-process sensors that the installation file and options describe
    (command-line options override the file)."""
    inst = load_installation(args.config) if args.config else Installation()
    listen = host_port(args.listen or inst.listen or "127.0.0.1:7000", "--listen", listen=True)
    cal_path = args.calibration or inst.calibration
    calibration = load_calibration(cal_path) if cal_path else CalibrationSet()
    grace_s = args.grace if args.grace is not None else (inst.grace_s or 1.0)
    # Ids that never repeat across restarts: kept beside the calibration file when there is one,
    # else they start at 0 (kuatro.server.trust.IdBlocks says why).
    ids = IdBlocks(f"{cal_path}.ids" if cal_path else None)
    max_bodies = {
        cls.sensor_type or name: getattr(cls, "max_bodies", DEFAULT_MAX_BODIES) for name, cls in plugins.sensors.items()
    }
    recalibrate = args.recalibrate or inst.recalibrate
    core = build_core(
        calibration,
        plugins,
        calibration_path=cal_path,
        recalibrate=recalibrate,
        grace_s=grace_s,
        smoothing=inst.smoothing,
        first_id=ids.first(),
        reserve_ids=ids.reserve,
        max_bodies=max_bodies,
        # The compiled step loads while the server already serves (``CompiledLater``).
        compiled=False,
        **({} if inst.reenter_s is None else {"reenter_s": inst.reenter_s}),
        **({} if inst.one_instant else {"instant": None}),
    )
    named, addresses = views_from_options(args.view, plugins)
    views = [*views_from_specs(inst.views, plugins), *named, *monitor_views(args, plugins, inst)]
    mapper = with_mappings(inst, views, plugins)
    host = ViewHost(
        views,
        strict=args.debug,
        show=Show(calibration_path=str(cal_path) if cal_path else None, hook=plugins.pm.hook),
    )
    if mapper is not None:
        mapper.emit = host.play
    sensors = []
    for i, spec in enumerate(inst.sensors):
        try:
            cls = plugins.sensor(spec.name)
        except Exception as e:
            raise ConfigError(f"{spec.where}: {e}") from e
        sensors.append(spec.build(cls, client_id=spec.options.pop("client_id", None) or f"{spec.name}{i}"))
    targets = [destination(v, "view_targets") for v in inst.view_targets] + addresses
    server = FusionServer(
        core,
        listen,
        views=targets,
        host=host,
        hook=plugins.pm.hook,
        max_output_hz=inst.max_output_hz or 1000.0,
        allowed_networks=inst.allowed_networks,
        view_bundles=inst.view_bundles,
        view_registration=inst.view_registration,
        key=installation_key(getattr(args, "key", None)) or inst.key,
        views_path=f"{cal_path}.views" if cal_path else None,  # views registered with the key, like the ids
    )
    return server, sensors


class CompiledLater:
    """The compiled fusion step (Numba), loaded on a thread of its own while the server already
    serves with the numpy step, which gives the same results; swapped in between two steps
    (call it after each step). Loading it took half a second of every restart with the port
    closed, and compiling it at the first start after an install about 30 s (issue 18: a
    restart must lose at most 3 s of output); the port is open and the show on meanwhile.

    The loading thread holds the interpreter lock much of the time: while it runs, the thread
    switch interval is 0.5 ms (as a re-calibration fit's), so that the serving thread waits that
    long at most for it, and the interval is put back once the step is swapped in."""

    SWITCH_S = 0.0005

    def __init__(self, core: FusionCore) -> None:
        self.core = core
        self.kernel: Any = None
        self.done = False
        self._ready = threading.Event()
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch, self.SWITCH_S))
        self._thread = threading.Thread(target=self._load, name="kuatro-kernel", daemon=True)
        self._thread.start()

    def _load(self) -> None:
        try:
            from kuatro.fusion.compiled import AVAILABLE, CompiledKernel

            if AVAILABLE:
                self.kernel = CompiledKernel()
        except Exception:  # the numpy step serves on: slower, the same results
            log.exception("the compiled fusion step failed to load; the numpy step serves on")
        finally:
            self._ready.set()

    def __call__(self, frame: Any = None) -> None:
        """Between two steps: the compiled step from now on, once it is ready."""
        if self.done or not self._ready.is_set():
            return
        self.done = True
        # Put back, unless a re-calibration worker came meanwhile: it wants the short interval too.
        if not any(t.name.startswith("kuatro-refit") for t in threading.enumerate()):
            sys.setswitchinterval(self._switch)
        kernel = self.kernel
        if kernel is None:
            return
        self.core.use_kernel(kernel)
        gc.freeze()  # what the load made lives as long as the server, as the start-up's does
        log.debug("the compiled fusion step is in use")

    def wait(self, timeout: float | None = None) -> None:
        """Until the compiled step is ready, then swap it in (tests; a run that steps never needs it)."""
        self._ready.wait(timeout)
        self()


def _describe_view(view: Any) -> str:
    """``osc 127.0.0.1:9000``, ``handspan``: a hosted view as the start line names it."""
    address = getattr(view, "address", None) or getattr(view, "target", None)
    if isinstance(address, tuple) and len(address) == 2:
        return f"{view.name} {address[0]}:{address[1]}"
    return view.name


def run(args: argparse.Namespace, plugins: Plugins) -> int:
    server, sensors = build_server(args, plugins)
    host, port = server.address
    named = [_describe_view(v) for v in server.host.views if v.name != "mappings"] if server.host is not None else []
    targets = [f"{h}:{p}" for h, p in server.views]
    log.info(
        "listening on %s:%d; views: %s",
        host,
        port,
        ", ".join(named + targets) or "none yet (views can register: /registerView)",
    )
    stop = threading.Event()
    compiled = CompiledLater(server.core)

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()
        server.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        if sensors:
            pipeline = Pipeline(server.core, sensors, RealClock(), frame_hz=60.0, network=server)
            for frame in pipeline.frames(args.duration):
                compiled(frame)
                if stop.is_set():
                    break
        else:
            server.serve(duration_s=args.duration, on_frame=compiled)
    finally:
        server.close()
        stats = server.core.stats
        bad = ", ".join(f"{k} {v}" for k, v in sorted(stats.bad.items())) or "none"
        log.info("stopped: %d messages in, %d frames out, bad input: %s", stats.messages, stats.frames_out, bad)
        for failure in server.host.failures if server.host is not None else []:
            log.warning("view disabled during the run: %s", failure)
    return 0


@hookimpl
def register_commands(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser("server", help="run the fusion server")
    p.add_argument(
        "--listen", metavar="HOST:PORT", help="where clients and views reach the server (default 127.0.0.1:7000)"
    )
    p.add_argument("--calibration", metavar="FILE", help="calibration file (docs/spec.md §4); identity when none")
    p.add_argument(
        "--view",
        metavar="NAME[:ARGUMENT]",
        action="append",
        default=[],
        help="a view plugin (see `kuatro plugins`), e.g. osc:HOST:PORT,preset=wekinator, or HOST:PORT for the OSC "
        "stream of docs/spec.md §2; repeatable",
    )
    p.add_argument("--config", metavar="FILE", help="installation file (YAML)")
    p.add_argument(
        "--key",
        metavar="SECRET",
        help="installation key that registrations must carry (docs/spec.md §9); overrides key: in --config",
    )
    p.add_argument(
        "--grace", type=positive_arg, metavar="SECONDS", help="keep ids through this much loss of tracking (default 1)"
    )
    p.add_argument("--duration", type=positive_arg, metavar="SECONDS", help="stop after this long")
    add_monitor_option(p)
    p.add_argument(
        "--recalibrate",
        choices=RECALIBRATE_MODES,
        default=None,
        help="a sensor that was bumped: off, propose a refit to accept on the monitor (the default), or "
        "on (refit, save, keep the previous file beside it); overrides recalibrate: in --config",
    )
    p.add_argument("--no-recalibrate", dest="recalibrate", action="store_const", const="off", help="--recalibrate off")
    p.set_defaults(handler=run)
