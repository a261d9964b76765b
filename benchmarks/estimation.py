"""Estimated against actual object parameters, over a grid of true values and adaptive gains.

Runs ``adaptive-robust`` on both paper cases for every true object (mass 4..40 kg, Izz
0.6..6 kg m^2: a fifth to twice the paper's 20 kg and 3 kg m^2, the paper's values in the
middle) and every ratio r in RATIOS:

- case 1 (fig2, unknown): the initial estimate is r times the truth (the shipped fig2 is
  r = 0.7: 14 kg and 2 kg m^2 for 20 kg and 3 kg m^2);
- case 2 (fig3, known then a step): the controller starts at the truth ("known") and the
  object steps to r times its initial values at 2 s (the shipped fig3 is r = 1.3).

The update rates (Gamma^-1) are the scenario's, the same for every true object. For each
run: final estimate, relative error, the time after which the estimate stays within 5 %
of the truth (counted from the start in case 1, from the step in case 2) and the peak
tracking error of the object's centre. A run that diverges is reported as diverged, with
no numbers. Then a sweep of Gamma^-1 (the scenario's rates times RATE_FACTORS, and the
paper's gains of section 6) at the paper's object shows convergence time against
overshoot, for fig2 also without its pulse disturbances (which the adaptive law partly
absorbs into the estimates) and for fig3.

Usage:
    .venv/bin/python benchmarks/estimation.py --save benchmarks/results/estimation.json \\
        --out benchmarks/results                           # full grid, JSON + PNG figures
    .venv/bin/python benchmarks/estimation.py --save new.json \\
        --compare benchmarks/results/estimation.json       # what changed
    .venv/bin/python benchmarks/estimation.py --load benchmarks/results/estimation.json
    .venv/bin/python benchmarks/estimation.py --quick --out /tmp/est   # smoke run

The runs go through ``coopctrl.sweep`` (one sweep case per distinct run, with progress
and an ETA on stderr); ``--runs DIR`` keeps its run folders and table there, and a rerun
into the same folder resumes. ``--jobs N`` worker processes (default 2). ``--out DIR``
writes ``estimated_vs_actual.png`` (identity dashed), ``estimate_trajectories.png``
(estimates against time for each gain of the sweep, as the paper's Fig. 2c / 3c;
disturbance windows shaded) and ``gain_tradeoff.png``. The full run is 116 simulations
of 10 s (about 70 s on 2 cores at about 1.1 s each on the compiled loop); ``--quick``
runs a 0.3 s smoke grid whose numbers mean nothing.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from _common import (
    CASES,
    TRAJECTORY_KEYS,
    case_config,
    command_line,
    control_period,
    load_json,
    machine,
    print_changes,
    results_parser,
    save_json,
    scenario_sha256,
    summarize,
)

from coopctrl.control import CONTROLLERS
from coopctrl.runio import load_run
from coopctrl.scenario import Scenario, parse_value
from coopctrl.sweep import RUNS, run_sweep

CONTROLLER = "adaptive-robust"
PARAMETERS = ("object.mass", "object.Izz")
MASSES = (4.0, 10.0, 20.0, 30.0, 40.0)  # [kg] true object mass
INERTIAS = (0.6, 1.5, 3.0, 4.5, 6.0)  # [kg m^2] true object Izz
#: Case 1: initial estimate / truth. Case 2: stepped value / initial value.
RATIOS = (0.7, 1.3)
RATE_FACTORS = (0.1, 0.3, 1.0, 3.0, 10.0)  # Gamma^-1 = factor x the scenario's rates
#: Section 6's "adaptive gains" for mass and inertia (Fig. 2c, Fig. 3c).
PAPER_RATES = {"fig2": (14.5, 3.0), "fig3": (33.0, 3.7)}
#: The sweep's object and ratio: the shipped scenario (20 kg, 3 kg m^2).
SWEEP_TRUTH = (20.0, 3.0)
SWEEP_RATIO = {"fig2": 0.7, "fig3": 1.3}
#: The sweeps: name -> (case, extra overrides). fig2's pulses push the estimates away
#: (the adaptive law absorbs part of the disturbance), so case 1 is also swept without them.
SWEEPS = {
    "fig2": ("fig2", ()),
    "fig2 without pulses": ("fig2", ("disturbance=[]",)),
    "fig3": ("fig3", ()),
}
TOLERANCE = 0.05  # the band of "within 5 %"
QUICK = {
    "masses": (10.0, 20.0),
    "inertias": (3.0,),
    "ratios": (0.7,),
    "rate_factors": (1.0, 10.0),
}
PLOT_EVERY = 10  # keep every 10th logged row of a sweep run for the trajectory figure
DPI = 100


def _grid(quick: bool) -> dict[str, tuple[float, ...]]:
    if quick:
        return QUICK
    return {"masses": MASSES, "inertias": INERTIAS, "ratios": RATIOS, "rate_factors": RATE_FACTORS}


def _overrides(
    case: str, mass: float, Izz: float, ratio: float, rates: Sequence[float] | None = None
) -> tuple[str, ...]:
    values = [f"object.mass={mass!r}", f"object.Izz={Izz!r}"]
    if case == "fig2":
        values.append(f"estimate.initial=[{ratio * mass!r}, {ratio * Izz!r}]")
    else:
        values += [f"object.step.mass={ratio * mass!r}", f"object.step.Izz={ratio * Izz!r}"]
    if rates is not None:
        values.append(f"estimate.rates=[{rates[0]!r}, {rates[1]!r}]")
    return tuple(values)


def _change_time(config: Scenario) -> float:
    """When the truth last changes: the parameter step, else the start."""
    step = config.object.step
    return step.t if step is not None else 0.0


def overshoot(t: np.ndarray, estimate: np.ndarray, truth: np.ndarray, t_change: float) -> float:
    """Largest excursion past the final truth after ``t_change``, relative to the truth."""
    after = t >= t_change - 1e-9
    path, actual = estimate[after], truth[-1]
    direction = np.sign(actual - path[0])
    return max(0.0, float(np.max(direction * (path - actual)))) / abs(actual)


def _record(metrics: dict[str, Any], signals: dict | None, config: Scenario) -> dict[str, Any]:
    """A run's numbers as the results file reports them (``signals``: its trajectory)."""
    t_change = _change_time(config)
    result: dict[str, Any] = {"diverged": bool(metrics["diverged"])}
    result["consistency_violations"] = metrics.get("consistency_violations", 0)
    if result["diverged"]:
        result["diverged_at_s"] = metrics.get("steps", 0) * control_period(config)
        result["message"] = metrics.get("message", "")
        return result
    result["max_position_error_m"] = metrics["max_position_error_m"]
    result["rms_position_error_m"] = metrics["rms_position_error_m"]
    if "eq34_warning" in metrics:
        result["eq34_warning"] = metrics["eq34_warning"]
    result["parameters"] = {}
    for index, name in enumerate(PARAMETERS):
        values = metrics["parameters"][name]
        settled = values["time_within_5_percent_s"]
        entry = {
            "actual": values["actual_final"],
            "initial": values["estimate_initial"],
            "final": values["estimate_final"],
            "relative_error": values["relative_error_final"],
            "time_within_5_percent_s": None if settled is None else settled - t_change,
        }
        if signals is not None:
            estimate = signals["estimate"][:, index]
            entry["overshoot"] = overshoot(
                signals["t"], estimate, signals["true_parameters"][:, index], t_change
            )
            entry["range"] = [float(estimate.min()), float(estimate.max())]
        result["parameters"][name] = entry
    if signals is not None:
        rows = slice(None, None, PLOT_EVERY)
        result["trajectory"] = {key: signals[key][rows] for key in TRAJECTORY_KEYS}
    return result


