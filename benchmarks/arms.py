"""Any arm: issue 15's acceptance cases, ur5_box with only the arms and bases changed.

Each case is a scenario of ``coopctrl/scenarios/arms/`` (UR3, UR10, xArm7, Z1, a UR10
leader with an xArm7 follower, Baxter's two arms from one URDF) that takes IK seeds, held
joints, box frames from the arms and gives its pulses as joint accelerations. For each:
the path check's result, the build time (what a new user waits for before the first
period: models, start poses, path check), the 10 s adaptive-robust run's wall time, and
the final relative error of the mass estimate (acceptance: within 5 %). Kinova's
continuous joints are taken as angles (coopctrl.robots.continuous_as_angles). Results go to
``benchmarks/results/arms.json``.

``setup_s`` is what a new user waits for before the first period (build_run: models,
start poses, path check); ``run_wall_s`` is one ``execute`` (it builds again, checks eq 34
along the path and simulates 10 s). README's "Any arm" table is ``--markdown`` of the
committed results; tests/test_benchmarks.py keeps them equal.

Usage:
    .venv/bin/python benchmarks/arms.py --save benchmarks/results/arms.json
    .venv/bin/python benchmarks/arms.py --load benchmarks/results/arms.json --markdown
    .venv/bin/python benchmarks/arms.py --quick      # first 0.3 s of each run only
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from typing import Any

from _common import command_line, load_json, machine, save_json

from coopctrl.build import build_run
from coopctrl.errors import CoopCtrlError
from coopctrl.experiment import execute
from coopctrl.progress import Progress
from coopctrl.scenario import load_scenario

#: The acceptance cases: scenario (below coopctrl/scenarios/) by label.
CASES = {
    "ur3": "arms/ur3_box",
    "ur10": "arms/ur10_box",
    "kinova": "arms/kinova_box",
    "xarm7": "arms/xarm7_box",
    "z1": "arms/z1_box",
    "ur10+xarm7": "arms/ur10_xarm7_box",
    "baxter": "arms/baxter_box",
}
MASS_TOLERANCE = 0.05  # acceptance: final mass estimate within 5 % of the truth
QUICK_DURATION = 0.3  # [s]


def run_case(scenario_name: str, duration: float | None) -> dict[str, Any]:
    """Build (timed), path check, run (timed) one case; what failed, if anything."""
    row: dict[str, Any] = {"scenario": scenario_name}
    start = time.perf_counter()
    try:
        scenario = load_scenario(scenario_name)
        run = build_run(scenario)
    except CoopCtrlError as error:
        row.update(path_check="failed", error=" ".join(str(error).split()))
        row["setup_s"] = time.perf_counter() - start
        return row
    row["setup_s"] = time.perf_counter() - start
    row["path_check"] = "passed"
    row["min_manipulability"] = run.path_report.min_manipulability
    row["min_joint_margin_rad"] = run.path_report.min_joint_margin_rad
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = execute(scenario, "adaptive-robust", duration=duration)
    row["run_wall_s"] = time.perf_counter() - start
    row["warnings"] = [" ".join(str(w.message).split()) for w in caught]
    row["diverged"] = result.diverged
    if result.diverged:
        row["error"] = result.message
        return row
    error = result.metrics["parameters"]["object.mass"]["relative_error_final"]
    row["mass_relative_error_final"] = error
    row["accepted"] = bool(error <= MASS_TOLERANCE)
    return row


def markdown(data: dict[str, Any]) -> str:
    """README's table of a results file."""
    lines = [
        f"Measured with `{data['command']}` on {data['machine']['cpu']}"
        f" ({data['machine']['cores']} cores), coopctrl at {data['machine']['commit'][:7]}.",
        "",
        "| case | scenario | path check | mass error [%] | setup [s] | run [s] |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for label, row in data["cases"].items():
        if "not_runnable" in row:
            lines.append(f"| {label} | - | not runnable: {row['not_runnable']} | - | - | - |")
            continue
        error = row.get("mass_relative_error_final")
        shown = "-" if error is None else f"{100 * error:.2f}"
        run = f"{row['run_wall_s']:.1f}" if "run_wall_s" in row else "-"
        lines.append(
            f"| {label} | `{row['scenario']}` | {row['path_check']} | {shown} |"
            f" {row['setup_s']:.1f} | {run} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--save", help="write the results JSON here")
    parser.add_argument("--load", help="read a results JSON instead of running")
    parser.add_argument("--markdown", action="store_true", help="print README's table")
    parser.add_argument("--quick", action="store_true", help="first 0.3 s of each run only")
    args = parser.parse_args(argv)
    if args.load:
        data = load_json(args.load)
        print(markdown(data) if args.markdown else data)
        return 0
    duration = QUICK_DURATION if args.quick else None
    rows = {}
    with Progress(len(CASES), "arms", unit="case") as bar:
        for label, name in CASES.items():
            rows[label] = run_case(name, duration)
            bar.update()
    for label, row in rows.items():
        if "mass_relative_error_final" in row:
            print(
                f"{label:<12} mass error {100 * row['mass_relative_error_final']:.2f} %,"
                f" setup {row['setup_s']:.1f} s, run {row['run_wall_s']:.1f} s"
            )
        else:
            print(f"{label:<12} {row.get('error') or row.get('not_runnable')}")
    if args.save:
        save_json(
            args.save,
            {
                "command": command_line("arms.py", sys.argv[1:] if argv is None else argv),
                "machine": machine(),
                "quick": args.quick,
                "mass_tolerance": MASS_TOLERANCE,
                "cases": rows,
            },
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
