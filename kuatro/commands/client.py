"""``kuatro client``: run one sensor plugin and send its skeletons to a server."""

from __future__ import annotations

import argparse
import logging
import signal
from typing import Any

from kuatro import hookimpl
from kuatro.client import run_client
from kuatro.clock import RealClock
from kuatro.registry import Plugins
from kuatro.support.validate import destination, positive_arg, seed_arg

log = logging.getLogger("kuatro.client")


def run(args: argparse.Namespace, plugins: Plugins) -> int:
    server = destination(args.server, "--server")
    sensor = plugins.make_sensor(args.sensor, client_id=args.id, seed=args.seed)

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    log.info("sensor %s (client %s) → %s:%d", args.sensor, sensor.client_id, *server)
    try:
        frames = run_client(sensor, server, RealClock(), duration_s=args.duration, key=args.key)
    except KeyboardInterrupt:
        return 0
    log.info("sent %d frames", frames)
    return 0


@hookimpl
def register_commands(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser("client", help="run one sensor and send its skeletons to a server")
    p.add_argument("--sensor", required=True, metavar="SPEC", help="simulated, replay:PATH, kinect2, or NAME:ARGUMENT")
    p.add_argument(
        "--server", default="127.0.0.1:7000", metavar="HOST:PORT", help="the server (default 127.0.0.1:7000)"
    )
    p.add_argument("--key", metavar="SECRET", help="the installation key, when the server has one (docs/spec.md §9)")
    p.add_argument("--id", metavar="CLIENT_ID", help="client id (default: the sensor's name)")
    p.add_argument("--seed", type=seed_arg, default=0, help="random seed for simulated sensors")
    p.add_argument("--duration", type=positive_arg, metavar="SECONDS", help="stop after this long")
    p.set_defaults(handler=run)
