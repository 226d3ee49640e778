"""The ``kuatro`` command. Subcommands come from plugins (``register_commands``); this module only
parses, dispatches, and turns ``KuatroError`` into one clear line and exit status 2."""

from __future__ import annotations

import os

# One BLAS thread, set before numpy loads (a user's own setting wins): Kuatro's matrices are
# small (a few thousand points at most), where threads cost more than they give, and the GA's
# time varied 2-5x with the number of BLAS threads on a busy machine (issue 10).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import NoReturn  # noqa: E402

from kuatro import __version__  # noqa: E402
from kuatro.errors import KuatroError  # noqa: E402
from kuatro.registry import Plugins, load_plugins  # noqa: E402
from kuatro.support.logs import setup_logging  # noqa: E402

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (SPEC.md §5) instead of usage + error."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _global_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    parser.add_argument(
        "--plugins-dir",
        type=Path,
        action="append",
        default=[],
        metavar="DIR",
        help="load every *.py in DIR as a plugin (repeatable)",
    )
    parser.add_argument(
        "--log-file",
        type=Path,
        metavar="PATH",
        help="also write the log to PATH, rotated at 10 MiB (5 older files kept)",
    )
    parser.add_argument("--no-entry-points", action="store_true", help=argparse.SUPPRESS)


def build_parser(plugins: Plugins) -> argparse.ArgumentParser:
    parser = _Parser(prog="kuatro", description="Interactive music installations driven by full-body motion capture.")
    parser.add_argument("--version", action="version", version=f"kuatro {__version__}")
    _global_options(parser)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    subparsers.required = True
    plugins.pm.hook.register_commands(subparsers=subparsers)
    return parser


def _one_blas_thread() -> None:
    """When numpy was loaded before this module (``main`` called in-process), the environment
    is read already: limit the running BLAS with threadpoolctl where it is installed."""
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
        return
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(1, user_api="blas")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    _one_blas_thread()
    pre = argparse.ArgumentParser(add_help=False)
    _global_options(pre)
    # Global options may stand anywhere (`kuatro server --debug`): take them out first.
    early, rest = pre.parse_known_args(argv)
    try:
        close_log = setup_logging(debug=early.debug, log_file=early.log_file)
    except OSError as e:
        print(f"kuatro: error: --log-file {early.log_file}: cannot write: {e.strerror or e}", file=sys.stderr)
        return EXIT_USAGE
    try:
        plugins = load_plugins(early.plugins_dir, entry_points=not early.no_entry_points)
        parser = build_parser(plugins)
        args = parser.parse_args(rest)
        args.debug, args.plugins_dir, args.log_file = early.debug, early.plugins_dir, early.log_file
        return int(args.handler(args, plugins) or 0)
    except KuatroError as e:
        if early.debug:
            raise
        print(f"kuatro: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    finally:
        close_log()


if __name__ == "__main__":
    sys.exit(main())
