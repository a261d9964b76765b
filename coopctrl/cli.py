"""Command line: ``coopctrl run``, ``reproduce``, ``sweep``, ``sweep-plot``, ``play``,
``bounds``, ``arms``, ``schema``.

Errors that a user can cause are printed on one line (``coopctrl: error: ...``) and the
command exits with status 2; a run that diverges is reported and exits with status 3 (a
sweep's diverged or refused runs are rows of its table: it exits 0, or 1 if a run failed);
Ctrl-C exits with status 130 and leaves the run folder as it was.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import threading
import warnings
from collections.abc import Sequence
from pathlib import Path

from .budget import DEFAULT_MAX_IK, DEFAULT_MAX_STEPS, Budget
from .control import CONTROLLERS
from .errors import CoopCtrlError

#: What `coopctrl reproduce` runs: both paper cases, panels (a) and (b).
REPRODUCE_CASES = ("fig2", "fig3")
REPRODUCE_CONTROLLERS = ("inverse-dynamics", "adaptive-robust")
_SIZE = re.compile(r"^\s*([0-9.]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]i?B?|B)?\s*$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse, with its usage errors on one ``coopctrl: error:`` line (status 2)."""

    def error(self, message: str) -> None:
        command = self.prog.partition(" ")[2]  # "coopctrl run" -> "run"
        self.exit(2, f"coopctrl: error: {command + ': ' if command else ''}{message}\n")


def _size(text: str) -> float:
    """--max-memory: bytes, with an optional K, M, G or T (powers of 1024)."""
    match = _SIZE.match(text)
    if match is None:
        raise argparse.ArgumentTypeError(f"expected a size such as 2G or 512M, got {text!r}")
    scale = {"": 1, "b": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}
    return float(match.group(1)) * scale[(match.group(2) or "")[:1].lower()]


