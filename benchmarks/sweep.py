"""Sweep acceptance (issue 13): speed-up, identical tables across backends, a 1,000-run
Monte Carlo, per-run overhead and one whole ``coopctrl run fig2`` command.

Measurements (``--only NAME,...`` picks some; all by default):

- ``speedup``: the 116 distinct runs of ``estimation.py``'s grid as one sweep
  (``--no-trajectories``), 1 worker against 2, interleaved ``--repeats`` times; the
  ratio of the medians (target >= 1.8).
- ``backends``: the same grid, each run cut to ``--backend-until`` seconds, with
  ``--jobs 2``, ``--dask`` (a LocalCluster) and a scheduler and two workers started by
  hand (``dask scheduler --host 127.0.0.1``, ``dask worker tcp://127.0.0.1:PORT --host
  127.0.0.1``); the tables must be equal apart from timing and host columns.
- ``montecarlo``: 1,000 runs of fig2 with adaptive-robust, object.mass uniform over
  4-40 kg and object.Izz uniform over 0.6-6 kg m^2, force-sensor noise 0.03 N / 0.003 N m
  (``uncertainty.*``, seeded per run), ``--no-trajectories``, 2 workers:
  wall time (target < 240 s) and the table's size (target < 10 MB).
- ``overhead``: per run in a sweep worker, wall minus simulation time (target < 0.25 s):
  ``run_task`` against ``simulate`` alone on the same built run, medians of
  ``--overhead-runs`` distinct masses.
- ``cli``: ``coopctrl run fig2 --out DIR`` with figures, a fresh process each time,
  median wall (target < 1.2 s), interleaved with ``--no-figures``; the first command of
  the measurement is reported apart (``cold_wall_s``: it checks the path, which the
  others read from the path store, :mod:`coopctrl.pathstore`); ``python -X importtime``
  says what the import costs; ``--cli-against CHECKOUT`` times another checkout's command
  between them (the ratio of the medians).

Usage:
    .venv/bin/python benchmarks/sweep.py --save benchmarks/results/sweep.json
    .venv/bin/python benchmarks/sweep.py --only overhead,cli --repeats 5 --save ...

``--save`` to an existing file replaces only the measurements taken (each carries the
load average at its start; ``machine`` is this run's).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import estimation
from _common import REPO, machine, save_json

from coopctrl.build import BuildCache, build_run
from coopctrl.sweep import TABLE, comparable, run_sweep, run_task
from coopctrl.sweepspec import load_spec

MEASUREMENTS = ("speedup", "backends", "montecarlo", "overhead", "cli")
TARGETS = {
    "speedup": ">= 1.8x with 2 workers",
    "montecarlo_wall_s": "< 240 s",
    "montecarlo_table_bytes": "< 10 MB",
    "overhead_s": "< 0.25 s",
    "cli_wall_s": "< 1.2 s",
}
MONTE_CARLO = {
    "name": "fig2_monte_carlo",
    "scenario": "fig2",
    "controllers": ["adaptive-robust"],
    "seed": 13,
    # Force-sensor noise of 1 % of the 3 N squeeze (each run its own seed from the spec's).
    "set": {"uncertainty.force_noise": 0.03, "uncertainty.torque_noise": 0.003},
    "random": {
        "draws": 1000,
        "keys": {
            "object.mass": {"distribution": "uniform", "low": 4.0, "high": 40.0},
            "object.Izz": {"distribution": "uniform", "low": 0.6, "high": 6.0},
        },
    },
}
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
_ns = time.perf_counter_ns


def grid_spec(until: float | None = None) -> dict[str, Any]:
    """estimation.py's 116 distinct runs as one sweep spec (``until``: cut each run)."""
    keys = list(dict.fromkeys(item["run_key"] for item in estimation.plan_runs(quick=False)))
    spec = estimation.sweep_spec(keys, estimation.CONTROLLER, quick=False)
    return spec | ({"duration": until} if until else {})


def _timed(function: Callable[[], Any]) -> float:
    start = _ns()
    function()
    return (_ns() - start) * 1e-9


def _fresh(spec: dict, **options) -> Callable[[], Any]:
    """A sweep of ``spec`` into a new temporary folder (nothing to resume)."""

    def sweep():
        with tempfile.TemporaryDirectory(prefix="coopctrl-sweep-bench-") as out:
            return run_sweep(spec, out, progress=False, **options)

    return sweep


def measure_speedup(repeats: int) -> dict[str, Any]:
    """1 worker against 2 on the grid, interleaved; the ratio of the medians."""
    spec = grid_spec()
    walls: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(repeats):
        for jobs in (1, 2):
            walls[jobs].append(_timed(_fresh(spec, jobs=jobs, trajectories=False)))
            print(f"speedup: {jobs} worker(s) {walls[jobs][-1]:.1f} s", file=sys.stderr)
    one, two = (statistics.median(walls[jobs]) for jobs in (1, 2))
    return {"runs": 116, "wall_s": {"1": walls[1], "2": walls[2]}, "speedup": one / two}


