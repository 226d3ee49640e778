"""``kuatro calibrate TAKE... --method NAME --out FILE [--reference ID] [--plot PNG]`` (SPEC.md §5):
compute a calibration file from recorded takes and print, per sensor, the residual (cm), the
fitness, the pairs used and the time taken."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from kuatro import hookimpl
from kuatro.calibration.base import Calibration
from kuatro.calibration.metrics import make_result
from kuatro.errors import ConfigError
from kuatro.registry import Plugins
from kuatro.support.options import parse_argument_options
from kuatro.support.validate import output_file, require_module, seed_arg

if TYPE_CHECKING:  # the session pulls in scipy.optimize: not for every `kuatro` command
    from kuatro.calibration.session import CalibrationReport


def format_report(report: CalibrationReport) -> list[str]:
    """The lines ``kuatro calibrate`` prints."""
    lines = [f"reference {report.reference}"]
    width = max([len(s.client_id) for s in report.sensors] + [len(report.reference)])
    for s in report.sensors:
        via = f"  via {' → '.join(s.via)}" if s.via else ""
        model = f"  model {s.extra['model']}" if "model" in s.extra else ""
        lines.append(
            f"{s.client_id:<{width}}  {s.method}  residual {s.rms_m * 100:.2f} cm (joints tracked in both views:"
            f" {s.extra.get('rms_tracked_m', s.rms_m) * 100:.2f} cm RMS, {s.median_m * 100:.2f} cm median)"
            f"  fitness {s.fitness:.6f}  pairs {s.pairs}  time {s.time_s:.2f} s{model}{via}"
        )
        held = s.extra.get("held_out")
        if held:
            parts = ", ".join(f"{name} {h['held_out_rms_m'] * 100:.2f}" for name, h in held.items())
            in_sample = ", ".join(f"{name} {h['in_sample_rms_m'] * 100:.2f}" for name, h in held.items())
            lines.append(f"{'':<{width}}  held-out RMS cm (robust inliers): {parts}")
            lines.append(f"{'':<{width}}  in-sample RMS cm (same joints): {in_sample}")
        if "rigid_rms_m" in s.extra and s.extra.get("model") != "rigid":
            lines.append(
                f"{'':<{width}}  rigid fit: residual {s.extra['rigid_rms_m'] * 100:.2f} cm; over joints tracked in both"
                f" views {s.extra['rigid_rms_tracked_m'] * 100:.2f} cm RMS, "
                f"{s.extra['rigid_median_tracked_m'] * 100:.2f} cm median"
            )
    return lines


def compare_lines(report: CalibrationReport, plugins: Plugins, seed: int) -> list[str]:
    """Every registered method on the same pairs as the chosen one (direct edges)."""
    lines = []
    for edge in report.edges:
        for name in sorted(plugins.calibrations):
            t0 = time.perf_counter()
            res = plugins.calibration(name)(seed=seed).fit(edge.pairs)
            dt = time.perf_counter() - t0
            r = make_result(res.matrix, name, edge.pairs)
            lines.append(
                f"compare {edge.source} → {edge.target}  {name:<10}  residual {r.rms_m * 100:.2f} cm"
                f"  tracked RMS {r.extra['rms_tracked_m'] * 100:.2f} cm  median "
                f"{r.extra['median_tracked_m'] * 100:.2f} cm"
                f"  fitness {r.fitness:.6f}  time {dt:.3f} s"
            )
    return lines


def run(args: argparse.Namespace, plugins: Plugins) -> int:
    method_cls = plugins.calibration(args.method)
    options: dict[str, Any] = parse_argument_options(",".join(args.option)) if args.option else {}
    method = method_cls(options, seed=args.seed)
    for take in args.takes:
        if not Path(take).exists():
            raise ConfigError(f"{take}: no such take")
    # Every output checked before the calibration runs (it may take minutes).
    output_file(args.out, "--out")
    if args.plot:
        output_file(args.plot, "--plot")
        require_module("matplotlib", "--plot", "plot")
    from kuatro.calibration.session import calibrate_takes

    cal, report = calibrate_takes(
        args.takes, method, reference=args.reference, seed=args.seed, refine=args.refine, stage=not args.no_stage
    )
    for line in format_report(report):
        print(line)
    if args.compare:
        for line in compare_lines(report, plugins, args.seed):
            print(line)
    cal.save(args.out)
    print(
        f"wrote {args.out} ({len(cal.sensors)} sensors{', with stage' if cal.stage is not None else ''}) "
        f"in {report.total_s:.2f} s"
    )
    if args.plot:
        from kuatro.calibration.plot import plot_report

        names = sorted(plugins.calibrations) if args.compare else [args.method]

        def factory(name: str) -> Callable[[], Calibration]:
            # The chosen method keeps its --option values; the others run with their defaults.
            return lambda: plugins.calibration(name)(options if name == args.method else None, seed=args.seed)

        plot_report(report, {name: factory(name) for name in names}, args.plot, seed=args.seed)
        print(f"wrote {args.plot}")
    return 0


@hookimpl
def register_commands(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser("calibrate", help="compute a calibration file from recorded takes")
    p.add_argument("takes", nargs="+", metavar="TAKE", help="take files (*.take.jsonl[.gz])")
    p.add_argument("--method", default="kabsch", metavar="NAME", help="calibration method (default: kabsch)")
    p.add_argument("--out", required=True, type=Path, metavar="FILE", help="calibration file to write (YAML)")
    p.add_argument("--reference", metavar="ID", help="the sensor whose space is the common frame")
    p.add_argument("--plot", type=Path, metavar="PNG", help="draw the fitness per frame (and GA convergence)")
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a method option, e.g. model=rigid (repeatable)",
    )
    p.add_argument("--compare", action="store_true", help="also fit every other method on the same pairs")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed for the randomised methods")
    p.add_argument(
        "--refine", action="store_true", help="adjust all transforms jointly over every overlapping pair (closes loops)"
    )
    p.add_argument("--no-stage", action="store_true", help="do not estimate the floor-aligned stage frame")
    p.set_defaults(handler=run)