def _count(text: str) -> float:
    """--max-steps, --max-ik: a number >= 1 (1e9 is fine)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 1 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 1, got {text!r}")
    return value


def _add_budget(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--max-memory",
        type=_size,
        metavar="SIZE",
        help="refuse a run whose estimated memory exceeds SIZE (default: what is available)",
    )
    command.add_argument(
        "--max-steps",
        type=_count,
        default=DEFAULT_MAX_STEPS,
        metavar="N",
        help=f"refuse a run of more than N RK4 steps (default {DEFAULT_MAX_STEPS:g})",
    )
    command.add_argument(
        "--max-ik",
        type=_count,
        default=DEFAULT_MAX_IK,
        metavar="N",
        help=f"refuse more than N inverse-kinematics solves (default {DEFAULT_MAX_IK:g})",
    )


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="coopctrl", description="Robust and adaptive control of two cooperating arms."
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"coopctrl {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = _add_run(commands)
    reproduce = commands.add_parser("reproduce", help="reproduce the paper's Fig. 2 and Fig. 3")
    reproduce.add_argument("--out", type=Path, required=True, help="output folder")
    reproduce.add_argument("--quiet", action="store_true", help="no progress line")
    bounds = commands.add_parser(
        "bounds", help="estimate b1..b3 of eq 33 and check eq 34 along a scenario's motion"
    )
    bounds.add_argument("scenario", help="shipped scenario name or a TOML file")
    bounds.add_argument(
        "--range",
        dest="ranges",
        action="append",
        default=[],
        metavar="NAME=LOW:HIGH",
        help="range of a true parameter, e.g. --range object.mass=15:25 (repeatable;"
        " default: the scenario's [parameter_box])",
    )
    bounds.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value (repeatable), e.g. object.mass=35",
    )
    bounds.add_argument(
        "--samples",
        type=int,
        default=None,
        help="points along the motion (default: the scenario's parameter_box.samples, 40)",
    )
    _add_sweep(commands)
    commands.add_parser("arms", help="list the example-robot-data arms known by name")
    for command in (run, reproduce, bounds):
        _add_budget(command)
    play = commands.add_parser("play", help="play a run's output folder in meshcat")
    play.add_argument("folder", type=Path, help="a run's output folder (DIR/<case>/<controller>)")
    play.add_argument("--html", type=Path, help="write a self-contained HTML file instead")
    play.add_argument("--no-browser", action="store_true", help="do not open a web browser")
    schema = commands.add_parser("schema", help="print the JSON Schema of scenario files")
    schema.add_argument(
        "--markdown", action="store_true", help="print the README's table of scenario keys"
    )
    return parser


def _add_run(commands) -> argparse.ArgumentParser:
    run = commands.add_parser("run", help="simulate one scenario with one controller")
    run.add_argument("scenario", help="shipped scenario name (fig2, fig3, ...) or a TOML file")
    run.add_argument(
        "--controller",
        default="adaptive-robust",
        choices=list(CONTROLLERS),
        help="the controller to run (default: adaptive-robust)",
    )
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. --set object.mass=35 (repeatable)",
    )
    run.add_argument("--out", type=Path, required=True, help="output folder")
    run.add_argument(
        "--until",
        type=float,
        metavar="SECONDS",
        help="stop after this much of the scenario's motion (--set duration=... instead"
        " makes the whole motion happen in that time)",
    )
    run.add_argument("--play", action="store_true", help="play the run in meshcat when it ends")
    run.add_argument("--quiet", action="store_true", help="no progress line")
    run.add_argument("--no-figures", action="store_true", help="write no PNG figures")
    run.add_argument(
        "--no-trajectory", action="store_true", help="write no trajectory.npz (metrics only)"
    )
    return run


def _add_sweep(commands) -> None:
    sweep = commands.add_parser(
        "sweep", help="run a sweep spec (grid, random draws, repetitions) into one table"
    )
    sweep.add_argument("spec", help="a sweep TOML file or a shipped spec (fig2_mass_grid)")
    sweep.add_argument("--out", type=Path, required=True, help="the sweep's folder")
    sweep.add_argument("--jobs", type=int, help="worker processes (default: the CPU count)")
    where = sweep.add_mutually_exclusive_group()
    where.add_argument("--dask", action="store_true", help="run on a Dask LocalCluster")
    where.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask scheduler there")
    sweep.add_argument(
        "--no-trajectories", action="store_true", help="keep each run's metrics only"
    )
    sweep.add_argument("--figures", action="store_true", help="write each run's PNG figures")
    sweep.add_argument("--plot", action="store_true", help="write the summary figures at the end")
    sweep.add_argument("--quiet", action="store_true", help="no progress")
    plot = commands.add_parser("sweep-plot", help="summary figures of a sweep's table")
    plot.add_argument("folder", type=Path, help="a sweep's --out folder")
    plot.add_argument(
        "--metric",
        dest="metrics",
        action="append",
        metavar="COLUMN",
        help="a column of the table to box-plot per controller (repeatable)",
    )


def _sweep(args: argparse.Namespace) -> int:
    from .pathstore import PathStore
    from .sweep import run_sweep

    table = run_sweep(
        args.spec,
        args.out,
        jobs=args.jobs,
        dask=args.dask,
        scheduler=args.scheduler,
        trajectories=not args.no_trajectories,
        figures=args.figures,
        progress=not args.quiet,
        store=PathStore.default(),
    )
    counts = table["status"].value_counts().to_dict()
    summary = ", ".join(
        f"{counts[s]} {s}" for s in ("ok", "diverged", "refused", "failed") if s in counts
    )
    print(f"{len(table)} runs: {summary or 'none'}")
    print(f"wrote {args.out / 'sweep.parquet'} and {args.out / 'sweep.csv'}")
    if args.plot:
        _sweep_plot(args.out, None)
    return 1 if counts.get("failed") else 0


def _sweep_plot(folder: Path, metrics: list[str] | None) -> int:
    from .sweepplot import plot_sweep

    for path in plot_sweep(folder, metrics):
        print(f"wrote {path}")
    return 0


def _budget(args: argparse.Namespace) -> Budget:
    return Budget(args.max_memory, args.max_steps, args.max_ik)


def _command_cache():
    """What the runs of one command share: systems and path checks; passed path checks
    are kept on disk for the next command (:mod:`coopctrl.pathstore`)."""
    from .build import BuildCache
    from .pathstore import PathStore

    return BuildCache(store=PathStore.default())


def _run_one(scenario, controller: str, out: Path, args, **options):
    from .experiment import execute
    from .progress import TimeProgress

    progress = None if args.quiet else TimeProgress(f"{scenario.name}/{controller}")
    try:
        return execute(
            scenario,
            controller,
            out,
            progress=progress,
            budget=_budget(args),
            **options,
        )
    finally:
        if progress is not None:
            progress.close()


def _summary_line(metrics: dict) -> str:
    if metrics.get("diverged"):
        return (
            f"{metrics['scenario']}/{metrics['controller']}: DIVERGED: {metrics.get('message', '')}"
        )
    forces = ", ".join(f"{k} {v:.3g}" for k, v in metrics["rms_force_error"].items())
    estimates = ", ".join(
        f"{name} {p['estimate_final']:.4g} ("
        + ("actual unknown" if p["actual_final"] is None else f"actual {p['actual_final']:.4g}")
        + ")"
        for name, p in metrics["parameters"].items()
    )
    return (
        f"{metrics['scenario']}/{metrics['controller']}: RMS position error"
        f" {metrics['rms_position_error_m']:.4g} m; RMS force error {forces}"
        f"{'; ' + estimates if estimates else ''} ({metrics.get('engine', 'compiled')} loop)"
    )


def _path_line(report: dict) -> str:
    """The path check of a run (metrics["path_check"]) on one line."""
    parts = [
        f"{arm} min manipulability {value:.3g}"
        f" at t = {report['min_manipulability_time_s'][arm]:.2f}"
        f" s, joint-limit margin {report['min_joint_margin_rad'][arm]:.3g}"
        for arm, value in report["min_manipulability"].items()
    ]
    return "path check: " + "; ".join(parts)


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    return f"coopctrl: warning: {' '.join(str(message).split())}\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``coopctrl`` command."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exit_:
        return int(exit_.code or 0)
    warnings.formatwarning = _one_line_warning
    previous = _terminate_as_interrupt()
    try:
        return _dispatch(args)
    except CoopCtrlError as error:
        message = " ".join(str(error).split())
        print(f"coopctrl: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if args.command == "sweep":
            left = "the complete runs are kept: the same command resumes the sweep"
        else:
            left = "the run folder was left as it was"
        print(f"coopctrl: interrupted; {left}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (coopctrl schema | head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _terminate_as_interrupt():
    """Have SIGTERM (kill, timeout, a scheduler) end the command as Ctrl-C does: the run
    being written is cleaned away, the worker ended, a previous run left as it was. The
    previous handler, to put back (None off the main thread, where none can be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _interrupt)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "run":
        return _run(args)
    if args.command == "reproduce":
        return _reproduce(args)
    if args.command == "bounds":
        from .scenario import load_scenario

        return _bounds(load_scenario(args.scenario, args.overrides), args)
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "sweep-plot":
        return _sweep_plot(args.folder, args.metrics)
    if args.command == "play":
        return _play(args.folder, args.html, open_browser=not args.no_browser)
    if args.command == "arms":
        from .robots import arms_table

        print(arms_table())
        return 0
    if args.command == "schema":
        return _schema(args.markdown)
    raise AssertionError(args.command)  # argparse rejects other commands