def _case_label(case: str, overrides: Sequence[str]) -> str:
    """A sweep case's label for one distinct run: the case and a hash of its overrides."""
    digest = hashlib.sha256("\n".join(overrides).encode()).hexdigest()[:10]
    return f"{case}-{digest}"


def sweep_spec(keys: list[tuple[str, tuple[str, ...]]], controller: str, quick: bool) -> dict:
    """One sweep case per distinct run: its base scenario and its overrides."""
    cases = []
    for case, overrides in keys:
        config = case_config(case, quick=quick)
        base = ["duration=" + repr(config.duration)] if quick else []
        if quick and config.object.step is not None:
            base.append(f"object.step.t={config.object.step.t!r}")
        changes = dict(_pairs([*base, *overrides]))
        cases.append({"label": _case_label(case, overrides), "scenario": case, "set": changes})
    return {"name": "estimation", "scenario": CASES[0], "controllers": [controller], "case": cases}


def _pairs(overrides: Sequence[str]) -> list[tuple[str, Any]]:
    """``key=value`` overrides as (key, value), values read as the scenario reads them."""
    pairs = []
    for text in overrides:
        key, _, value = text.partition("=")
        pairs.append((key, parse_value(value)))
    return pairs


def _simulate_all(
    wanted: dict[tuple[str, tuple[str, ...]], bool],
    controller: str,
    quick: bool,
    jobs: int,
    runs: Path,
) -> dict[tuple[str, tuple[str, ...]], dict[str, Any]]:
    """Every distinct run through ``coopctrl.sweep`` (into ``runs``): its record and wall time.

    The runs whose estimates are kept (the gain sweeps) go first, with trajectories; the
    grid's runs then skip those already done (a grid point that is also a sweep point).
    """
    results: dict[tuple[str, tuple[str, ...]], dict[str, Any]] = {}
    for keep in (True, False):
        keys = [key for key, trajectory in wanted.items() if trajectory is keep]
        if not keys:
            continue
        table = run_sweep(sweep_spec(keys, controller, quick), runs, jobs=jobs, trajectories=keep)
        by_label = {row["case"]: row for row in table.to_dict("records")}
        for case, overrides in keys:
            row = by_label[_case_label(case, overrides)]
            if row["status"] not in ("ok", "diverged"):
                raise SystemExit(f"run {row['id']} was {row['status']}: {row['reason']}")
            folder = runs / RUNS / row["id"]
            record = load_run(folder, allow_diverged=True)
            config = case_config(case, overrides, quick=quick)
            signals = record.signals if keep and not record.diverged else None
            results[case, overrides] = _record(record.metrics, signals, config) | {
                "wall_s": row["wall_s"]
            }
    return results


