"""``kuatro plugins``: one line per installed plugin (SPEC.md §5)."""

from __future__ import annotations

import argparse

from kuatro import hookimpl
from kuatro.registry import Plugins


def list_plugins(plugins: Plugins) -> list[str]:
    """``KIND NAME  description`` lines, by kind then name."""
    rows = []
    for kind, table in (("sensor", plugins.sensors), ("calibration", plugins.calibrations), ("view", plugins.views)):
        for name in sorted(table):
            rows.append(f"{kind} {name}  {table[name].description}")
    return rows


def run(args: argparse.Namespace, plugins: Plugins) -> int:
    for row in list_plugins(plugins):
        print(row)
    return 0


@hookimpl
def register_commands(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser("plugins", help="list the installed sensor, calibration and view plugins")
    p.set_defaults(handler=run)
