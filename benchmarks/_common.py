"""Shared pieces of the benchmark scripts: one timed run, a process pool, provenance, JSON.

Not a benchmark itself: ``estimation.py`` and ``controllers.py`` import it (the scripts'
folder is on ``sys.path`` when they run, as in mink's ``benchmarks/common.py``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pinocchio as pin

from coopctrl.experiment import execute
from coopctrl.progress import Progress
from coopctrl.runio import write_json
from coopctrl.scenario import SCENARIO_DIR, Scenario, load_scenario

REPO = Path(__file__).resolve().parents[1]
RESULTS_DIR = REPO / "benchmarks" / "results"
#: The paper's two cases of section 6, as shipped scenarios.
CASES = ("fig2", "fig3")
#: --quick: a smoke run that only proves the script works; its numbers mean nothing.
QUICK_DURATION = 0.3  # [s] the whole reference is squeezed into this time
QUICK_STEP_TIME = 0.1  # [s] fig3's parameter step, moved inside the short run
#: Signals a run hands back when its trajectory is asked for.
TRAJECTORY_KEYS = ("t", "estimate", "true_parameters")

_ns = time.perf_counter_ns
T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class Outcome:
    """One simulated run: the library's metrics, its wall time, optionally its estimates."""

    metrics: dict[str, Any]
    wall_s: float  # [s] build, simulate, metrics (and writing the trajectory if asked)
    signals: dict[str, np.ndarray] | None  # TRAJECTORY_KEYS, one row per control period


def case_config(case: str, overrides: Sequence[str] = (), *, quick: bool = False) -> Scenario:
    """The shipped scenario ``case`` with ``overrides``; shortened if ``quick``."""
    config = load_scenario(case)
    base = []
    if quick:
        base.append(f"duration={QUICK_DURATION}")
        if config.object.step is not None:
            base.append(f"object.step.t={QUICK_STEP_TIME}")
    return config.override([*base, *overrides])


def control_period(config: Scenario) -> float:
    """The controller's period of a scenario [s]."""
    return config.control_period


def run(
    config: Scenario,
    controller: str,
    *,
    trajectory: bool = False,
    duration: float | None = None,
) -> Outcome:
    """Simulate ``config`` with ``controller`` through :func:`coopctrl.experiment.execute`.

    With ``trajectory`` the run folder is written too (to a temporary folder) and its
    estimates kept. The eq 34 warning is silenced: the metrics carry it.
    ``duration`` stops the run after that many seconds of the scenario's motion.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        start = _ns()
        if not trajectory:
            result = execute(config, controller, None, figures=False, duration=duration)
            return Outcome(result.metrics, _since(start), None)
        with tempfile.TemporaryDirectory(prefix="coopctrl-bench-") as folder:
            result = execute(
                config, controller, Path(folder) / "run", figures=False, duration=duration
            )
        signals = {key: result.signals[key] for key in TRAJECTORY_KEYS if key in result.signals}
        return Outcome(result.metrics, _since(start), signals)


def _since(start_ns: int) -> float:
    return (_ns() - start_ns) * 1e-9


def warm_up() -> None:
    """Load the models and fill first-call caches before anything is timed."""
    run(case_config(CASES[0], ["duration=0.02"]), "adaptive-robust")


def parallel_map(function: Callable[[T], R], items: Iterable[T], jobs: int) -> list[R]:
    """``[function(item) for item in items]`` on ``jobs`` warmed-up worker processes, with
    progress and an ETA on stderr (:class:`coopctrl.progress.Progress`)."""
    items = list(items)
    with Progress(len(items), Path(sys.argv[0]).stem or "benchmark") as progress:
        if jobs <= 1 or len(items) <= 1:
            warm_up()
            results = []
            for item in items:
                results.append(function(item))
                progress.update()
            return results
        with multiprocessing.Pool(min(jobs, len(items)), initializer=warm_up) as pool:
            results = []
            for result in pool.imap(function, items, chunksize=1):
                results.append(result)
                progress.update()
            return results


class InterfacePlant:
    """coopctrl's plant behind PlantInterface alone (time, measure, step), so that the core
    drives its Python measure and step as it would a foreign plant's; with
    ``report_truth`` it also reports the plant's true system and K_pp."""

    def __init__(self, plant, *, report_truth: bool = False, stepped=None) -> None:
        self.plant = plant
        #: What measure and step call: the plant itself, or (``stepped``) another
        #: PlantInterface on its state, such as the plant's Python oracle.
        self.stepped = stepped if stepped is not None else plant
        if report_truth:
            self.system, self.stiffness = plant.system, plant.stiffness

    @property
    def time(self) -> float:
        return self.stepped.time

    def measure(self):
        return self.stepped.measure()

    def step(self, tau_leader, tau_follower, duration) -> None:
        self.stepped.step(tau_leader, tau_follower, duration)


def summarize(values: Sequence[float]) -> dict[str, float | int]:
    """n, median, p95, min, max and total of ``values`` (mink's benchmark summary)."""
    ordered = sorted(values)
    n = len(ordered)
    if not n:
        return {"n": 0}
    return {
        "n": n,
        "median": statistics.median(ordered),
        "p95": ordered[min(int(0.95 * n), n - 1)],
        "min": ordered[0],
        "max": ordered[-1],
        "total": math.fsum(ordered),
    }