def plan_runs(quick: bool) -> list[dict[str, Any]]:
    """Every record the benchmark reports, with the (case, overrides) that produce it."""
    grid = _grid(quick)
    plan = []
    for case in CASES:
        for mass in grid["masses"]:
            for Izz in grid["inertias"]:
                for ratio in grid["ratios"]:
                    run_key = (case, _overrides(case, mass, Izz, ratio))
                    plan.append(
                        {"kind": "grid", "case": case, "mass": mass, "Izz": Izz, "ratio": ratio}
                        | {"run_key": run_key}
                    )
    for name, (case, extra) in SWEEPS.items():
        base = list(case_config(case).estimate.rates)
        sweep = [(f"x{f:g}", f, [f * rate for rate in base]) for f in grid["rate_factors"]]
        sweep.append(("paper", None, list(PAPER_RATES[case])))
        mass, Izz = SWEEP_TRUTH
        ratio = SWEEP_RATIO[case]
        for label, factor, rates in sweep:
            # Factor 1 leaves the rates alone: the same run as its grid point, if any.
            overrides = _overrides(case, mass, Izz, ratio, None if factor == 1.0 else rates)
            plan.append(
                {
                    "kind": "gains",
                    "sweep": name,
                    "case": case,
                    "mass": mass,
                    "Izz": Izz,
                    "ratio": ratio,
                    "label": label,
                    "rate_factor": factor,
                    "rates": rates,
                    "rate_factors": [rate / b for rate, b in zip(rates, base, strict=True)],
                    "run_key": (case, (*extra, *overrides)),
                }
            )
    return plan