def _by_hand(folder: Path) -> tuple[str, list[subprocess.Popen]]:
    """A scheduler and two workers on 127.0.0.1, started as a user would; the address."""
    dask = str(Path(sys.executable).parent / "dask")
    file = folder / "scheduler.json"
    scheduler = [dask, "scheduler", "--host", "127.0.0.1", "--port", "0"]
    processes = [_start([*scheduler, "--no-dashboard", "--scheduler-file", str(file)])]
    deadline = time.monotonic() + 60
    while not file.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    address = json.loads(file.read_text())["address"]
    worker = [dask, "worker", address, "--host", "127.0.0.1", "--nthreads", "1"]
    processes += [_start([*worker, "--no-dashboard"]) for _ in range(2)]
    from distributed import Client

    with Client(address, timeout=60) as client:
        client.wait_for_workers(2, timeout=60)
    return address, processes


def _start(command: list[str]) -> subprocess.Popen:
    return subprocess.Popen(command, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def measure_backends(until: float) -> dict[str, Any]:
    """The grid (cut to ``until`` s) on each backend; whether the tables are equal."""
    spec = grid_spec(until)
    tables, walls = {}, {}
    with tempfile.TemporaryDirectory(prefix="coopctrl-dask-") as folder:
        address, processes = _by_hand(Path(folder))
        try:
            runs = {
                "jobs 2": {"jobs": 2},
                "dask LocalCluster": {"jobs": 2, "dask": True},
                "scheduler by hand": {"scheduler": address},
            }
            for name, options in runs.items():
                with tempfile.TemporaryDirectory() as out:
                    start = _ns()
                    tables[name] = comparable(run_sweep(spec, out, progress=False, **options))
                    walls[name] = (_ns() - start) * 1e-9
                print(f"backends: {name} {walls[name]:.1f} s", file=sys.stderr)
        finally:
            for process in processes:
                process.send_signal(signal.SIGTERM)
                process.wait(timeout=30)
    first = tables["jobs 2"]
    equal = {name: bool(table.equals(first)) for name, table in tables.items()}
    return {"runs": len(first), "until_s": until, "wall_s": walls, "equal_to_jobs_2": equal}


def measure_monte_carlo(jobs: int) -> dict[str, Any]:
    """1,000 draws of fig2 with adaptive-robust, metrics only."""
    with tempfile.TemporaryDirectory(prefix="coopctrl-mc-") as out:
        start = _ns()
        table = run_sweep(MONTE_CARLO, out, jobs=jobs, trajectories=False, progress=True)
        wall = (_ns() - start) * 1e-9
        size = (Path(out) / TABLE).stat().st_size
        csv = (Path(out) / "sweep.csv").stat().st_size
    counts = table["status"].value_counts().to_dict()
    return {
        "runs": len(table),
        "jobs": jobs,
        "wall_s": wall,
        "table_bytes": size,
        "csv_bytes": csv,
        "status": counts,
        "per_run_wall_s": statistics.median(table["wall_s"].dropna()),
        # The CPU the runs took: what 2 cores to themselves would need, on a shared machine.
        "cpu_s_total": float(table["cpu_s"].sum()),
        "projected_wall_s_on_idle_cores": float(table["cpu_s"].sum()) / jobs,
    }


def measure_overhead(count: int) -> dict[str, Any]:
    """Per run: a sweep worker's wall (run_task) against simulate() alone, fig2 full length."""
    from coopctrl.simulate import simulate

    masses = [10.0 + 20.0 * i / max(count - 1, 1) for i in range(count)]
    spec = load_spec(
        {"scenario": "fig2", "controllers": ["adaptive-robust"], "grid": {"object.mass": masses}}
    )
    plan = spec.plan()
    cache = BuildCache()
    walls, sims = [], []
    with tempfile.TemporaryDirectory(prefix="coopctrl-overhead-") as out:
        warm = {"run": plan[0], "folder": f"{out}/warm", "trajectory": False, "figures": False}
        run_task(warm)  # models loaded, caches filled: what every later run of a worker sees
        for run in plan:
            built = build_run(
                run.scenario, run.controller, system=cache.system(run.scenario), cache=cache
            )
            sims.append(
                _timed(lambda built=built: simulate(built.plant, built.controller, built.duration))
            )
            task = {"run": run, "folder": f"{out}/{run.id}", "trajectory": False, "figures": False}
            walls.append(_timed(lambda task=task: run_task(task)))
    wall, sim = statistics.median(walls), statistics.median(sims)
    return {"runs": count, "wall_s": wall, "simulate_s": sim, "overhead_s": wall - sim}


def measure_cli(repeats: int, against: Path | None = None) -> dict[str, Any]:
    """``coopctrl run fig2 --out DIR`` in a fresh process each time, with figures and with
    ``--no-figures``, interleaved, in a path store of its own: the first command checks
    the path (cold), the others read it (warm); and what the import costs. ``against``,
    another checkout, runs the same command (figures on) between them, for the ratio."""
    walls: dict[str, list[float]] = {"figures": [], "no_figures": [], "against": []}
    with tempfile.TemporaryDirectory(prefix="coopctrl-cli-") as out:
        env = {**ENV, "COOPCTRL_CACHE": str(Path(out) / "store")}
        command = [sys.executable, "-m", "coopctrl", "run", "fig2", "--out", out, "--quiet"]
        other = {**env, "PYTHONPATH": str(against)} if against else None
        if other and _imported(env, out) == _imported(other, out):
            raise SystemExit(f"--cli-against {against} imports this checkout's coopctrl")
        cold = _wall(command, env, out)
        if other:
            _wall(command, other, out)  # its own first, path checking, command
        for _ in range(repeats):
            walls["figures"].append(_wall(command, env, out))
            walls["no_figures"].append(_wall([*command, "--no-figures"], env, out))
            if other:
                walls["against"].append(_wall(command, other, out))
        imports = subprocess.run(
            [sys.executable, "-X", "importtime", "-c", "import coopctrl.cli, coopctrl.experiment"],
            env=ENV,
            capture_output=True,
            text=True,
            check=True,
        ).stderr
    result = {
        "cold_wall_s": cold,
        "wall_s": walls["figures"],
        "median_wall_s": statistics.median(walls["figures"]),
        "no_figures_wall_s": walls["no_figures"],
        "median_no_figures_wall_s": statistics.median(walls["no_figures"]),
        **_import_cost(imports),
    }
    if other:
        median = statistics.median(walls["against"])
        result["against"] = {"checkout": str(against), "wall_s": walls["against"]}
        result["against"] |= {"median_wall_s": median}
        result["median_over_against"] = result["median_wall_s"] / median
    return result


def _wall(command: list[str], env: dict[str, str], folder: str) -> float:
    """Wall time [s] of ``command`` started in ``folder``: ``python -m`` puts its working
    folder first on the path, so a command started in a checkout imports that checkout."""
    start = _ns()
    subprocess.run(command, env=env, check=True, capture_output=True, cwd=folder)
    return (_ns() - start) * 1e-9


def _imported(env: dict[str, str], folder: str) -> str:
    """The coopctrl package a command with ``env`` started in ``folder`` imports."""
    code = "import coopctrl; print(coopctrl.__file__)"
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=folder, capture_output=True, text=True
    )
    return done.stdout.strip()


