"""Controller comparison: both paper cases with each of the four controllers.

Runs fig2 (case 1: unknown mass and inertia, pulse disturbances) and fig3 (case 2: known,
then a step at 2 s) with ``inverse-dynamics``, ``adaptive``, ``robust`` and
``adaptive-robust``, and reports RMS and max position error of the object's centre, RMS
and max force error per component, control effort (RMS joint torque per arm) and the
final estimates. README's "Controller comparison" table is this script's table, made
from ``benchmarks/results/controllers.json``; tests/test_benchmarks.py keeps them equal.

Usage:
    .venv/bin/python benchmarks/controllers.py                    # run, print the table
    .venv/bin/python benchmarks/controllers.py --save benchmarks/results/controllers.json \\
        --update-readme                                           # refresh results + README
    .venv/bin/python benchmarks/controllers.py --load benchmarks/results/controllers.json \\
        --markdown                                                # README region, no run
    .venv/bin/python benchmarks/controllers.py --save new.json \\
        --compare benchmarks/results/controllers.json             # what changed
    .venv/bin/python benchmarks/controllers.py --quick            # 0.3 s smoke run

``--jobs N`` worker processes (default 2). ``--markdown`` prints exactly the text that
README holds between its ``controllers-table`` markers (a provenance line and the table);
``--update-readme`` writes it there. The results file records the SHA-256 of the shipped
scenarios and a fingerprint (the state after the first 0.5 s of each case with
adaptive-robust), so a test can tell when the saved numbers no longer match the code.
A full run is 8 simulations of 10 s.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from _common import (
    CASES,
    REPO,
    case_config,
    command_line,
    control_period,
    load_json,
    machine,
    parallel_map,
    print_changes,
    provenance,
    readme_region_text,
    results_parser,
    run,
    save_json,
    scenario_sha256,
    summarize,
    write_readme_region,
)

from coopctrl.build import build_run
from coopctrl.control import CONTROLLERS
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate

README = REPO / "README.md"
MARKER_START = "<!-- controllers-table:start -->"
MARKER_END = "<!-- controllers-table:end -->"
RESULTS = REPO / "benchmarks" / "results" / "controllers.json"
#: The fingerprint: state after this much of each full case, with this controller.
FINGERPRINT_TIME = 0.5  # [s]
FINGERPRINT_CONTROLLER = "adaptive-robust"
FINGERPRINT_SIGNALS = ("estimate", "object_pose", "wrench", "tau_leader", "tau_follower")
#: The per-run numbers kept from coopctrl's metrics (README documents them).
KEPT_METRICS = (
    "rms_position_error_m",
    "max_position_error_m",
    "rms_force_error",
    "max_force_error",
    "rms_torque_leader",
    "rms_torque_follower",
)


def _simulate(job: tuple[str, str, bool]) -> dict[str, Any]:
    case, controller, quick = job
    config = case_config(case, quick=quick)
    outcome = run(config, controller)
    metrics = outcome.metrics
    record: dict[str, Any] = {"case": case, "controller": controller}
    record["diverged"] = bool(metrics["diverged"])
    if record["diverged"]:
        record["diverged_at_s"] = metrics.get("steps", 0) * control_period(config)
        record["message"] = metrics.get("message", "")
    else:
        record.update({key: metrics[key] for key in KEPT_METRICS})
        record["parameters"] = {
            name: {key: values[key] for key in ("actual_final", "estimate_final")}
            for name, values in metrics["parameters"].items()
        }
    if "eq34_warning" in metrics:
        record["eq34_warning"] = metrics["eq34_warning"]
    record["wall_s"] = outcome.wall_s
    return record


def fingerprint(case: str) -> dict[str, Any]:
    """The last logged row after FINGERPRINT_TIME of the shipped ``case`` (no overrides)."""
    built = build_run(load_scenario(case), FINGERPRINT_CONTROLLER)
    signals = simulate(built.plant, built.controller, FINGERPRINT_TIME).arrays()
    values = {key: signals[key][-1].tolist() for key in FINGERPRINT_SIGNALS}
    return {"controller": FINGERPRINT_CONTROLLER, "t": float(signals["t"][-1]), **values}


def run_benchmark(*, quick: bool, jobs: int, command: str) -> dict[str, Any]:
    """Every case with every controller; the results file's content."""
    jobs_list = [(case, controller, quick) for case in CASES for controller in CONTROLLERS]
    start = time.perf_counter()
    runs = parallel_map(_simulate, jobs_list, jobs)
    wall = time.perf_counter() - start
    return {
        "benchmark": "controllers",
        "quick": quick,
        "command": command,
        "machine": machine(),
        "jobs": jobs,
        "scenario_sha256": scenario_sha256(),
        "fingerprint": {case: fingerprint(case) for case in CASES},
        "runs": runs,
        "timing": {
            "wall_s": wall,
            "per_run_s": summarize([record["wall_s"] for record in runs]),
        },
    }