def _paper_figure(out: Path, case: str) -> Path:
    """The paper's layout of ``case`` from its two runs in ``out``: ``out/<case>.png``."""
    from .plots import plot_paper_figure
    from .runio import load_run

    baseline, adaptive = (load_run(out / case / name) for name in REPRODUCE_CONTROLLERS)
    title = adaptive.scenario.description or case
    return plot_paper_figure(
        out / f"{case}.png",
        (baseline.signals, baseline.info),
        (adaptive.signals, adaptive.info),
        title,
    )


def _run(args: argparse.Namespace) -> int:
    """``coopctrl run``: its figures drawn by a process started first (the worker imports
    matplotlib while this one loads the arms and simulates, :mod:`coopctrl.figureworker`)."""
    if args.no_figures:
        return _run_with(args, None)
    from .figureworker import FigureWorker

    with FigureWorker() as drawer:
        return _run_with(args, drawer)


def _run_with(args: argparse.Namespace, drawer) -> int:
    from .runio import run_folder
    from .scenario import load_scenario

    if args.until is not None and not 0 < args.until < float("inf"):
        raise CoopCtrlError(f"--until must be a finite time > 0 s, got {args.until}")
    scenario = load_scenario(args.scenario, args.overrides)
    out = run_folder(args.out, scenario.name, args.controller)
    result = _run_one(
        scenario,
        args.controller,
        out,
        args,
        duration=args.until,
        figures=not args.no_figures,
        trajectory=not args.no_trajectory,
        drawer=drawer,
        cache=_command_cache(),
    )
    print(_summary_line(result.metrics))
    if "path_check" in result.metrics:
        print(_path_line(result.metrics["path_check"]))
    print(f"wrote {out}")
    if result.diverged:
        print(f"coopctrl: error: the run diverged: {result.message}", file=sys.stderr)
        return 3
    if args.play:
        return _play(out, None, open_browser=True)
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from .runio import ensure_writable, run_folder, write_json
    from .scenario import load_scenario

    ensure_writable(args.out)
    summary, diverged = {}, False
    cache = _command_cache()
    for case in REPRODUCE_CASES:
        scenario = load_scenario(case)
        for controller in REPRODUCE_CONTROLLERS:
            out = run_folder(args.out, scenario.name, controller)
            metrics = _run_one(scenario, controller, out, args, cache=cache).metrics
            summary.setdefault(case, {})[controller] = metrics
            diverged |= bool(metrics.get("diverged"))
            print(_summary_line(metrics))
        if not any(run.get("diverged") for run in summary[case].values()):
            print(f"wrote {_paper_figure(args.out, case)}")
    write_json(args.out / "summary.json", summary)
    print(f"wrote {args.out / 'summary.json'}")
    print(json.dumps(_ratios(summary), indent=2))
    return 3 if diverged else 0


