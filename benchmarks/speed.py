"""Speed of the closed loop on every shipped case (adaptive-robust), against its floor.

Run from the repository root:

    .venv/bin/python benchmarks/speed.py [--case NAME ...] [--repeats 5] [--save PATH]
        [--compare OLD.json] [--quick]

In one run it measures the median and p95 of one controller step, one plant step (RK4,
one control period) and one full step (measure + controller + plant); the "floor", the
bare Pinocchio calls one full step makes on preallocated arrays, timed in the same loop
right after each step; the wall time of the whole case through
``coopctrl.simulate.simulate``; what ``simulate`` computes beside the loop for its log
(per period; the object's pose and eq 34 after the run, in batches); and the peak memory.
Ratios (step / floor, simulated / wall time) come from the same run, since the machine is
shared and noisy.
The same is measured for the core's loop (``core/``, the one ``simulate`` runs): its step
on its own clock (measure + controller, plant), one period called from Python, its floor
and the case's wall time; against it, the same loop with plant and controller both called
back into Python every period (what the Python loop, now tests/oracle.py, computed; the
"Python loop" columns), the case times interleaved in one run (``--repeats`` runs each).
The compiled loop's floor is exactly the Pinocchio calls that period made: the core
counts each call by kind and model, and the floor makes those calls again from C++ right
after the period (``floor_calls`` in the results gives the
most frequent counts). Its step is timed two ways: as ``simulate`` runs it (``in_run``:
the whole case in 100 calls, each period on the loop's own clock, the typical period's
calls replayed 20 times after each call; the README's step / floor), and one period a call from
Python with its floor replayed right after it (``timings``; ``called_step_over_floor``),
where every period starts after the interpreter has run and the floor finds the caches
warm from the step. The Python loop's floor is the planar case's call list from
Python (:func:`floor_calls`), a rough guide in space, where the IK may iterate more.
``--save`` writes the results as JSON; ``--compare`` prints the change against such a file.
``--quick`` (few iterations, fig2 compressed into 0.2 s unless ``--case`` names others)
only checks that the script runs.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import resource
import sys
import time
import tracemalloc
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin
from _common import InterfacePlant

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from oracle import eq34_python  # eq 34's Python statement (the oracle)
from oracle_control import oracle_step  # the controller's Python statement (the oracle)
from oracle_plant import OraclePlant  # the plant's Python statement (the oracle)

import coopctrl.simulate as simulate_module
from coopctrl import compiled
from coopctrl.build import build_run
from coopctrl.control import CooperativeController
from coopctrl.progress import Progress
from coopctrl.scenario import load_scenario, shipped_scenarios

CASE = "fig2"
CONTROLLER = "adaptive-robust"
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _stats(samples_ns: list[int] | np.ndarray) -> dict[str, float]:
    """Median and p95 of per-call times, in nanoseconds."""
    samples = np.asarray(samples_ns, dtype=float)
    return {
        "median_ns": float(np.median(samples)),
        "p95_ns": float(np.percentile(samples, 95)),
        "mean_ns": float(np.mean(samples)),
        "n": int(samples.size),
    }


def _config(case: str, quick: bool):
    config = load_scenario(case)
    if not quick:
        return config
    # --quick cuts the case to 0.2 s, before its disturbances: that it says so is no news.
    warnings.filterwarnings("ignore", message=r".* never act: the run ends at ")
    return config.override(["duration=0.2"])


def time_compiled(config: dict, warmup: int, iterations: int) -> dict[str, dict[str, float]]:
    """Per-period times of the compiled loop and of its floor, interleaved period by period.

    ``controller_step`` (measure + controller) and ``plant_step`` are read by the loop's
    own clock; ``call`` is one period called from Python (``Loop.run`` for one period:
    what a Python program stepping it pays); ``floor`` is one run of the Pinocchio calls
    of one period made from C++ (``Loop.floor_calls``) right after.
    """
    run = build_run(config, CONTROLLER)
    steps = warmup + iterations
    log = simulate_module.Trajectory(steps)
    log.columns["t"] = np.zeros(steps)
    prepared = compiled.prepare(run.plant, run.controller, steps, log)
    loop, packed = prepared.loop, prepared.packed
    clocks = np.zeros((steps, 2))
    clock = time.perf_counter_ns
    calls, floor = [], []
    counts = []
    for k in range(steps):
        before = loop.calls()
        t0 = clock()
        _, failure, message = loop.run(k, k + 1, packed, clocks)
        t1 = clock()
        if failure:
            raise RuntimeError(f"the case diverged in the compiled loop: {message}")
        made = _made(before, loop.calls())
        floor.append(float(loop.floor_calls(made, 1)[0]))
        calls.append(t1 - t0)
        counts.append(made)
    kept = slice(warmup, None)
    control, plant = clocks[kept, 0], clocks[kept, 1]
    return {
        "controller_step": _stats(control),
        "plant_step": _stats(plant),
        "full_step": _stats(control + plant),
        "call": _stats(calls[kept]),
        "floor": _stats(floor[kept]),
        "floor_calls": _typical(counts[kept]),
        "typical_made": _typical_made(counts[kept]),
    }


def time_in_run(
    config: dict, made: list, stretches: int, floor_repeats: int
) -> dict[str, dict[str, float]]:
    """Per-period times of the compiled loop as ``simulate`` runs it, against its floor.

    time_compiled calls the loop one period at a time from Python, as a Python program
    stepping it would: every period then starts after the interpreter has run (and
    filled the caches with its own code and data), while the floor replayed right after
    it finds them warm. A run's periods follow one another inside the core. Here the
    whole case runs in ``stretches`` calls (100 periods each for a 10 s case), each period
    timed by the loop's own clock, and after each call the typical period's Pinocchio
    calls (``made``, counted by time_compiled) are replayed ``floor_repeats`` times from
    C++ at the state reached: step and floor alternate every few milliseconds, so the
    machine's drift reaches both alike.
    """
    run = build_run(config, CONTROLLER)
    steps = round(run.duration / run.controller.period)
    log = simulate_module.Trajectory(steps)
    log.columns["t"] = np.zeros(steps)
    prepared = compiled.prepare(run.plant, run.controller, steps, log)
    loop, packed = prepared.loop, prepared.packed
    clocks = np.zeros((steps, 2))
    ends = np.linspace(0, steps, stretches + 1).round().astype(int)
    floor = []
    for first, last in itertools.pairwise(ends):
        _, failure, message = loop.run(int(first), int(last), packed, clocks)
        if failure:
            raise RuntimeError(f"the case diverged in the compiled loop: {message}")
        floor.extend(loop.floor_calls(tuple(made), floor_repeats))
    return {
        "controller_step": _stats(clocks[:, 0]),
        "plant_step": _stats(clocks[:, 1]),
        "full_step": _stats(clocks.sum(axis=1)),
        "floor": _stats(floor),
    }


def _made(before: tuple, after: tuple) -> tuple:
    """The Pinocchio calls made between two readings of ``Loop.calls()``, per model."""
    return tuple(
        {name: after[model][name] - before[model][name] for name in after[model]}
        for model in range(len(after))
    )


def _typical_made(counts: list) -> list:
    """The most frequent per-period call counts, as Loop.floor_calls takes them."""
    keys = [json.dumps(made, sort_keys=True) for made in counts]
    return json.loads(max(set(keys), key=keys.count))


def _typical(counts: list) -> dict:
    """The most frequent per-period call counts, named by model, and how often they occur."""
    keys = [json.dumps(made, sort_keys=True) for made in counts]
    typical = max(set(keys), key=keys.count)
    named = dict(zip(("leader", "follower", "both"), json.loads(typical), strict=True))
    calls = {model: {k: v for k, v in made.items() if v} for model, made in named.items()}
    return {"calls": calls, "share_of_periods": keys.count(typical) / len(keys)}


def time_loop(config: dict, warmup: int, iterations: int) -> dict[str, dict[str, float]]:
    """Per-call times of the Python loop's measure, controller step, plant step (the
    oracles, tests/oracle_control.py and tests/oracle_plant.py) and the floor, interleaved.

    Each period runs the closed loop once and then the floor once, so that both see the
    same machine state (it is shared: its speed drifts by tens of percent within minutes).
    """
    run = build_run(config, CONTROLLER)
    plant, controller, period = OraclePlant(run.plant), run.controller, run.controller.period
    floor = floor_calls(build_run(config, CONTROLLER))
    clock = time.perf_counter_ns
    measure, control, step, bare = [], [], [], []
    for k in range(warmup + iterations):
        t0 = clock()
        m = plant.measure()
        t1 = clock()
        out = oracle_step(controller, m)
        t2 = clock()
        plant.step(out.tau_leader, out.tau_follower, period)
        t3 = clock()
        floor()
        t4 = clock()
        if k >= warmup:
            measure.append(t1 - t0)
            control.append(t2 - t1)
            step.append(t3 - t2)
            bare.append(t4 - t3)
    full = np.add(np.add(measure, control), step)
    return {
        "measure": _stats(measure),
        "controller_step": _stats(control),
        "plant_step": _stats(step),
        "full_step": _stats(full),
        "floor": _stats(bare),
    }


def floor_calls(run) -> Callable[[], None]:
    """One period of exactly the Pinocchio calls a full step makes, and nothing else.

    Controller (on its nominal models): the leader reference's IK check at the predicted
    start (one Jacobian pass, the tool's placement and Jacobian; the start meets the
    tolerance in all but about 1 period in 10^4, which takes one Newton step more) and
    its joint rates (one Jacobian time variation, the tool's Jdot); the follower's J_a
    and Jdot_a (one time-variation pass); RNEA for eq 7 and eq 18; the regressor W_b (the
    joint torque regressor at qdd_db) and Hbar_b*^-1 (computeMinverse). Plant, on one
    model holding both arms: ABA for each of the four RK4 stages, and the sensor at three
    inner stages and at the new state (one Jacobian pass, the two sensor frames'
    placements and Jacobians each); the first stage and the next measurement reuse the
    sensor at the state. Reading a placement's matrix (SE3.homogeneous) is not counted.
    Arrays are preallocated; the state does not move.
    """
    nominal, truth = run.controller.system, run.plant.system
    lm, ld = nominal.leader.model, nominal.leader.data
    fm, fd = nominal.follower.model, nominal.follower.data
    leader_tool, follower_tool = nominal.leader.tool_frame_id, nominal.follower.tool_frame_id
    both = truth.combined()
    cm, cd = both.model, both.model.createData()
    q_b, v_b = run.plant.q_leader.copy(), run.plant.v_leader.copy()
    q_a, v_a = run.plant.q_follower.copy(), run.plant.v_follower.copy()
    a_b, a_a = np.zeros(lm.nv), np.zeros(fm.nv)
    q, v, tau = np.concatenate([q_b, q_a]), np.concatenate([v_b, v_a]), np.zeros(cm.nv)

    def period() -> None:
        pin.computeJointJacobians(lm, ld, q_b)
        pin.updateFramePlacement(lm, ld, leader_tool)
        pin.getFrameJacobian(lm, ld, leader_tool, _LWA)
        pin.computeJointJacobiansTimeVariation(lm, ld, q_b, v_b)
        pin.getFrameJacobianTimeVariation(lm, ld, leader_tool, _LWA)
        pin.computeJointJacobiansTimeVariation(fm, fd, q_a, v_a)
        pin.getFrameJacobian(fm, fd, follower_tool, _LWA)
        pin.getFrameJacobianTimeVariation(fm, fd, follower_tool, _LWA)
        pin.rnea(lm, ld, q_b, v_b, a_b)
        pin.rnea(fm, fd, q_a, v_a, a_a)
        pin.computeJointTorqueRegressor(lm, ld, q_b, v_b, a_b)
        pin.computeMinverse(lm, ld, q_b)
        for _ in range(4):
            pin.computeJointJacobians(cm, cd, q)
            pin.updateFramePlacement(cm, cd, both.tool_frame_id)
            pin.updateFramePlacement(cm, cd, both.contact_frame_id)
            pin.getFrameJacobian(cm, cd, both.tool_frame_id, _LWA)
            pin.getFrameJacobian(cm, cd, both.contact_frame_id, _LWA)
            pin.aba(cm, cd, q, v, tau)

    return period


def time_logging(config: dict, calls: int) -> dict[str, dict[str, float]]:
    """Per-period times of what ``simulate`` computes beside the loop for its log.

    ``true_parameters`` runs every period; the object's pose and eq 34 are computed after
    the run from the logged joint positions, in batches: their times here are those of a
    batch of ``calls`` logged periods (eq 34 on every tenth of them), per period.
    """
    run = build_run(config, CONTROLLER)
    plant = run.plant
    rows_b, rows_a = [], []
    monitor = simulate_module.TruthMonitor(plant, run.controller)
    monitor.true_parameters(0)
    for _ in range(calls):
        out = run.controller.step(plant.measure())
        plant.step(out.tau_leader, out.tau_follower, run.controller.period)
        rows_b.append(plant.q_leader.copy())
        rows_a.append(plant.q_follower.copy())
    q_b, q_a = np.array(rows_b), np.array(rows_a)
    clock = time.perf_counter_ns
    results = {}
    samples = []
    for k in range(calls + calls // 10):
        t0 = clock()
        monitor.true_parameters(k)
        t1 = clock()
        if k >= calls // 10:
            samples.append(t1 - t0)
    results["true_parameters"] = _stats(samples)
    for name, batch in (
        ("object_pose", lambda: plant.system.object_poses(q_b)),
        ("eq34", lambda: monitor.eq34_rows(q_b, q_a, eq34_python(monitor))),
    ):
        batch()
        per_period = []
        for _ in range(5):
            t0 = clock()
            batch()
            per_period.append((clock() - t0) / calls)
        results[name] = _stats(per_period)
    return results


def time_cases(config: dict, repeats: int) -> dict[str, dict[str, float]]:
    """:func:`time_case` of both engines, their repeats interleaved (same machine state)."""
    walls: dict[str, list] = {"python": [], "compiled": []}
    builds: dict[str, list] = {"python": [], "compiled": []}
    runs = {}
    for _ in range(repeats):
        for engine in walls:
            build, wall, runs[engine] = _run_case(config, engine)
            builds[engine].append(build)
            walls[engine].append(wall)
    return {engine: _case(runs[engine], builds[engine], walls[engine]) for engine in walls}


class _PythonStep(CooperativeController):
    """coopctrl's controller with its ``step`` overridden by the controller's Python
    statement (tests/oracle_control.py): the core calls it back each period."""

    def step(self, m):
        return oracle_step(self, m)


def _loop_of(run, engine: str):
    """The plant and controller to simulate: ``"compiled"`` coopctrl's own (all in the
    core); ``"python"`` both called back, every step in Python (what the Python loop,
    now tests/oracle.py, ran)."""
    if engine == "compiled":
        return run.plant, run.controller
    controller = object.__new__(_PythonStep)
    controller.__dict__.update(run.controller.__dict__)
    return InterfacePlant(run.plant, report_truth=True, stepped=OraclePlant(run.plant)), controller


def _run_case(config: dict, engine: str):
    t0 = time.perf_counter_ns()
    run = build_run(config, CONTROLLER)
    t1 = time.perf_counter_ns()
    log = simulate_module.simulate(*_loop_of(run, engine), run.duration)
    t2 = time.perf_counter_ns()
    if log.diverged:
        raise RuntimeError(f"the {run.name} case diverged: {log.message}")
    if (engine == "python") != bool(log.python):
        raise RuntimeError(f"asked for the {engine} loop, got {log.python or 'the core'}")
    return t1 - t0, t2 - t1, run


def time_case(config: dict, repeats: int, engine: str = "python") -> dict[str, float]:
    """Wall time of the whole case: build_run, then simulate (median over ``repeats``)."""
    builds, walls = [], []
    for _ in range(repeats):
        build, wall, run = _run_case(config, engine)
        builds.append(build)
        walls.append(wall)
    return _case(run, builds, walls)


def _case(run, builds: list, walls: list) -> dict[str, float]:
    duration = float(run.duration)
    wall = float(np.median(walls)) * 1e-9
    steps = round(duration / run.controller.period)
    return {
        "sim_time_s": duration,
        "steps": steps,
        "wall_time_s": wall,
        "wall_times_s": [w * 1e-9 for w in walls],
        "build_time_s": float(np.median(builds)) * 1e-9,
        "per_period_ns": wall * 1e9 / steps,
        "sim_over_wall": duration / wall,
    }


def peak_memory(config: dict, engine: str = "python") -> dict[str, float]:
    """Peak Python allocations of one run (tracemalloc) and the process's peak RSS.

    tracemalloc sees numpy's buffers (the log among them), not C++'s own allocations.
    """
    tracemalloc.start()
    run = build_run(config, CONTROLLER)
    simulate_module.simulate(*_loop_of(run, engine), run.duration)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    maxrss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # [KiB] on Linux
    return {"tracemalloc_peak_mib": peak / 2**20, "maxrss_mib": maxrss_kib / 2**10}


#: The measurements of one case, each a step of the progress bar.
STAGES = 6


def measure_all(
    quick: bool, case_name: str = CASE, repeats: int = 5, bar: Progress | None = None
) -> dict:
    """Every measurement of one case, as a JSON-ready dict (``bar`` advances by STAGES)."""
    config = _config(case_name, quick)
    warmup, iterations = (20, 100) if quick else (300, 3000)
    advance = bar.update if bar is not None else (lambda: None)
    loop = time_loop(config, warmup, iterations)
    advance()
    fast = time_compiled(config, warmup, iterations)
    floor_counts = fast.pop("floor_calls")
    in_run = time_in_run(config, fast.pop("typical_made"), 100, 5 if quick else 20)
    advance()
    logging = time_logging(config, 50 if quick else 2000)
    advance()
    cases = time_cases(config, 1 if quick else repeats)
    case = cases["python"]
    advance()
    # Compiled first: the process's peak RSS only grows.
    fast_memory = peak_memory(config, "compiled")
    advance()
    memory = peak_memory(config)
    advance()
    full = loop["full_step"]["median_ns"]
    fast_full = fast["full_step"]["median_ns"]
    return {
        "meta": {
            "case": case_name,
            "controller": CONTROLLER,
            "quick": quick,
            "date": time.strftime("%Y-%m-%d %H:%M:%S"),
            "python": platform.python_version(),
            "pinocchio": pin.__version__,
            "numpy": np.__version__,
            "machine": platform.machine(),
            "processor": platform.processor(),
        },
        "timings": loop,
        "logging": logging,
        "case": case,
        "ratios": {
            "step_over_floor": full / loop["floor"]["median_ns"],
            "sim_over_wall": case["sim_over_wall"],
            # Mean, not median: the case's time per period is a mean too.
            "loop_overhead_ns": case["per_period_ns"] - loop["full_step"]["mean_ns"],
        },
        "memory": memory,
        "compiled": {
            "timings": fast,
            "in_run": in_run,
            "floor_calls": floor_counts,
            "case": cases["compiled"],
            "ratios": {
                "step_over_floor": in_run["full_step"]["median_ns"] / in_run["floor"]["median_ns"],
                # The step's tail (its p95 is well above its median) shows in the means.
                "step_over_floor_mean": in_run["full_step"]["mean_ns"] / in_run["floor"]["mean_ns"],
                "called_step_over_floor": fast_full / fast["floor"]["median_ns"],
                "call_over_floor": fast["call"]["median_ns"] / fast["floor"]["median_ns"],
                "step_over_python_floor": fast_full / loop["floor"]["median_ns"],
                "sim_over_wall": cases["compiled"]["sim_over_wall"],
                "case_speedup_over_python": case["wall_time_s"] / cases["compiled"]["wall_time_s"],
            },
            "memory": fast_memory,
        },
    }


def _us(ns: float) -> str:
    return f"{ns / 1e3:9.1f} us"


def print_table(results: dict) -> None:
    """The results as a short table."""
    print(f"{results['meta']['case']} / {results['meta']['controller']}")
    print(f"{'Python loop (the oracles) per call':34s} {'median':>12s} {'p95':>12s}")
    for name, value in {**results["timings"], **results["logging"]}.items():
        print(f"{name:34s} {_us(value['median_ns'])} {_us(value['p95_ns'])}")
    case, ratios, memory = results["case"], results["ratios"], results["memory"]
    print(
        f"case: {case['sim_time_s']:g} s simulated in {case['wall_time_s']:.3f} s wall"
        f" (build {case['build_time_s']:.3f} s), {_us(case['per_period_ns']).strip()} per period"
    )
    print(f"sim / wall    {ratios['sim_over_wall']:8.2f}")
    print(f"step / floor  {ratios['step_over_floor']:8.2f}")
    print(f"loop overhead {_us(ratios['loop_overhead_ns'])} per period (logging in simulate)")
    print(
        f"memory: tracemalloc peak {memory['tracemalloc_peak_mib']:.1f} MiB,"
        f" max RSS {memory['maxrss_mib']:.1f} MiB"
    )
    fast = results.get("compiled")
    if fast is None:
        return
    print()
    print(f"compiled loop {'per period':20s} {'median':>12s} {'p95':>12s}")
    for name, value in fast["timings"].items():
        if "median_ns" in value:
            print(f"{name:34s} {_us(value['median_ns'])} {_us(value['p95_ns'])}")
    typical = fast["floor_calls"]
    print(f"floor: {typical['calls']} ({typical['share_of_periods']:.0%} of the periods)")
    print(f"{'as simulate runs it (core clock)':34s} {'median':>12s} {'p95':>12s}")
    for name, value in fast["in_run"].items():
        print(f"{name:34s} {_us(value['median_ns'])} {_us(value['p95_ns'])}")
    case, ratios, memory = fast["case"], fast["ratios"], fast["memory"]
    print(
        f"case: {case['sim_time_s']:g} s simulated in {case['wall_time_s']:.3f} s wall"
        f" (build {case['build_time_s']:.3f} s), {_us(case['per_period_ns']).strip()} per period"
    )
    print(f"sim / wall    {ratios['sim_over_wall']:8.2f}")
    print(
        f"step / floor  {ratios['step_over_floor']:8.2f}  (as simulate runs it;"
        f" the floor: the same calls from C++; means {ratios['step_over_floor_mean']:.2f})"
    )
    print(
        f"step / floor  {ratios['called_step_over_floor']:8.2f}  (one period a call from Python,"
        " the floor right after it)"
    )
    print(f"call / floor  {ratios['call_over_floor']:8.2f}  (one period called from Python)")
    print(f"step / Python floor {ratios['step_over_python_floor']:8.2f}")
    print(f"case speed-up over the Python loop {ratios['case_speedup_over_python']:8.2f}")
    print(
        f"memory: tracemalloc peak {memory['tracemalloc_peak_mib']:.1f} MiB,"
        f" max RSS {memory['maxrss_mib']:.1f} MiB"
    )


def print_comparison(old: dict, new: dict) -> None:
    """Median times and ratios of ``new`` against ``old``."""
    print(f"against {old['meta'].get('date', '?')}:")
    print(f"{'median':34s} {'old':>12s} {'new':>12s} {'new/old':>8s}")
    for section in ("timings", "logging"):
        for name, value in new[section].items():
            if name in old.get(section, {}):
                before, after = old[section][name]["median_ns"], value["median_ns"]
                print(f"{name:34s} {_us(before)} {_us(after)} {after / before:8.3f}")
    before, after = old["case"]["wall_time_s"], new["case"]["wall_time_s"]
    print(f"{'case wall time':34s} {before:10.3f} s {after:10.3f} s {after / before:8.3f}")
    for name in ("sim_over_wall", "step_over_floor"):
        before, after = old["ratios"][name], new["ratios"][name]
        print(f"{name:34s} {before:12.2f} {after:12.2f} {after / before:8.3f}")
    if "compiled" in old and "compiled" in new:
        for name, value in new["compiled"]["timings"].items():
            if name in old["compiled"]["timings"] and "median_ns" in value:
                before, after = old["compiled"]["timings"][name]["median_ns"], value["median_ns"]
                print(f"{'compiled ' + name:34s} {_us(before)} {_us(after)} {after / before:8.3f}")
        for name in ("sim_over_wall", "step_over_floor"):
            before, after = old["compiled"]["ratios"][name], new["compiled"]["ratios"][name]
            print(f"{'compiled ' + name:34s} {before:12.2f} {after:12.2f} {after / before:8.3f}")


README = Path(__file__).resolve().parents[1] / "README.md"
MARKER_START, MARKER_END = "<!-- speed-table:start -->", "<!-- speed-table:end -->"


def readme_region(results: dict, command: str) -> str:
    """README's Speed table: per case the compiled step against its floor, the 10 s wall
    times of both loops (median and range of the interleaved repeats) and their ratios."""
    lines = [
        f"Measured with `{command}` on {platform.processor() or platform.machine()}"
        f" ({os.cpu_count()} cores), Python {platform.python_version()}, Pinocchio"
        f" {pin.__version__}, {time.strftime('%Y-%m-%d %H:%M')} (adaptive-robust; medians;"
        " both loops interleaved in one run, so the ratios compare like with like).",
        "",
        "| case | compiled step | its floor | step / floor | step / floor, one period a"
        " call | 10 s case, compiled: wall (range) | real-time factor | Python loop: wall"
        " (range) | speed-up |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for case, result in results.items():
        fast = result["compiled"]
        step, floor = fast["in_run"]["full_step"], fast["in_run"]["floor"]
        compiled, python = fast["case"], result["case"]
        lines.append(
            f"| {case} | {step['median_ns'] / 1e3:.1f} us | {floor['median_ns'] / 1e3:.1f} us"
            f" | {fast['ratios']['step_over_floor']:.2f}x"
            f" | {fast['ratios']['called_step_over_floor']:.2f}x | {_walls(compiled)}"
            f" | {compiled['sim_over_wall']:.1f}x | {_walls(python)}"
            f" | {fast['ratios']['case_speedup_over_python']:.1f}x |"
        )
    return "\n".join(lines)


def _walls(case: dict) -> str:
    walls = case["wall_times_s"]
    return f"{case['wall_time_s']:.3f} s ({min(walls):.3f}-{max(walls):.3f})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--save", type=Path, help="write the results to this JSON file")
    parser.add_argument("--compare", type=Path, help="print the change against this JSON file")
    parser.add_argument("--quick", action="store_true", help="few iterations, a 0.2 s case")
    parser.add_argument(
        "--case",
        dest="cases",
        action="append",
        choices=shipped_scenarios(),
        help="a shipped scenario (repeatable; default: every shipped one, with --quick fig2)",
    )
    parser.add_argument(
        "--repeats", type=int, default=5, help="interleaved runs of each whole case (median)"
    )
    parser.add_argument(
        "--update-readme", action="store_true", help="write the Speed table into README.md"
    )
    args = parser.parse_args(argv)
    if args.update_readme and args.quick:
        parser.error("--update-readme needs a full run, not --quick")
    old = json.loads(args.compare.read_text()) if args.compare else None
    results = {}
    cases = args.cases or ([CASE] if args.quick else shipped_scenarios())
    with Progress(STAGES * len(cases), "speed", unit="measurement") as bar:
        for case in cases:
            results[case] = measure_all(args.quick, case, args.repeats, bar)
            print_table(results[case])
        before = (old or {}).get("cases", {}).get(case)
        if before is None and old is not None and old.get("meta", {}).get("case") == case:
            before = old  # a file of one case, as this script wrote before --case
        if before is not None:
            print()
            print_comparison(before, results[case])
        print()
    if args.save:
        args.save.write_text(json.dumps({"cases": results}, indent=2) + "\n")
        print(f"wrote {args.save}")
    if args.update_readme:
        command = "benchmarks/speed.py " + " ".join(argv if argv is not None else sys.argv[1:])
        region = readme_region(results, command.strip())
        text = README.read_text()
        head, _, rest = text.partition(MARKER_START)
        _, _, tail = rest.partition(MARKER_END)
        README.write_text(f"{head}{MARKER_START}\n{region}\n{MARKER_END}{tail}")
        print(f"updated the Speed table of {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