def _g(value: float) -> str:
    """Three significant digits, without exponent for values of 100 and more."""
    return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"


def _triple(values: dict[str, float]) -> str:
    return ", ".join(_g(values[label]) for label in ("F_x", "F_y", "T_z"))


def _estimate(record: dict[str, Any], name: str) -> str:
    values = record["parameters"][name]
    return f"{values['estimate_final']:.4g} ({values['actual_final']:g})"


TABLE_HEADER = (
    "case",
    "controller",
    "RMS / max position error [mm]",
    "RMS force error F_x, F_y, T_z [N, N, N m]",
    "max force error F_x, F_y, T_z [N, N, N m]",
    "RMS torque leader, follower [N m]",
    "final mass [kg] (actual)",
    "final Izz [kg m^2] (actual)",
)


def format_table(data: dict[str, Any]) -> str:
    """The markdown table of a results file (README's table is exactly this)."""
    lines = ["| " + " | ".join(TABLE_HEADER) + " |", "|" + " --- |" * len(TABLE_HEADER)]
    for record in data["runs"]:
        if record["diverged"]:
            cells = [f"diverged at {record['diverged_at_s']:.2f} s"] + ["-"] * 5
        else:
            cells = [
                f"{_g(1e3 * record['rms_position_error_m'])} / "
                f"{_g(1e3 * record['max_position_error_m'])}",
                _triple(record["rms_force_error"]),
                _triple(record["max_force_error"]),
                f"{_g(record['rms_torque_leader'])}, {_g(record['rms_torque_follower'])}",
                _estimate(record, "object.mass"),
                _estimate(record, "object.Izz"),
            ]
        lines.append("| " + " | ".join([record["case"], record["controller"], *cells]) + " |")
    return "\n".join(lines)


def readme_region(data: dict[str, Any]) -> str:
    """What README holds between the markers: one provenance line, a blank line, the table."""
    return f"{provenance(data, 'runs of the shipped scenarios')}\n\n{format_table(data)}"


def readme_current(readme: Path = README) -> str:
    """The text between README's markers (without the newlines next to them)."""
    return readme_region_text(readme, MARKER_START, MARKER_END)


def update_readme(region: str, readme: Path = README) -> None:
    """Replace what README holds between the markers with ``region``."""
    write_readme_region(readme, MARKER_START, MARKER_END, region)


def _comparable(data: dict[str, Any]) -> dict[str, Any]:
    runs = {}
    for record in data["runs"]:
        values = {key: value for key, value in record.items() if key not in ("case", "controller")}
        runs[f"{record['case']}/{record['controller']}"] = values
    return {"runs": runs, "timing": data["timing"]}


def _parser() -> argparse.ArgumentParser:
    parser = results_parser(__doc__, "0.3 s smoke run (numbers moot)")
    parser.add_argument("--markdown", action="store_true", help="print README's region only")
    parser.add_argument(
        "--update-readme", action="store_true", help="write the table into README.md"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(argv)
    if args.load:
        data = load_json(args.load)
    else:
        command = command_line("controllers.py", argv)
        data = run_benchmark(quick=args.quick, jobs=args.jobs, command=command)
    if args.update_readme and data["quick"]:
        parser.error("--update-readme needs a full run, not --quick")
    region = readme_region(data)
    if args.markdown:
        print(region)
    else:
        print(f"{format_table(data)}\n")
        timing = data["timing"]
        per_run = timing["per_run_s"]
        print(
            f"wall {timing['wall_s']:.1f} s; per run median {per_run['median']:.2f} s,"
            f" p95 {per_run['p95']:.2f} s ({per_run['n']} runs, {data['jobs']} jobs)"
        )
    if args.save:
        save_json(args.save, data)
    if args.update_readme:
        update_readme(region)
    print_changes(args.compare, data, _comparable)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