def _import_cost(report: str) -> dict[str, Any]:
    """The import's total [s] and its largest top-level modules, from ``-X importtime``."""
    top: dict[str, float] = {}
    for line in report.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[1].strip().isdigit():
            name = parts[2][1:]
            if not name.startswith(" "):  # nested imports are indented
                top[name.strip()] = int(parts[1]) * 1e-6
    largest = dict(sorted(top.items(), key=lambda item: -item[1])[:6])
    return {"import_s": sum(top.values()), "largest_imports_s": largest}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--only", default=",".join(MEASUREMENTS), help="comma-separated measurements"
    )
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats (speedup, cli)")
    parser.add_argument("--jobs", type=int, default=2, help="workers of the Monte Carlo run")
    parser.add_argument(
        "--backend-until", type=float, default=1.0, help="[s] each backend run's length"
    )
    parser.add_argument("--overhead-runs", type=int, default=8)
    parser.add_argument(
        "--cli-against",
        type=Path,
        help="another checkout (its core built in place, e.g. a git worktree with the"
        " .so copied in): its coopctrl run fig2 is timed interleaved with this one's",
    )
    parser.add_argument("--save", type=Path, help="write the results to this JSON file")
    args = parser.parse_args(argv)
    wanted = [name for name in args.only.split(",") if name]
    unknown = sorted(set(wanted) - set(MEASUREMENTS))
    if unknown:
        parser.error(f"unknown measurement(s) {unknown}; choose from {', '.join(MEASUREMENTS)}")
    steps = {
        "speedup": lambda: measure_speedup(args.repeats),
        "backends": lambda: measure_backends(args.backend_until),
        "montecarlo": lambda: measure_monte_carlo(args.jobs),
        "overhead": lambda: measure_overhead(args.overhead_runs),
        "cli": lambda: measure_cli(args.repeats, args.cli_against),
    }
    results: dict[str, Any] = {"benchmark": "sweep", "machine": machine(), "targets": TARGETS}
    if args.save and args.save.exists():  # measurements not taken now keep their record
        kept = json.loads(args.save.read_text())
        results = {name: kept[name] for name in MEASUREMENTS if name in kept} | results
    for name in wanted:
        load = os.getloadavg()[0]
        results[name] = steps[name]() | {"load_average_at_start": load}
        print(json.dumps({name: results[name]}, indent=2, default=str))
    if args.save:
        save_json(args.save, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