def _ratios(summary: dict) -> dict:
    """Improvement of adaptive-robust over inverse-dynamics, per case (baseline / new)."""
    ratios = {}
    for case, runs in summary.items():
        base, new = runs.get("inverse-dynamics", {}), runs.get("adaptive-robust", {})
        if base.get("diverged", True) or new.get("diverged", True):
            continue
        ratios[case] = {
            "rms_position_error": base["rms_position_error_m"] / new["rms_position_error_m"],
            "rms_force_error": {
                k: base["rms_force_error"][k] / new["rms_force_error"][k]
                for k in new["rms_force_error"]
            },
        }
    return {"adaptive_robust_improvement_over_inverse_dynamics": ratios}


def _bounds(scenario, args: argparse.Namespace) -> int:
    from .control.bounds import estimate_bounds

    ranges = {}
    for text in args.ranges:
        name, sep, span = text.partition("=")
        low, colon, high = span.partition(":")
        try:
            ranges[name] = (float(low), float(high))
        except ValueError:
            raise CoopCtrlError(f"--range '{text}' must read NAME=LOW:HIGH") from None
        if not (sep and colon):
            raise CoopCtrlError(f"--range '{text}' must read NAME=LOW:HIGH")
    samples = scenario.parameter_box.samples if args.samples is None else args.samples
    if samples < 2:
        raise CoopCtrlError(f"--samples must be >= 2, got {samples}")
    if not ranges:  # the scenario's own box, if it states one
        ranges = scenario.parameter_box.ranges()
    # Computed first: a bad box is refused before any line is printed.
    result = estimate_bounds(scenario, ranges, samples=samples, budget=_budget(args))
    if ranges:
        box = ", ".join(f"{name} in [{low:g}, {high:g}]" for name, (low, high) in ranges.items())
        print(f"over the box {box} ({samples} samples of the path)")
    else:
        print(
            "at the scenario's true parameters only: give a box with --range NAME=LOW:HIGH or"
            " the scenario's [parameter_box]"
        )
    period = scenario.control_period
    for arm, bounds in result.items():
        eps = getattr(scenario.robust, arm).eps
        print(
            f"{arm}: b1 = {bounds.b1:.4g}, b2 = {bounds.b2:.4g}, b3 = {bounds.b3:.4g};"
            f" max |Omega_2| (eq 34) = {bounds.eq34_max:.3f}"
            + ("  (eq 34 FAILS: no finite rho)" if bounds.eq34_max >= 1 else "")
            + f"; b1/eps = {bounds.b1 / eps:.3g} 1/s vs 1/period = {1 / period:.3g} 1/s"
        )
    return 0


def _play(folder: Path, html: Path | None, *, open_browser: bool) -> int:
    from . import viz

    result = viz.play(folder, html=html, open_server=open_browser)
    if html is not None:
        print(f"wrote {result}")
        return 0
    viz.serve_forever()
    return 0


def _schema(markdown: bool) -> int:
    from .scenario import json_schema, key_table

    print(key_table() if markdown else json.dumps(json_schema(), indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
