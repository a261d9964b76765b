"""The 10 s cases in this checkout's coopctrl against another build of it, interleaved.

Run from the repository root, with the Python of another installation (its own venv),
e.g. a build of an older commit:

    git worktree add ../coopctrl-old 39c9432
    (cd ../coopctrl-old && python3 -m venv .venv && .venv/bin/pip install -e .)
    .venv/bin/python benchmarks/against_build.py ../coopctrl-old/.venv/bin/python \\
        [--case fig2 --case fig3] [--repeats 5] [--save PATH]

Each repeat runs the case once in each installation, in a fresh process, and times
build_run and simulate there (imports and Python start-up are not counted); the two
alternate, so both see the same machine state. Prints the median wall time of each
(and the range) and their ratio, per case.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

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
print(json.dumps({"build_s": t1 - t0, "simulate_s": t2 - t1, "engine": log.engine,
                  "diverged": bool(log.diverged)}))
"""


def time_once(python: str, case: str) -> dict:
    """One run of ``case`` in the installation of ``python``."""
    done = subprocess.run(
        [python, "-c", SNIPPET, case], capture_output=True, text=True, check=False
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
    for case in args.cases or ["fig2", "fig3"]:
        times: dict[str, list[float]] = {"this": [], "other": []}
        engines = {}
        for _ in range(args.repeats):
            for name, python in (("this", sys.executable), ("other", args.other)):
                result = time_once(python, case)
                times[name].append(result["simulate_s"])
                engines[name] = result["engine"]
        medians = {name: statistics.median(values) for name, values in times.items()}
        for name, values in times.items():
            print(
                f"{case} {name:5s} ({engines[name]} loop): simulate {medians[name]:.3f} s"
                f" (range {min(values):.3f}-{max(values):.3f}, {len(values)} runs)"
            )
        ratio = medians["this"] / medians["other"]
        print(f"{case}: this / other = {ratio:.3f}")
        saved[case] = {"simulate_s": times, "median_s": medians, "this_over_other": ratio}
    if args.save:
        save_json(args.save, saved)
    return 0


if __name__ == "__main__":
    sys.exit(main())