def run_benchmark(
    *, quick: bool, jobs: int, command: str, controller: str = CONTROLLER, runs: Path | None = None
) -> tuple[dict[str, Any], dict]:
    """The results file's content and the sweep's estimate trajectories (for the figures).

    The runs go through ``coopctrl.sweep``: into ``runs`` (kept, and resumed when run
    again), or a temporary folder.
    """
    plan = plan_runs(quick)
    # Each distinct run is simulated once; a sweep point keeps its trajectory.
    wanted: dict[tuple[str, tuple[str, ...]], bool] = {}
    for item in plan:
        wanted[item["run_key"]] = wanted.get(item["run_key"], False) or item["kind"] == "gains"
    start = time.perf_counter()
    if runs is None:
        with tempfile.TemporaryDirectory(prefix="coopctrl-estimation-") as folder:
            results = _simulate_all(wanted, controller, quick, jobs, Path(folder))
    else:
        results = _simulate_all(wanted, controller, quick, jobs, runs)
    wall = time.perf_counter() - start
    records, trajectories = [], {}
    for item in plan:
        result = dict(results[item.pop("run_key")])
        trajectory = result.pop("trajectory", None)
        if item["kind"] == "gains":
            if trajectory is not None:
                trajectories[(item["sweep"], item["label"])] = trajectory
        elif "parameters" in result:
            # Overshoot is a property of the sweep, reported on its runs only.
            result["parameters"] = {
                name: {key: v for key, v in values.items() if key != "overshoot"}
                for name, values in result["parameters"].items()
            }
        records.append({**item, **result})
    data = {
        "benchmark": "estimation",
        "quick": quick,
        "command": command,
        "machine": machine(),
        "jobs": jobs,
        "scenario_sha256": scenario_sha256(),
        "settings": {
            "controller": controller,
            "duration_s": case_config(CASES[0], quick=quick).duration,
            "grid": _grid(quick),
            "rates": {case: list(case_config(case).estimate.rates) for case in CASES},
            "paper_rates": PAPER_RATES,
            "sweeps": {name: list(extra) for name, (_, extra) in SWEEPS.items()},
            "ratio": {
                "fig2": "initial estimate / truth",
                "fig3": "stepped value / initial value (the controller starts 'known')",
            },
            "time_within_5_percent_s": {"fig2": "from the start", "fig3": "from the step"},
        },
        "runs": records,
        "summary": {case: summarize_case(records, case) for case in CASES},
        "sweeps": {name: summarize_sweep(records, name) for name in SWEEPS},
        "timing": {
            "wall_s": wall,
            "simulations": len(wanted),
            "per_simulation_s": summarize([result["wall_s"] for result in results.values()]),
        },
    }
    return data, trajectories


def _where(record: dict[str, Any]) -> dict[str, float]:
    return {key: record[key] for key in ("mass", "Izz", "ratio")}


def _paper_position(factor: float, factors: Sequence[float]) -> str:
    """Where ``factor`` sits among the sweep's ``factors``, in words."""
    ordered = sorted(factors)
    for value in ordered:
        if math.isclose(factor, value, rel_tol=1e-3):
            return f"at sweep factor {value:g}"
    if factor < ordered[0]:
        return f"below the smallest sweep factor ({ordered[0]:g})"
    if factor > ordered[-1]:
        return f"above the largest sweep factor ({ordered[-1]:g})"
    low = max(value for value in ordered if value < factor)
    high = min(value for value in ordered if value > factor)
    return f"between sweep factors {low:g} and {high:g}"


def summarize_case(records: list[dict[str, Any]], case: str) -> dict[str, Any]:
    """Worst and typical errors, convergence times and divergences of one case's grid."""
    grid = [r for r in records if r["case"] == case and r["kind"] == "grid"]
    ok = [r for r in grid if not r["diverged"]]
    summary: dict[str, Any] = {
        "runs": len(grid),
        "diverged": len(grid) - len(ok),
        "diverged_runs": [{**_where(r), "at_s": r["diverged_at_s"]} for r in grid if r["diverged"]],
        "eq34_warnings": sum("eq34_warning" in r for r in ok),
        # Logged estimates outside the physically consistent set, over the case's grid.
        "consistency_violations": sum(r.get("consistency_violations", 0) for r in grid),
        "max_position_error_m": summarize([r["max_position_error_m"] for r in ok]),
        "parameters": {},
    }
    for name in PARAMETERS:
        if not ok:
            break
        errors = [r["parameters"][name]["relative_error"] for r in ok]
        times = [
            r["parameters"][name]["time_within_5_percent_s"]
            for r in ok
            if r["parameters"][name]["time_within_5_percent_s"] is not None
        ]
        worst = max(ok, key=lambda r, name=name: r["parameters"][name]["relative_error"])
        summary["parameters"][name] = {
            "worst_relative_error": {
                "value": worst["parameters"][name]["relative_error"],
                **_where(worst),
            },
            "median_relative_error": float(np.median(errors)),
            # Diverged runs count as outside the band.
            "fraction_within_5_percent": sum(e <= TOLERANCE for e in errors) / len(grid),
            "fraction_within_2_percent": sum(e <= 0.02 for e in errors) / len(grid),
            "time_within_5_percent_s": summarize(times),
        }
    return summary


