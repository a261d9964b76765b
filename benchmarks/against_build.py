"""The 10 s cases in this checkout's coopctrl against another build of it, interleaved.

Run from the repository root, with the Python of another installation (its own venv),
e.g. a build of an older commit:

    git worktree add ../coopctrl-old 39c9432
    (cd ../coopctrl-old && python3 -m venv .venv && .venv/bin/pip install -e .)
    .venv/bin/python benchmarks/against_build.py ../coopctrl-old/.venv/bin/python \\
        [--case fig2 --case fig3] [--repeats 5] [--save PATH]

Each repeat runs the case once in each installation, in a fresh process, and times
build_run (the models, the start poses' IK and the path check, with no path store) and
simulate there (imports and Python start-up are not counted); the two alternate, so both
see the same machine state. Prints the median wall time of each (and the range) and their
ratio, per case and for both, and which checkout each side imported.

The processes start in a temporary folder: ``python -c`` puts the working folder first
on sys.path, so started from this checkout's root the other interpreter imported *this*
checkout's coopctrl and compared it with itself (as every comparison made with this script
before this was fixed did). Each side reports the coopctrl it imported; two sides that
import the same one are refused.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile

from _common import machine, save_json

#: Timed in each installation; either API (typed scenarios, or the older dict ones).
SNIPPET = """
import json, sys, time
case = sys.argv[1]
try:
    from coopctrl.build import build_run
    from coopctrl.scenario import load_scenario as load
except ImportError:
    from coopctrl.scenario import build_run, load_config as load
from coopctrl.simulate import simulate
scenario = load(case)
t0 = time.perf_counter()
run = build_run(scenario, "adaptive-robust")
t1 = time.perf_counter()
log = simulate(run.plant, run.controller, run.duration)
t2 = time.perf_counter()
import coopctrl
print(json.dumps({"build_s": t1 - t0, "simulate_s": t2 - t1, "engine": log.engine,
                  "diverged": bool(log.diverged), "coopctrl": coopctrl.__file__}))
"""


def time_once(python: str, case: str, where: str) -> dict:
    """One run of ``case`` in the installation of ``python``, started in folder ``where``
    (not a checkout: see the module's docstring)."""
    done = subprocess.run(
        [python, "-c", SNIPPET, case], capture_output=True, text=True, check=False, cwd=where
    )
    if done.returncode != 0:
        raise SystemExit(f"{python} failed on {case}: {done.stderr.strip().splitlines()[-1]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("other", help="the Python of the other installation")
    parser.add_argument("--case", dest="cases", action="append", help="default fig2, fig3")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--save", help="write the times and ratios as JSON to this file")
    args = parser.parse_args(argv)
    saved: dict = {"other": args.other, "repeats": args.repeats, "machine": machine()}
    with tempfile.TemporaryDirectory() as where:
        for case in args.cases or ["fig2", "fig3"]:
            saved[case] = compare(case, args.other, args.repeats, where)
    if args.save:
        save_json(args.save, saved)
    return 0


def compare(case: str, other: str, repeats: int, where: str) -> dict:
    """``repeats`` interleaved runs of ``case`` here and in ``other``; prints and returns
    the medians and their ratio."""
    times: dict[str, dict[str, list[float]]] = {
        part: {"this": [], "other": []} for part in ("simulate_s", "build_s")
    }
    engines, imported = {}, {}
    for _ in range(repeats):
        for name, python in (("this", sys.executable), ("other", other)):
            result = time_once(python, case, where)
            for part, values in times.items():
                values[name].append(result[part])
            engines[name], imported[name] = result["engine"], result["coopctrl"]
    if imported["this"] == imported["other"]:
        raise SystemExit(f"both interpreters import the same coopctrl ({imported['this']})")
    out: dict = {"coopctrl": imported}
    for part, sides in times.items():
        medians = {name: statistics.median(values) for name, values in sides.items()}
        for name, values in sides.items():
            print(
                f"{case} {name:5s} ({engines[name]} loop, {imported[name]}): {part[:-2]}"
                f" {medians[name]:.3f} s (range {min(values):.3f}-{max(values):.3f},"
                f" {len(values)} runs)"
            )
        ratio = medians["this"] / medians["other"]
        print(f"{case}: {part[:-2]} this / other = {ratio:.3f}")
        prefix = "" if part == "simulate_s" else "build_"
        out |= {part: sides, f"{prefix}median_s": medians, f"{prefix}this_over_other": ratio}
    return out


if __name__ == "__main__":
    sys.exit(main())