def scenario_sha256(cases: Sequence[str] = CASES) -> dict[str, str]:
    """SHA-256 of each shipped scenario file: a saved result is stale when one changes."""
    return {
        case: hashlib.sha256((SCENARIO_DIR / f"{case}.toml").read_bytes()).hexdigest()
        for case in cases
    }


def machine() -> dict[str, Any]:
    """What the numbers were measured on: CPU, cores, Python, Pinocchio, coopctrl commit."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "pinocchio": pin.__version__,
        **_git_state(),
    }


def _git_state() -> dict[str, Any]:
    """The checkout's commit and whether the code (coopctrl/, urdf/) differs from it."""
    git = ["git", "-C", str(REPO)]
    try:
        commit = subprocess.run(
            [*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        changed = subprocess.run([*git, "diff", "--quiet", "HEAD", "--", "coopctrl", "urdf"])
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": changed.returncode != 0}


def command_line(script: str, argv: Sequence[str]) -> str:
    """How a results file was made: the script and its arguments, less ``--compare PATH``."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--compare":
            skip = True
        elif not arg.startswith("--compare="):
            kept.append(arg)
    return " ".join([f"benchmarks/{script}", *kept])


def save_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` (no NaN, no infinity) and say where."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, data)
    print(f"saved -> {path}", file=sys.stderr)


def load_json(path: str | Path) -> dict[str, Any]:
    """A results file written by :func:`save_json`."""
    return json.loads(Path(path).read_text())


def flatten(data: Any, prefix: str = "") -> dict[str, float]:
    """Every number in nested dicts, by dotted key (booleans as 0/1, None left out)."""
    if isinstance(data, dict):
        flat: dict[str, float] = {}
        for key, value in data.items():
            flat.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
        return flat
    if isinstance(data, bool):
        return {prefix: float(data)}
    if isinstance(data, (int, float)):
        return {prefix: float(data)}
    return {}


def format_changes(old: dict[str, Any], new: dict[str, Any], *, rtol: float = 1e-9) -> str:
    """A table of every number that differs between two nested dicts (old -> new)."""
    flat_old, flat_new = flatten(old), flatten(new)
    rows = []
    for key in sorted(set(flat_old) | set(flat_new)):
        a, b = flat_old.get(key), flat_new.get(key)
        if a is not None and b is not None and math.isclose(a, b, rel_tol=rtol, abs_tol=1e-15):
            continue
        if a is None or b is None:
            change = "only in old" if b is None else "only in new"
        elif a == 0:
            change = f"{b - a:+.3g}"
        else:
            change = f"{100 * (b - a) / abs(a):+.1f} %"
        rows.append((key, _number(a), _number(b), change))
    if not rows:
        return "no change"
    width = max(len(row[0]) for row in rows)
    lines = [f"{'key':<{width}}  {'old':>10}  {'new':>10}  change"]
    lines += [f"{k:<{width}}  {a:>10}  {b:>10}  {c}" for k, a, b, c in rows]
    return "\n".join(lines)


def _number(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def readme_region_text(readme: Path, start: str, end: str) -> str:
    """The text of ``readme`` between the markers ``start`` and ``end`` (newlines trimmed)."""
    text = readme.read_text()
    first, last = text.find(start), text.find(end)
    if first < 0 or last < first:
        raise SystemExit(f"{readme}: markers {start} ... {end} not found")
    return text[first + len(start) : last].strip("\n")


def write_readme_region(readme: Path, start: str, end: str, region: str) -> None:
    """Replace what ``readme`` holds between the markers with ``region``; say if it changed."""
    old = readme_region_text(readme, start, end)
    head, _, rest = readme.read_text().partition(start)
    _, _, tail = rest.partition(end)
    readme.write_text(f"{head}{start}\n{region}\n{end}{tail}")
    state = "unchanged" if old == region else "updated"
    print(f"README region {state} -> {readme}", file=sys.stderr)


def results_parser(description: str, quick_help: str) -> argparse.ArgumentParser:
    """The options every benchmark script takes: --save, --load, --compare, --quick, --jobs."""
    parser = argparse.ArgumentParser(
        description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--save", type=Path, help="write the results to this JSON file")
    parser.add_argument("--load", type=Path, help="read results from this JSON file, no run")
    parser.add_argument("--compare", type=Path, help="print the change against this JSON file")
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--jobs", type=_jobs, default=2, help="worker processes (default 2)")
    return parser


def _jobs(text: str) -> int:
    """--jobs: a whole number >= 1."""
    try:
        jobs = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if jobs < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {jobs}")
    return jobs


def print_changes(
    compare: Path | None, data: dict[str, Any], comparable: Callable[[dict], dict]
) -> None:
    """With ``--compare OLD.json``: what changed from it to ``data`` (both via ``comparable``)."""
    if compare is None:
        return
    print(f"\nchange against {compare}:")
    print(format_changes(comparable(load_json(compare)), comparable(data)))


def provenance(data: dict[str, Any], runs: str) -> str:
    """README's line saying how a results file was measured; ``runs`` describes the runs."""
    host = data["machine"]
    return (
        f"Measured with `{data['command']}` ({len(data['runs'])} {runs}, 1 kHz control,"
        f" {data['jobs']} worker processes, {data['timing']['wall_s']:.0f} s wall) on"
        f" {host['cpu']} ({host['cores']} cores), Python {host['python']}, Pinocchio"
        f" {host['pinocchio']}, coopctrl at {host['commit']}"
        f"{' with uncommitted changes' if host['dirty'] else ''}."
    )