def summarize_sweep(records: list[dict[str, Any]], name: str) -> dict[str, Any]:
    """Convergence time, overshoot and final error per gain; where the paper's gains sit."""
    sweep = [r for r in records if r["kind"] == "gains" and r["sweep"] == name]
    summary: dict[str, Any] = {"case": SWEEPS[name][0], "gains": {}}
    for r in sweep:
        if r["diverged"]:
            summary["gains"][r["label"]] = {"diverged": True, "at_s": r["diverged_at_s"]}
            continue
        summary["gains"][r["label"]] = {
            "max_position_error_m": r["max_position_error_m"],
            **{
                parameter: {
                    key: r["parameters"][parameter][key]
                    for key in ("time_within_5_percent_s", "overshoot", "relative_error")
                }
                for parameter in PARAMETERS
            },
        }
    paper = next((r for r in sweep if r["label"] == "paper"), None)
    factors = [r["rate_factor"] for r in sweep if r["rate_factor"] is not None]
    if paper is not None and factors:
        summary["paper_gains"] = {
            parameter: {"factor": f, "position": _paper_position(f, factors)}
            for parameter, f in zip(PARAMETERS, paper["rate_factors"], strict=True)
        }
    return summary


# ---------------------------------------------------------------------------- tables


def _percent(value: float) -> str:
    return f"{100 * value:.1f} %"


def _seconds(value: float | None) -> str:
    return "never" if value is None else f"{value:.2f}"


def _mm(value: float) -> str:
    return f"{1e3 * value:.3g}"


_GRID_COLUMNS = ("err mass", "err Izz", "t5 mass", "t5 Izz", "max e")
_WIDTH = 9


def _grid_cells(record: dict[str, Any] | None) -> str:
    width = len(_GRID_COLUMNS) * (_WIDTH + 1) - 1
    if record is None:
        return " " * width
    if record["diverged"]:
        return f"{'diverged at ' + format(record['diverged_at_s'], '.2f') + ' s':^{width}}"
    mass, Izz = (record["parameters"][name] for name in PARAMETERS)
    cells = (
        _percent(mass["relative_error"]),
        _percent(Izz["relative_error"]),
        _seconds(mass["time_within_5_percent_s"]),
        _seconds(Izz["time_within_5_percent_s"]),
        _mm(record["max_position_error_m"]),
    )
    return " ".join(f"{cell:>{_WIDTH}}" for cell in cells)


def format_grid(data: dict[str, Any], case: str) -> str:
    """One case's grid: a row per true object, a column group per ratio."""
    settings = data["settings"]
    ratios = settings["grid"]["ratios"]
    grid = {
        (r["mass"], r["Izz"], r["ratio"]): r
        for r in data["runs"]
        if r["case"] == case and r["kind"] == "grid"
    }
    objects = sorted({(mass, Izz) for mass, Izz, _ in grid})
    rates = ", ".join(f"{rate:g}" for rate in settings["rates"][case])
    lines = [
        f"{case}: ratio = {settings['ratio'][case]}; Gamma^-1 = [{rates}];"
        f" {settings['duration_s']:g} s of {settings['controller']}",
        f"  err: final relative error; t5: time after which the estimate stays within 5 %"
        f" [s, {settings['time_within_5_percent_s'][case]}]; max e: peak position error [mm]",
    ]
    group = len(_GRID_COLUMNS) * (_WIDTH + 1) - 1
    lines.append(
        f"{'':>15} | " + " | ".join(f"{'ratio ' + format(r, 'g'):^{group}}" for r in ratios)
    )
    columns = " ".join(f"{c:>{_WIDTH}}" for c in _GRID_COLUMNS)
    lines.append(f"{'mass':>6} {'Izz':>8} | " + " | ".join(columns for _ in ratios))
    for mass, Izz in objects:
        cells = " | ".join(_grid_cells(grid.get((mass, Izz, r))) for r in ratios)
        lines.append(f"{mass:>6g} {Izz:>8g} | {cells}")
    return "\n".join(lines)


