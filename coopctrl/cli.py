"""Command line: ``coopctrl run``, ``reproduce``, ``play``, ``bounds``, ``arms``.

Errors that a user can cause are printed on one line (``coopctrl: error: ...``) and the
command exits with status 2; a run that diverges is reported and exits with status 3.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from .compiled import ENGINES
from .control import CONTROLLERS
from .errors import CoopCtrlError
from .runio import write_json

#: What `coopctrl reproduce` runs: both paper cases, panels (a) and (b).
REPRODUCE_CASES = ("fig2", "fig3")
REPRODUCE_CONTROLLERS = ("inverse-dynamics", "adaptive-robust")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coopctrl", description="Robust and adaptive control of two cooperating arms."
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="simulate one scenario with one controller")
    run.add_argument("scenario", help="shipped scenario name (fig2, fig3, ...) or a TOML file")
    run.add_argument("--controller", default="adaptive-robust", choices=list(CONTROLLERS))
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
    reproduce = commands.add_parser("reproduce", help="reproduce the paper's Fig. 2 and Fig. 3")
    reproduce.add_argument("--out", type=Path, required=True, help="output folder")
    reproduce.add_argument("--quiet", action="store_true", help="no progress line")
    for command in (run, reproduce):
        command.add_argument(
            "--engine",
            default="auto",
            choices=list(ENGINES),
            help="the compiled loop (planar, square arms), the Python one, or the compiled one"
            " where it applies (auto, the default)",
        )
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
        help="range of a true parameter, e.g. --range object.mass=15:25 (repeatable)",
    )
    bounds.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    bounds.add_argument("--samples", type=int, default=40, help="points along the motion")
    commands.add_parser("arms", help="list the example-robot-data arms known by name")
    play = commands.add_parser("play", help="play a run's output folder in meshcat")
    play.add_argument("folder", type=Path, help="a run's output folder (DIR/<case>/<controller>)")
    play.add_argument("--html", type=Path, help="write a self-contained HTML file instead")
    play.add_argument("--no-browser", action="store_true", help="do not open a web browser")
    return parser


def _run_one(
    config, controller: str, out: Path, quiet: bool, until: float | None = None, engine="auto"
) -> dict:
    from .experiment import execute
    from .simulate import print_progress

    label = f"{config.get('name', 'scenario')}/{controller}"
    progress = None if quiet else print_progress(label)
    metrics = execute(config, controller, out, progress=progress, duration=until, engine=engine)
    if not quiet:
        sys.stderr.write("\n")
    return metrics


def _summary_line(metrics: dict) -> str:
    if metrics.get("diverged"):
        return (
            f"{metrics['scenario']}/{metrics['controller']}: DIVERGED: {metrics.get('message', '')}"
        )
    forces = ", ".join(f"{k} {v:.3g}" for k, v in metrics["rms_force_error"].items())
    estimates = ", ".join(
        f"{name} {p['estimate_final']:.4g} (actual {p['actual_final']:.4g})"
        for name, p in metrics["parameters"].items()
    )
    return (
        f"{metrics['scenario']}/{metrics['controller']}: RMS position error"
        f" {metrics['rms_position_error_m']:.4g} m; RMS force error {forces}; {estimates}"
        f" ({metrics.get('engine', 'python')} loop)"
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
    return f"coopctrl: warning: {message}\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``coopctrl`` command."""
    args = _parser().parse_args(argv)
    warnings.formatwarning = _one_line_warning
    try:
        return _dispatch(args)
    except CoopCtrlError as error:
        message = " ".join(str(error).split())
        print(f"coopctrl: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("coopctrl: interrupted", file=sys.stderr)
        return 130


def _dispatch(args: argparse.Namespace) -> int:
    from .scenario import apply_overrides, load_config

    if args.command == "run":
        config = apply_overrides(load_config(args.scenario), args.overrides)
        out = args.out / str(config.get("name", Path(args.scenario).stem)) / args.controller
        if args.until is not None and not args.until > 0:
            raise CoopCtrlError(f"--until must be > 0 s, got {args.until}")
        metrics = _run_one(config, args.controller, out, args.quiet, args.until, args.engine)
        print(_summary_line(metrics))
        if "path_check" in metrics:
            print(_path_line(metrics["path_check"]))
        print(f"wrote {out}")
        if metrics.get("diverged"):
            print(
                f"coopctrl: error: the run diverged: {metrics.get('message', '')}", file=sys.stderr
            )
            return 3
        if args.play:
            return _play(out, None, open_browser=True)
        return 0
    if args.command == "reproduce":
        summary = {}
        diverged = False
        for case in REPRODUCE_CASES:
            config = load_config(case)
            for controller in REPRODUCE_CONTROLLERS:
                out = args.out / case / controller
                metrics = _run_one(config, controller, out, args.quiet, engine=args.engine)
                summary.setdefault(case, {})[controller] = metrics
                diverged |= bool(metrics.get("diverged"))
                print(_summary_line(metrics))
            if not any(run.get("diverged") for run in summary[case].values()):
                print(f"wrote {_paper_figure(args.out, case)}")
        args.out.mkdir(parents=True, exist_ok=True)
        write_json(args.out / "summary.json", summary)
        print(f"wrote {args.out / 'summary.json'}")
        print(json.dumps(_ratios(summary), indent=2))
        return 3 if diverged else 0
    if args.command == "bounds":
        return _bounds(apply_overrides(load_config(args.scenario), args.overrides), args)
    if args.command == "play":
        return _play(args.folder, args.html, open_browser=not args.no_browser)
    if args.command == "arms":
        from .robots import arms_table

        print(arms_table())
        return 0
    raise AssertionError(args.command)  # argparse rejects other commands


def _paper_figure(out: Path, case: str) -> Path:
    """The paper's layout of ``case`` from its two runs in ``out``: ``out/<case>.png``."""
    from .plots import plot_paper_figure
    from .runio import load_run

    baseline, adaptive = (load_run(out / case / name) for name in REPRODUCE_CONTROLLERS)
    title = str(adaptive.config.get("description", case))
    return plot_paper_figure(
        out / f"{case}.png",
        (baseline.signals, baseline.info),
        (adaptive.signals, adaptive.info),
        title,
    )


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
    return {"improvement_inverse_dynamics_over_adaptive_robust": ratios}


def _bounds(config: dict, args: argparse.Namespace) -> int:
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
    if args.samples < 2:
        raise CoopCtrlError(f"--samples must be >= 2, got {args.samples}")
    result = estimate_bounds(config, ranges, samples=args.samples)
    period = float(config.get("control_period", 1e-3))
    for arm, bounds in result.items():
        eps = float(config["robust"][arm]["eps"])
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
