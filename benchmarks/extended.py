"""Issue 14's acceptance for the controller ``extended``, measured against adaptive-robust.

Sections (``--section NAME``, repeatable; default all but ``grid``):

- ``paper``: fig2 and fig3, RMS force errors (F_x, F_y <= 0.3 N, T_z <= 0.06 N m) and RMS
  position error (<= 1 mm); with variants that show why the defaults are what they are
  (the follower's b2 at the paper's four's 200, the gate on eq 29's term too).
- ``offgrid``: six objects off the estimation grid, 1.5 kg to 60 kg, from the
  scenario's initial estimates (fig2: 14 kg, 2 kg m^2; fig3: known, then +30 % at 2 s):
  mass and Izz within 2 % at 10 s.
- ``spatial``: ur5_box and panda_box as shipped (mass adapted) and with the box's
  principal moments adapted too: mass within 2 % over the whole last 3 s, inertia within
  10 % at the end.
- ``shipped``: fig2-follower (the other shipped scenarios are in ``paper`` and
  ``spatial``): nothing diverges where adaptive-robust does not.
- ``noise``: fig2 and fig3 with force-sensor noise of 0.03 N / 0.003 N m standard
  deviation (the scenario's ``uncertainty.force_noise``, ``torque_noise`` and ``seed``:
  added to the measured wrench by the core; the measured rate stays the plant's), errors
  against the plant's TRUE wrench, which the log keeps; three seeds.
- ``grid``: the 5 x 5 estimation grid is ``benchmarks/estimation.py --controller
  extended`` (116 runs); this script does not repeat it.

Every run counts the logged estimates that are not physically consistent
(:func:`coopctrl.control.consistency.consistency_violations`) and the periods in which
the projection acted. ``extended`` runs in the core (core/extended.hpp), which calls
the projection back in Python in the periods an estimate leaves the consistent set.

``--figure DIR`` also runs fig2 and fig3 with both controllers once more and writes
``DIR/extended_vs_adaptive_robust.png``: force errors, position errors and estimates of
adaptive-robust against extended, disturbance windows shaded.

Usage:
    .venv/bin/python benchmarks/extended.py --save benchmarks/results/extended.json
    .venv/bin/python benchmarks/extended.py --section paper --jobs 1
    .venv/bin/python benchmarks/extended.py --load benchmarks/results/extended.json
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from _common import command_line, load_json, machine, parallel_map, results_parser, save_json

from coopctrl.build import build_run
from coopctrl.control.consistency import consistency_violations
from coopctrl.metrics import compute_metrics
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate

CONTROLLERS = ("adaptive-robust", "extended")
#: Force-sensor noise standard deviation [N, N m] per component: 1 % of the 3 N squeeze.
NOISE = ("uncertainty.force_noise=0.03", "uncertainty.torque_noise=0.003")
SEEDS = (0, 1, 2)
#: Objects off the grid (mass [kg], Izz [kg m^2]); Izz about 0.15 m^2 times the mass.
OFF_GRID = ((1.5, 0.225), (2.5, 0.4), (7.0, 1.0), (25.0, 5.0), (50.0, 7.5), (60.0, 9.0))
INERTIA = '["object.mass", "object.Ixx", "object.Iyy", "object.Izz"]'
#: The spatial boxes with their principal moments adapted too, from the URDF's solid box
#: (the controller's model) towards the truth of [object].
SPATIAL_INERTIA = {
    "ur5_box": (
        f"estimate.parameters={INERTIA}",
        "estimate.initial=[3.0, 0.02667, 0.04333, 0.04333]",
        "estimate.rates=[30.0, 0.1, 0.1, 0.1]",
    ),
    "panda_box": (
        f"estimate.parameters={INERTIA}",
        "estimate.initial=[2.1, 0.01667, 0.02708, 0.02708]",
        "estimate.rates=[30.0, 0.1, 0.1, 0.1]",
    ),
}
SECTIONS = ("paper", "offgrid", "spatial", "shipped", "noise")


def _plan(sections: Sequence[str]) -> list[dict[str, Any]]:
    plan: list[dict[str, Any]] = []

    def add(section, label, case, controller, overrides=(), seed=None):
        plan.append(
            {
                "section": section,
                "label": label,
                "case": case,
                "controller": controller,
                "overrides": list(overrides),
                "seed": seed,
            }
        )

    if "paper" in sections:
        for case in ("fig2", "fig3"):
            for controller in CONTROLLERS:
                add("paper", case, case, controller)
            add("paper", f"{case} b2=200", case, "extended", ["extended.robust.follower.b2=200"])
            add("paper", f"{case} gate_adaptive", case, "extended", ["extended.gate_adaptive=true"])
    if "offgrid" in sections:
        for mass, Izz in OFF_GRID:
            truth = [f"object.mass={mass!r}", f"object.Izz={Izz!r}"]
            step = [f"object.step.mass={1.3 * mass!r}", f"object.step.Izz={1.3 * Izz!r}"]
            for controller in CONTROLLERS:
                add("offgrid", f"fig2 {mass:g} kg", "fig2", controller, truth)
                add("offgrid", f"fig3 {mass:g} kg", "fig3", controller, truth + step)
    if "spatial" in sections:
        for case, inertia in SPATIAL_INERTIA.items():
            for controller in CONTROLLERS:
                add("spatial", case, case, controller)
                add("spatial", f"{case} inertia", case, controller, inertia)
    if "shipped" in sections:
        for controller in CONTROLLERS:
            add("shipped", "fig2-follower", "fig2-follower", controller)
    if "noise" in sections:
        for case in ("fig2", "fig3"):
            for controller in CONTROLLERS:
                for seed in SEEDS:
                    seeded = (*NOISE, f"uncertainty.seed={seed}")
                    add("noise", f"{case} noise", case, controller, seeded, seed)
    return plan


def measure(item: dict[str, Any]) -> dict[str, Any]:
    """One run: its metrics, the acceptance quantities, the consistency count."""
    warnings.simplefilter("ignore", RuntimeWarning)
    config = load_scenario(item["case"], item["overrides"])
    run = build_run(config, item["controller"])
    task = run.plant.system.task
    start = time.perf_counter()
    log = simulate(run.plant, run.controller, run.duration)
    wall = time.perf_counter() - start
    signals = log.arrays()
    result: dict[str, Any] = {**item, "wall_s": wall, "diverged": log.diverged}
    if log.diverged:
        result["message"] = log.message
        return result
    signals["object_pose_desired"] = np.array(
        [run.object_path.evaluate(t)[0] for t in signals["t"]]
    )
    names = list(run.controller.parameters.names)
    metrics = compute_metrics(signals, names, task.wrench_labels, False, task)
    t, estimate, truth = signals["t"], signals["estimate"], signals["true_parameters"]
    last = t >= t[-1] - 3.0
    relative = np.abs(estimate - truth) / np.abs(truth)
    if item.get("keep"):
        error = task.position_error(signals["object_pose"], signals["object_pose_desired"])
        rows = slice(None, None, 5)
        result["trajectory"] = {
            "t": t[rows],
            "force_error": (signals["wrench"] - signals["wrench_desired"])[rows],
            "position_error": error[rows],
            "estimate": estimate[rows],
            "true_parameters": truth[rows],
            "names": names,
            "labels": list(task.wrench_labels),
            "windows": run.disturbance_windows,
        }
    result.update(
        rms_position_error_m=metrics["rms_position_error_m"],
        max_position_error_m=metrics["max_position_error_m"],
        rms_force_error=metrics["rms_force_error"],
        rms_force_error_norm=metrics["rms_force_error_norm"],
        parameters={
            name: {
                "actual": float(truth[-1, i]),
                "final": float(estimate[-1, i]),
                "relative_error_final": float(relative[-1, i]),
                "relative_error_last_3s_max": float(relative[last, i].max()),
                "range": [float(estimate[:, i].min()), float(estimate[:, i].max())],
            }
            for i, name in enumerate(names)
        },
        consistency_violations=consistency_violations(
            run.controller.parameters, run.controller.system, estimate
        ),
        projections=getattr(run.controller.law, "projections", None),
        true_wrench=True,  # the log keeps the plant's wrench, whatever the sensor reported
    )
    return result


# ------------------------------------------------------------------------ acceptance


def _find(runs, section, label, controller, seed=None):
    for r in runs:
        if (r["section"], r["label"], r["controller"], r["seed"]) == (
            section,
            label,
            controller,
            seed,
        ):
            return r
    return None


def acceptance(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each target of issue 14 this script measures: value, limit, met or not."""
    rows = []

    def check(target, value, limit, met):
        rows.append({"target": target, "value": value, "limit": limit, "met": bool(met)})

    for case in ("fig2", "fig3"):
        r = _find(runs, "paper", case, "extended")
        if r is None:
            continue
        if r["diverged"]:
            check(f"{case}: runs", "diverged", "-", False)
            continue
        f = r["rms_force_error"]
        check(f"{case}: RMS F_x [N]", f["F_x"], 0.3, f["F_x"] <= 0.3)
        check(f"{case}: RMS F_y [N]", f["F_y"], 0.3, f["F_y"] <= 0.3)
        check(f"{case}: RMS T_z [N m]", f["T_z"], 0.06, f["T_z"] <= 0.06)
        check(
            f"{case}: RMS position [mm]",
            1e3 * r["rms_position_error_m"],
            1.0,
            r["rms_position_error_m"] <= 1e-3,
        )
    off = [r for r in runs if r["section"] == "offgrid" and r["controller"] == "extended"]
    if off:
        within = [
            r
            for r in off
            if not r["diverged"]
            and all(p["relative_error_final"] <= 0.02 for p in r["parameters"].values())
        ]
        check(
            "off-grid objects with mass and Izz within 2 % at 10 s",
            len(within),
            6,
            len({r["label"].split(" ", 1)[1] for r in within}) >= 6,
        )
    for case in SPATIAL_INERTIA:
        for label in (case, f"{case} inertia"):
            r = _find(runs, "spatial", label, "extended")
            if r is None:
                continue
            if r["diverged"]:
                check(f"{label}: runs", "diverged", "-", False)
                continue
            mass = r["parameters"]["object.mass"]["relative_error_last_3s_max"]
            check(f"{label}: mass error over the last 3 s, max [%]", 100 * mass, 2.0, mass <= 0.02)
            for name, p in r["parameters"].items():
                if name != "object.mass":
                    check(
                        f"{label}: {name} final error [%]",
                        100 * p["relative_error_final"],
                        10.0,
                        p["relative_error_final"] <= 0.10,
                    )
    extended = [r for r in runs if r["controller"] == "extended" and not r["diverged"]]
    violations = sum(r["consistency_violations"] for r in extended)
    check("physically inconsistent logged estimates (extended)", violations, 0, violations == 0)
    bad = []
    for r in runs:
        if r["controller"] != "extended" or not r["diverged"]:
            continue
        twin = _find(runs, r["section"], r["label"], "adaptive-robust", r["seed"])
        if twin is not None and not twin["diverged"]:
            bad.append(r["label"])
    check("runs where extended diverges and adaptive-robust does not", len(bad), 0, not bad)
    for case in ("fig2", "fig3"):
        clean = _find(runs, "paper", case, "extended")
        noisy = [
            r
            for r in runs
            if r["section"] == "noise"
            and r["label"] == f"{case} noise"
            and r["controller"] == "extended"
        ]
        if clean is None or not noisy or clean["diverged"] or any(r["diverged"] for r in noisy):
            continue
        for label in clean["rms_force_error"]:
            worst = max(r["rms_force_error"][label] for r in noisy)
            ratio = worst / clean["rms_force_error"][label]
            check(
                f"{case} noise: RMS {label} against the true wrench / noiseless",
                ratio,
                2.0,
                ratio <= 2.0,
            )
        for name, p in clean["parameters"].items():
            worst = max(r["parameters"][name]["relative_error_final"] for r in noisy)
            ratio = worst / p["relative_error_final"] if p["relative_error_final"] else float("inf")
            check(
                f"{case} noise: {name} final error {100 * worst:.3f} % /"
                f" noiseless {100 * p['relative_error_final']:.4f} %",
                ratio,
                2.0,
                ratio <= 2.0,
            )
            # Not the target, beside it: the noisy error itself, in percent.
            check(f"{case} noise: {name} final error [%]", 100 * worst, 0.1, worst <= 0.001)
    return rows