def format_summary(data: dict[str, Any], case: str) -> str:
    """One case's headline numbers."""
    summary = data["summary"][case]
    lines = [f"{case} summary over {summary['runs']} runs:"]
    for name, values in summary["parameters"].items():
        worst, times = values["worst_relative_error"], values["time_within_5_percent_s"]
        timing = (
            f"median {times['median']:.2f} s, p95 {times['p95']:.2f} s, max {times['max']:.2f} s"
            if times["n"]
            else "no run settles"
        )
        lines.append(
            f"  {name}: worst error {_percent(worst['value'])} (at {worst['mass']:g} kg,"
            f" {worst['Izz']:g} kg m^2, ratio {worst['ratio']:g}), median"
            f" {_percent(values['median_relative_error'])}; within 5 % at the end:"
            f" {_percent(values['fraction_within_5_percent'])} of runs (within 2 %:"
            f" {_percent(values.get('fraction_within_2_percent', float('nan')))}); t5 {timing}"
        )
    errors = summary["max_position_error_m"]
    if errors["n"]:
        lines.append(
            f"  peak position error: median {_mm(errors['median'])} mm,"
            f" max {_mm(errors['max'])} mm; eq 34 warnings in {summary['eq34_warnings']} runs;"
            f" physically inconsistent estimates logged: {summary.get('consistency_violations')}"
        )
    diverged = ", ".join(
        f"({d['mass']:g} kg, {d['Izz']:g} kg m^2, ratio {d['ratio']:g}) at {d['at_s']:.2f} s"
        for d in summary["diverged_runs"]
    )
    lines.append(
        f"  diverged: {summary['diverged']} of {summary['runs']}"
        + (f": {diverged}" if diverged else "")
    )
    return "\n".join(lines)


def _range(values: dict[str, Any]) -> str:
    low, high = values["range"]
    return f"{low:.3g}..{high:.3g}"


def format_gains(data: dict[str, Any], name: str) -> str:
    """One sweep of Gamma^-1: convergence time against overshoot, and the paper's gains."""
    sweep = [r for r in data["runs"] if r["kind"] == "gains" and r["sweep"] == name]
    if not sweep:
        return ""
    first = sweep[0]
    base = ", ".join(f"{rate:g}" for rate in data["settings"]["rates"][first["case"]])
    extra = " ".join(data["settings"]["sweeps"][name])
    lines = [
        f"{name} gain sweep at {first['mass']:g} kg, {first['Izz']:g} kg m^2, ratio"
        f" {first['ratio']:g}{', ' + extra if extra else ''}: Gamma^-1 = factor x [{base}]",
        "  over: largest excursion past the truth; range: smallest..largest estimate"
        f" ({data['settings']['time_within_5_percent_s'][first['case']]})",
        f"{'gains':>6} {'rates':>11} {'t5 mass':>7} {'over mass':>9} {'mass range':>11}"
        f" {'t5 Izz':>6} {'over Izz':>8} {'Izz range':>11} {'err mass':>8} {'err Izz':>8}"
        f" {'max e':>6}",
    ]
    for r in sweep:
        rates = ", ".join(f"{rate:.4g}" for rate in r["rates"])
        if r["diverged"]:
            lines.append(f"{r['label']:>6} {rates:>11}  diverged at {r['diverged_at_s']:.2f} s")
            continue
        mass, Izz = (r["parameters"][parameter] for parameter in PARAMETERS)
        lines.append(
            f"{r['label']:>6} {rates:>11} {_seconds(mass['time_within_5_percent_s']):>7}"
            f" {_percent(mass['overshoot']):>9} {_range(mass):>11}"
            f" {_seconds(Izz['time_within_5_percent_s']):>6} {_percent(Izz['overshoot']):>8}"
            f" {_range(Izz):>11} {_percent(mass['relative_error']):>8}"
            f" {_percent(Izz['relative_error']):>8} {_mm(r['max_position_error_m']):>6}"
        )
    paper = data["sweeps"][name].get("paper_gains")
    if paper:
        where = "; ".join(
            f"{parameter} x{values['factor']:.3g}, {values['position']}"
            for parameter, values in paper.items()
        )
        lines.append(f"  the paper's gains are the scenario's rates times: {where}")
    return "\n".join(lines)


