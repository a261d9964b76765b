"""Spatial arms: the shipped UR5 and Panda scenarios with each of the four controllers.

Runs ``ur5_box`` (two 6-DOF UR5) and ``panda_box`` (two 7-DOF Panda, redundant) with
``inverse-dynamics``, ``adaptive``, ``robust`` and ``adaptive-robust``, and reports RMS and
max position error of the box's centre, RMS orientation error, RMS force and torque
errors, and the final mass estimate; then the acceptance of issue 6: adaptive-robust
beats inverse-dynamics on RMS position and force error by at least 3x, and its final
mass estimate is within 5 % of the truth. The table of README's "The shipped spatial
scenarios" is this script's, made from ``benchmarks/results/spatial.json``;
tests/test_benchmarks.py keeps them equal and checks that the file still matches the
shipped scenarios.

Usage:
    .venv/bin/python benchmarks/spatial.py                        # run, print the table
    .venv/bin/python benchmarks/spatial.py --save benchmarks/results/spatial.json \\
        --update-readme                                           # refresh results + README
    .venv/bin/python benchmarks/spatial.py --load benchmarks/results/spatial.json --markdown
    .venv/bin/python benchmarks/spatial.py --save new.json \\
        --compare benchmarks/results/spatial.json                 # what changed
    .venv/bin/python benchmarks/spatial.py --quick                # first 0.3 s only

``--jobs N`` worker processes (default 2). ``--quick`` simulates the first 0.3 s of each
scenario (its motion unchanged), so it only checks that the script runs.
A full run is 8 simulations of 10 s.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from _common import (
    REPO,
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

from coopctrl.control import CONTROLLERS
from coopctrl.scenario import load_scenario

CASES = ("ur5_box", "panda_box")
README = REPO / "README.md"
MARKER_START = "<!-- spatial-table:start -->"
MARKER_END = "<!-- spatial-table:end -->"
RESULTS = REPO / "benchmarks" / "results" / "spatial.json"
QUICK_DURATION = 0.3  # [s] simulated by --quick
#: Issue 6: adaptive-robust at least this many times better than inverse-dynamics ...
REQUIRED_RATIO = 3.0
#: ... and its final mass estimate within this relative error.
REQUIRED_MASS_ERROR = 0.05
FORCES, TORQUES = ("F_x", "F_y", "F_z"), ("T_x", "T_y", "T_z")
#: The mass estimate's error is also reported over this last part of each run [s]: an
#: estimate can end close to the truth while it still wanders.
BAND_WINDOW = 3.0


def _rms_norm(values: dict[str, float], labels: Sequence[str]) -> float:
    """RMS of the norm of a vector signal from the RMS of its components."""
    return float(np.sqrt(sum(values[label] ** 2 for label in labels)))


def _band(signals: dict[str, np.ndarray], window: float) -> dict[str, float]:
    """Mean and max relative error of the mass estimate over the run's last ``window`` s."""
    t = signals["t"]
    last = t >= t[-1] - window
    estimate, actual = signals["estimate"][last, 0], signals["true_parameters"][last, 0]
    error = np.abs(estimate - actual) / np.abs(actual)
    return {"window_s": window, "mean": float(error.mean()), "max": float(error.max())}


def _simulate(job: tuple[str, str, bool]) -> dict[str, Any]:
    case, controller, quick = job
    config = load_scenario(case)
    outcome = run(config, controller, trajectory=True, duration=QUICK_DURATION if quick else None)
    metrics = outcome.metrics
    record: dict[str, Any] = {"case": case, "controller": controller}
    record["diverged"] = bool(metrics["diverged"])
    if record["diverged"]:
        record["diverged_at_s"] = metrics.get("steps", 0) * control_period(config)
        record["message"] = metrics.get("message", "")
    else:
        record.update(
            {
                key: metrics[key]
                for key in (
                    "rms_position_error_m",
                    "max_position_error_m",
                    "rms_orientation_error_rad",
                    "rms_force_error",
                    "rms_force_error_norm",
                )
            }
        )
        record["rms_force_norm_N"] = _rms_norm(metrics["rms_force_error"], FORCES)
        record["rms_torque_norm_Nm"] = _rms_norm(metrics["rms_force_error"], TORQUES)
        record["parameters"] = {
            name: {key: values[key] for key in ("actual_final", "estimate_final")}
            for name, values in metrics["parameters"].items()
        }
        record["mass_error_band"] = _band(outcome.signals, BAND_WINDOW)
        record["eq34_max"] = metrics["eq34_max"]
        record["path_check"] = metrics["path_check"]
    if "eq34_warning" in metrics:
        record["eq34_warning"] = metrics["eq34_warning"]
    record["wall_s"] = outcome.wall_s
    return record