# ---------------------------------------------------------------------------- tables


def _format_run(r: dict[str, Any]) -> str:
    head = f"{r['section']:8} {r['label']:20} {r['controller']:16}"
    if r["seed"] is not None:
        head += f" seed {r['seed']}"
    if r["diverged"]:
        return f"{head} diverged: {r['message']}"
    force = " ".join(f"{k} {v:.3f}" for k, v in r["rms_force_error"].items())
    estimates = " ".join(
        f"{name.split('.', 1)[1]} {p['final']:.4g} ({100 * p['relative_error_final']:.2f} %,"
        f" last 3 s {100 * p['relative_error_last_3s_max']:.2f} %)"
        for name, p in r["parameters"].items()
    )
    return (
        f"{head} pos {1e3 * r['rms_position_error_m']:.3f}/{1e3 * r['max_position_error_m']:.2f}"
        f" mm | {force} | {estimates} | inconsistent {r['consistency_violations']},"
        f" projected {r['projections']} | {r['wall_s']:.0f} s"
    )


def format_report(data: dict[str, Any]) -> str:
    lines = [_format_run(r) for r in data["runs"]]
    lines.append("")
    lines.append("acceptance (issue 14):")
    for row in data["acceptance"]:
        value = row["value"]
        shown = f"{value:.4g}" if isinstance(value, float) else str(value)
        lines.append(
            f"  {'met   ' if row['met'] else 'MISSED'} {row['target']}: {shown}"
            f" (limit {row['limit']})"
        )
    return "\n".join(lines)