def format_report(data: dict[str, Any]) -> str:
    """Every table of a results file."""
    parts = []
    for case in CASES:
        parts += [format_grid(data, case), format_summary(data, case)]
        parts += [
            format_gains(data, name)
            for name in data["sweeps"]
            if data["sweeps"][name]["case"] == case
        ]
    timing = data["timing"]
    per_run = timing["per_simulation_s"]
    parts.append(
        f"wall {timing['wall_s']:.1f} s for {timing['simulations']} simulations"
        f" ({data['jobs']} jobs); per simulation median {per_run['median']:.2f} s,"
        f" p95 {per_run['p95']:.2f} s"
    )
    return "\n\n".join(part for part in parts if part)


# ---------------------------------------------------------------------------- figures

_LABELS = {"object.mass": "mass [kg]", "object.Izz": "Izz [kg m^2]"}


def plot_estimated_vs_actual(data: dict[str, Any], path: Path) -> None:
    """Final estimate against actual value for every grid run; identity dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(len(CASES), len(PARAMETERS), figsize=(8, 7), squeeze=False)
    markers = ("o", "s", "^", "D")
    for row, case in enumerate(CASES):
        grid = [r for r in data["runs"] if r["case"] == case and r["kind"] == "grid"]
        ratios = sorted({r["ratio"] for r in grid})
        diverged = sum(r["diverged"] for r in grid)
        for col, name in enumerate(PARAMETERS):
            axis = axes[row, col]
            for index, ratio in enumerate(ratios):
                points = [
                    (r["parameters"][name]["actual"], r["parameters"][name]["final"])
                    for r in grid
                    if r["ratio"] == ratio and not r["diverged"]
                ]
                if points:
                    x, y = np.array(points).T
                    axis.plot(
                        x,
                        y,
                        markers[index % len(markers)],
                        ms=5,
                        mfc="none",
                        label=f"ratio {ratio:g}",
                    )
            low = min(min(axis.get_xlim()), min(axis.get_ylim()))
            high = max(max(axis.get_xlim()), max(axis.get_ylim()))
            axis.plot([low, high], [low, high], "k--", lw=0.8, label="identity")
            axis.set_xlim(low, high)
            axis.set_ylim(low, high)
            axis.set_aspect("equal")
            axis.set_xlabel(f"actual {_LABELS[name]}")
            axis.set_ylabel(f"final estimate {_LABELS[name]}")
            note = f", {diverged} diverged (not shown)" if diverged else ""
            axis.set_title(f"{case}: {name}{note}", fontsize=9)
            axis.legend(fontsize=7)
            axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    plt.close(figure)


def plot_trajectories(trajectories: dict, data: dict[str, Any], path: Path) -> None:
    """Estimates against time for each gain of the sweep, actual dashed (Fig. 2c / 3c)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweeps = list(data["sweeps"])
    figure, axes = plt.subplots(
        len(sweeps), len(PARAMETERS), figsize=(9, 3.3 * len(sweeps)), squeeze=False
    )
    for row, sweep in enumerate(sweeps):
        labels = [r["label"] for r in data["runs"] if r["kind"] == "gains" and r["sweep"] == sweep]
        colours = plt.cm.viridis(np.linspace(0.0, 0.9, max(len(labels) - 1, 1)))
        config = case_config(
            data["sweeps"][sweep]["case"], data["settings"]["sweeps"][sweep], quick=data["quick"]
        )
        pulses = [(d.start, d.end) for d in config.disturbance]
        for col, name in enumerate(PARAMETERS):
            axis = axes[row, col]
            for start, end in pulses:
                if start < config.duration:
                    axis.axvspan(start, end, color="tab:red", alpha=0.08, lw=0)
            truth_drawn = False
            for index, label in enumerate(labels):
                signals = trajectories.get((sweep, label))
                if signals is None:
                    continue
                paper = label == "paper"
                axis.plot(
                    signals["t"],
                    signals["estimate"][:, col],
                    color="tab:red" if paper else colours[index],
                    lw=1.4 if paper else 1.0,
                    label="paper gains" if paper else f"rates {label}",
                )
                if not truth_drawn:
                    axis.plot(
                        signals["t"],
                        signals["true_parameters"][:, col],
                        "k--",
                        lw=1.0,
                        label="actual",
                    )
                    truth_drawn = True
            axis.set_xlabel("t [s]")
            axis.set_ylabel(_LABELS[name])
            axis.set_title(f"{sweep}: estimated {name}", fontsize=9)
            axis.legend(fontsize=7, ncol=2)
            axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    plt.close(figure)