def acceptance(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per case: the ID / AR ratios of RMS position and force error, the final mass error."""
    by_key = {(r["case"], r["controller"]): r for r in runs}
    result = {}
    for case in dict.fromkeys(r["case"] for r in runs):
        base, new = by_key.get((case, "inverse-dynamics")), by_key.get((case, "adaptive-robust"))
        if base is None or new is None or base["diverged"] or new["diverged"]:
            result[case] = {"passed": False, "reason": "a run diverged or is missing"}
            continue
        mass = new["parameters"]["object.mass"]
        entry = {
            "position_ratio": base["rms_position_error_m"] / new["rms_position_error_m"],
            "force_ratio": base["rms_force_norm_N"] / new["rms_force_norm_N"],
            "torque_ratio": base["rms_torque_norm_Nm"] / new["rms_torque_norm_Nm"],
            "mass_relative_error": abs(mass["estimate_final"] - mass["actual_final"])
            / mass["actual_final"],
        }
        entry["passed"] = bool(
            min(entry["position_ratio"], entry["force_ratio"], entry["torque_ratio"])
            >= REQUIRED_RATIO
            and entry["mass_relative_error"] <= REQUIRED_MASS_ERROR
        )
        result[case] = entry
    return result


def run_benchmark(*, quick: bool, jobs: int, command: str) -> dict[str, Any]:
    """Every spatial case with every controller; the results file's content."""
    jobs_list = [(case, controller, quick) for case in CASES for controller in CONTROLLERS]
    start = time.perf_counter()
    runs = parallel_map(_simulate, jobs_list, jobs)
    wall = time.perf_counter() - start
    return {
        "benchmark": "spatial",
        "quick": quick,
        "command": command,
        "machine": machine(),
        "jobs": jobs,
        "scenario_sha256": scenario_sha256(CASES),
        "runs": runs,
        "acceptance": acceptance(runs),
        "timing": {"wall_s": wall, "per_run_s": summarize([r["wall_s"] for r in runs])},
    }


def _g(value: float) -> str:
    return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"


TABLE_HEADER = (
    "case",
    "controller",
    "RMS / max position error [mm]",
    "RMS orientation error [mrad]",
    "RMS force error |F| [N]",
    "RMS torque error |T| [N m]",
    "final mass [kg] (actual)",
    "mass error, last 3 s: mean / max [%]",
)


def format_table(data: dict[str, Any]) -> str:
    """The markdown table of a results file, then one acceptance line per case."""
    lines = ["| " + " | ".join(TABLE_HEADER) + " |", "|" + " --- |" * len(TABLE_HEADER)]
    for record in data["runs"]:
        if record["diverged"]:
            cells = [f"diverged at {record['diverged_at_s']:.2f} s"] + ["-"] * 5
        else:
            mass = record["parameters"]["object.mass"]
            cells = [
                f"{_g(1e3 * record['rms_position_error_m'])} /"
                f" {_g(1e3 * record['max_position_error_m'])}",
                _g(1e3 * record["rms_orientation_error_rad"]),
                _g(record["rms_force_norm_N"]),
                _g(record["rms_torque_norm_Nm"]),
                f"{mass['estimate_final']:.4g} ({mass['actual_final']:g})",
                f"{100 * record['mass_error_band']['mean']:.2g} /"
                f" {100 * record['mass_error_band']['max']:.2g}",
            ]
        lines.append("| " + " | ".join([record["case"], record["controller"], *cells]) + " |")
    lines.append("")
    if data["quick"]:
        lines.append(f"- acceptance not evaluated: --quick runs only {QUICK_DURATION} s")
        return "\n".join(lines)
    for case, entry in data["acceptance"].items():
        if "reason" in entry:
            lines.append(f"- {case}: FAILED ({entry['reason']})")
            continue
        lines.append(
            f"- {case}: inverse-dynamics / adaptive-robust = {entry['position_ratio']:.3g}x"
            f" (position), {entry['force_ratio']:.3g}x (force), {entry['torque_ratio']:.3g}x"
            f" (torque); final mass error {100 * entry['mass_relative_error']:.2g} %:"
            f" {'passed' if entry['passed'] else 'FAILED'} (needs >= {REQUIRED_RATIO:g}x and"
            f" <= {100 * REQUIRED_MASS_ERROR:g} %)"
        )
    return "\n".join(lines)


def readme_region(data: dict[str, Any]) -> str:
    """What README holds between the markers: one provenance line, a blank line, the table."""
    return f"{provenance(data, 'runs of 10 s')}\n\n{format_table(data)}"


def readme_current(readme: Path = README) -> str:
    """The text between README's markers (without the newlines next to them)."""
    return readme_region_text(readme, MARKER_START, MARKER_END)


def update_readme(region: str, readme: Path = README) -> None:
    """Replace what README holds between the markers with ``region``."""
    write_readme_region(readme, MARKER_START, MARKER_END, region)


def _comparable(data: dict[str, Any]) -> dict[str, Any]:
    runs = {f"{r['case']}/{r['controller']}": r for r in data["runs"]}
    return {"runs": runs, "acceptance": data["acceptance"]}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = results_parser(__doc__, "first 0.3 s only (numbers moot)")
    parser.add_argument("--markdown", action="store_true", help="print README's region only")
    parser.add_argument("--update-readme", action="store_true", help="write the table into README")
    args = parser.parse_args(argv)
    if args.load:
        data = load_json(args.load)
    else:
        data = run_benchmark(
            quick=args.quick, jobs=args.jobs, command=command_line("spatial.py", argv)
        )
    if args.update_readme and data["quick"]:
        parser.error("--update-readme needs a full run, not --quick")
    region = readme_region(data)
    print(region if args.markdown else format_table(data))
    if not args.markdown:
        print(f"\nwall {data['timing']['wall_s']:.1f} s ({len(data['runs'])} runs)")
    if args.save:
        save_json(args.save, data)
    if args.update_readme:
        update_readme(region)
    print_changes(args.compare, data, _comparable)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