def plot_comparison(runs: list[dict[str, Any]], path) -> None:
    """adaptive-robust against extended on fig2 and fig3: forces, position, estimates."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = ("fig2", "fig3")
    figure, axes = plt.subplots(5, 2, figsize=(12, 13), sharex=True)
    colours = {"adaptive-robust": "tab:orange", "extended": "tab:blue"}
    for column, case in enumerate(cases):
        for r in runs:
            if r["case"] != case or "trajectory" not in r:
                continue
            data, colour = r["trajectory"], colours[r["controller"]]
            t = data["t"]
            for row, label in enumerate(("F_x", "F_y", "T_z")):
                index = data["labels"].index(label)
                axes[row, column].plot(
                    t, data["force_error"][:, index], colour, lw=0.8, label=r["controller"]
                )
                axes[row, column].set_ylabel(f"{label} error [{'N m' if label == 'T_z' else 'N'}]")
            axes[3, column].semilogy(
                t,
                1e3 * np.maximum(data["position_error"], 1e-6),
                colour,
                lw=0.8,
                label=r["controller"],
            )
            axes[3, column].set_ylabel("position error [mm]")
            for index, name in enumerate(data["names"]):
                relative = data["estimate"][:, index] / data["true_parameters"][:, index]
                style = "-" if index == 0 else "--"
                axes[4, column].plot(
                    t,
                    relative,
                    colour,
                    ls=style,
                    lw=0.9,
                    label=f"{r['controller']}: {name.split('.', 1)[1]}",
                )
            for start, end, _ in data["windows"]:
                for axis in axes[:, column]:
                    axis.axvspan(start, end, color="tab:red", alpha=0.06, lw=0)
        axes[4, column].set_ylabel("estimate / truth")
        # Every estimate in view (adaptive-robust's swings too), within 0..3 times the truth.
        low, high = axes[4, column].get_ylim()
        axes[4, column].set_ylim(max(low, 0.0), min(high, 3.0))
        axes[4, column].set_xlabel("t [s]")
        axes[0, column].set_title(f"{case}: adaptive-robust against extended")
        for axis in axes[:, column]:
            axis.grid(alpha=0.3)
        axes[0, column].legend(fontsize=8)
        axes[4, column].legend(fontsize=7, ncol=2)
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = results_parser(__doc__, "0.3 s runs that only prove the script works")
    parser.add_argument("--section", action="append", choices=SECTIONS, help="run only these")
    parser.add_argument("--figure", type=Path, help="write the comparison figure here")
    args = parser.parse_args(argv)
    if args.load:
        data = load_json(args.load)
    else:
        plan = _plan(args.section or SECTIONS)
        if args.quick:
            for item in plan:
                item["overrides"].append("duration=0.3")
        start = time.perf_counter()
        runs = parallel_map(measure, plan, args.jobs)
        data = {
            "benchmark": "extended",
            "command": command_line("extended.py", argv),
            "machine": machine(),
            "jobs": args.jobs,
            "noise": NOISE,
            "runs": runs,
            "acceptance": acceptance(runs),
            "timing": {"wall_s": time.perf_counter() - start},
        }
    print(format_report(data))
    if args.save:
        save_json(args.save, data)
    if args.figure:
        plan = [
            {
                "section": "figure",
                "label": case,
                "case": case,
                "controller": controller,
                "overrides": [],
                "seed": None,
                "keep": True,
            }
            for case in ("fig2", "fig3")
            for controller in CONTROLLERS
        ]
        args.figure.mkdir(parents=True, exist_ok=True)
        path = args.figure / "extended_vs_adaptive_robust.png"
        plot_comparison(parallel_map(measure, plan, args.jobs), path)
        print(f"figure -> {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