def plot_gain_tradeoff(data: dict[str, Any], path: Path) -> None:
    """Time to stay within 5 % against overshoot, one point per gain of the sweep."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(PARAMETERS), figsize=(9, 3.8), squeeze=False)
    for col, name in enumerate(PARAMETERS):
        axis = axes[0, col]
        for sweep in data["sweeps"]:
            points = [
                (
                    r["parameters"][name]["time_within_5_percent_s"],
                    100 * r["parameters"][name]["overshoot"],
                    r["label"],
                )
                for r in data["runs"]
                if r["kind"] == "gains"
                and r["sweep"] == sweep
                and not r["diverged"]
                and r["parameters"][name]["time_within_5_percent_s"] is not None
            ]
            if not points:
                continue
            x, y, _ = zip(*points, strict=True)
            axis.plot(x, y, "o-", ms=4, label=sweep)
            for xi, yi, label in points:
                axis.annotate(
                    label, (xi, yi), fontsize=7, xytext=(3, 3), textcoords="offset points"
                )
        axis.set_xlabel("time to stay within 5 % [s]")
        axis.set_ylabel("overshoot past the truth [%]")
        axis.set_title(f"{name}: Gamma^-1 sweep", fontsize=9)
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=7)
        axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    plt.close(figure)


def write_figures(data: dict[str, Any], trajectories: dict, out: Path) -> list[Path]:
    """The PNG figures into ``out``; the trajectory figure only after a run (not --load)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "estimated_vs_actual.png", out / "gain_tradeoff.png"]
    plot_estimated_vs_actual(data, paths[0])
    plot_gain_tradeoff(data, paths[1])
    if trajectories:
        paths.append(out / "estimate_trajectories.png")
        plot_trajectories(trajectories, data, paths[-1])
    return paths


# ---------------------------------------------------------------------------- main


def _comparable(data: dict[str, Any]) -> dict[str, Any]:
    diverged = {}
    for r in data["runs"]:
        key = f"{r['case']}/m{r['mass']:g}/I{r['Izz']:g}/r{r['ratio']:g}"
        if r["kind"] == "gains":
            key = f"{r['sweep']}/{r['label']}"
        diverged[key] = r["diverged"]
    return {
        "summary": data["summary"],
        "sweeps": data["sweeps"],
        "diverged": diverged,
        "timing": data["timing"],
    }


def _parser() -> argparse.ArgumentParser:
    parser = results_parser(__doc__, "tiny 0.3 s grid (numbers moot)")
    parser.add_argument("--out", type=Path, help="write the PNG figures into this folder")
    parser.add_argument(
        "--runs",
        type=Path,
        help="keep the sweep's run folders and table here (a rerun resumes; default: temporary)",
    )
    parser.add_argument(
        "--controller",
        default=CONTROLLER,
        choices=list(CONTROLLERS),
        help=f"the controller of every run (default {CONTROLLER})",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(argv)
    trajectories: dict = {}
    if args.load:
        data = load_json(args.load)
    else:
        command = command_line("estimation.py", argv)
        data, trajectories = run_benchmark(
            quick=args.quick,
            jobs=args.jobs,
            command=command,
            controller=args.controller,
            runs=args.runs,
        )
    print(format_report(data))
    if args.out:
        for path in write_figures(data, trajectories, args.out):
            print(f"figure -> {path}", file=sys.stderr)
    if args.save:
        save_json(args.save, data)
    print_changes(args.compare, data, _comparable)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
