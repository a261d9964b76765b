"""benchmarks/speed.py keeps working: --quick runs as a script and writes the JSON it promises.

Only the structure is checked, never a timing: the machine is shared and noisy.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from oracle_control import oracle_step
from oracle_plant import OraclePlant

from coopctrl import twins

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "speed.py"
STATS = {"median_ns", "p95_ns", "mean_ns", "n"}
TIMINGS = {"measure", "controller_step", "plant_step", "full_step", "floor"}


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> tuple[dict, str]:
    """The saved JSON and the printed table of one ``--quick --save`` run."""
    path = tmp_path_factory.mktemp("speed") / "quick.json"
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--save", str(path)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(path.read_text())["cases"]["fig2"], done.stdout


def test_quick_run_saves_every_measurement(quick) -> None:
    results, _ = quick
    assert {"meta", "timings", "logging", "case", "ratios", "memory"} <= set(results)
    assert results["meta"]["quick"] is True
    assert set(results["timings"]) >= TIMINGS
    for name, stats in {**results["timings"], **results["logging"]}.items():
        assert set(stats) >= STATS, name
        assert stats["n"] > 0, name
    assert {"object_pose"} <= set(results["logging"])
    expected_case = {"sim_time_s", "steps", "wall_time_s", "build_time_s", "sim_over_wall"}
    assert expected_case <= set(results["case"])
    assert results["case"]["sim_time_s"] == pytest.approx(0.2)
    assert {"step_over_floor", "sim_over_wall", "loop_overhead_ns"} <= set(results["ratios"])
    assert {"tracemalloc_peak_mib", "maxrss_mib"} <= set(results["memory"])
    fast = results["compiled"]
    assert set(fast["timings"]) >= {"controller_step", "plant_step", "full_step", "call", "floor"}
    for name, stats in fast["timings"].items():
        assert set(stats) >= STATS and stats["n"] > 0, name
    # The floor makes the calls a period made: some of every kind the loop needs.
    calls = fast["floor_calls"]["calls"]
    # RK4: four ABA under the sensor wrench (external forces) a period.
    assert calls["both"]["aba+fext"] == 4 and calls["leader"]["rnea"] == 1
    assert expected_case <= set(fast["case"])
    assert fast["case"]["sim_time_s"] == pytest.approx(0.2)
    # As simulate runs it: every period of the case on the core's clock, the floor replayed
    # after each of the five stretches.
    in_run = fast["in_run"]
    assert set(in_run) == {"controller_step", "plant_step", "full_step", "floor"}
    assert in_run["full_step"]["n"] == fast["case"]["steps"] and in_run["floor"]["n"] == 500
    assert {
        "step_over_floor",
        "step_over_floor_mean",
        "called_step_over_floor",
        "call_over_floor",
        "step_over_python_floor",
        "sim_over_wall",
        "case_speedup_over_python",
    } <= set(fast["ratios"])


def test_quick_run_prints_the_table(quick) -> None:
    _, table = quick
    for label in ("controller_step", "plant_step", "floor", "sim / wall", "step / floor"):
        assert label in table
    assert "compiled loop" in table and "call / floor" in table
    assert "as simulate runs it" in table and "one period a call from Python" in table


def _speed_module():
    """benchmarks/speed.py as a module (its folder on sys.path, for _common)."""
    if str(SCRIPT.parent) not in sys.path:
        sys.path.insert(0, str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location("speed", SCRIPT)
    speed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(speed)
    return speed


def test_compare_prints_the_change(quick, capsys) -> None:
    speed = _speed_module()
    results, _ = quick
    speed.print_comparison(results, results)
    printed = capsys.readouterr().out
    assert "controller_step" in printed and "step_over_floor" in printed
    assert "compiled full_step" in printed
    assert "1.000" in printed  # a run against itself changes by a factor 1


def _count_pinocchio_calls(monkeypatch, run_calls) -> dict[str, float]:
    """Pinocchio calls made by ``run_calls()``, by function name."""
    import collections

    import pinocchio as pin

    counts: collections.Counter = collections.Counter()
    for name in dir(pin):
        function = getattr(pin, name)
        if name.startswith("_") or not name[0].islower() or not callable(function):
            continue
        if isinstance(function, type):
            continue

        def counted(*args, _name=name, _function=function, **kwargs):
            counts[_name] += 1
            return _function(*args, **kwargs)

        monkeypatch.setattr(pin, name, counted)
    run_calls()
    monkeypatch.undo()
    return dict(counts)


def test_floor_makes_the_pinocchio_calls_of_one_loop_period(monkeypatch) -> None:
    # The floor's docstring lists them; this keeps that list true of the loop.
    speed = _speed_module()
    from coopctrl.build import build_run
    from coopctrl.scenario import load_scenario

    config = load_scenario(speed.CASE)
    run = build_run(config, speed.CONTROLLER)
    # The Python loop's plant and controller are the oracles (tests/oracle_plant.py,
    # tests/oracle_control.py): coopctrl's own step in the core, without Python Pinocchio calls.
    plant, controller = OraclePlant(run.plant), run.controller
    for _ in range(20):
        out = oracle_step(controller, plant.measure())
        plant.step(out.tau_leader, out.tau_follower, controller.period)
    periods = 200

    def loop() -> None:
        for _ in range(periods):
            out = oracle_step(controller, plant.measure())
            plant.step(out.tau_leader, out.tau_follower, controller.period)

    floor = speed.floor_calls(build_run(config, speed.CONTROLLER))
    # The references' IK iterates in the core (coopctrl.kinematics): its twins count them.
    arms = [twins.ArmTwin.of(arm) for arm in (controller.system.leader, controller.system.follower)]
    before = [twin.calls() for twin in arms]
    in_loop = _count_pinocchio_calls(monkeypatch, loop)
    for twin, start in zip(arms, before, strict=True):
        for name, count in twin.calls().items():
            if count > start[name]:
                in_loop[name] = in_loop.get(name, 0) + count - start[name]
    in_floor = _count_pinocchio_calls(monkeypatch, floor)
    assert set(in_loop) == set(in_floor)
    for name, count in in_floor.items():
        # An IK start that misses the tolerance costs one Newton step (about 1 period in 10^4).
        assert count * periods <= in_loop[name] <= count * periods * 1.02 + 2, name
