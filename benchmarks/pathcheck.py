"""How long a run's build takes before the loop, the path check (IK along the desired
motion) included, per shipped case; optionally against another checkout, interleaved.

    .venv/bin/python benchmarks/pathcheck.py [--cases fig2,ur5_box,panda_box]
        [--repeats 5] [--against CHECKOUT] [--save benchmarks/results/pathcheck.json]

Each timing is a fresh process that imports coopctrl, then times ``build_run`` of the case
with no path store, so that the path check runs (:mod:`coopctrl.pathcheck`: the IK of
both arms along the desired motion), besides the start poses' IK and the models.
With ``--against`` another checkout's coopctrl (its compiled core built in place; the
processes start outside both checkouts, so ``python -m`` path rules cannot mix them up)
is timed between this one's, the ratio of medians taken within the run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CASES = ("fig2", "ur5_box", "panda_box")
#: What one timing process runs: the build, timed (the imports before it are not).
PROBE = """
import json, sys, time
import coopctrl
from coopctrl.build import build_run
from coopctrl.scenario import load_scenario
scenario = load_scenario(sys.argv[1])
start = time.perf_counter()
build_run(scenario, "adaptive-robust")
built = time.perf_counter() - start
print(json.dumps({"build_s": built, "module": coopctrl.__file__}))
"""


def _probe(checkout: Path, case: str, folder: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(checkout), "COOPCTRL_CACHE": "off"}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, case],
        env=env,
        cwd=folder,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def measure(cases, repeats: int, against: Path | None) -> dict:
    sides = {"this": REPO} | ({"against": against} if against else {})
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="coopctrl-pathcheck-") as folder:
        modules = {name: _probe(path, cases[0], folder)["module"] for name, path in sides.items()}
        if against and modules["this"] == modules["against"]:
            raise SystemExit(f"--against {against} imports this checkout's coopctrl")
        for case in cases:
            samples: dict = {name: [] for name in sides}
            for _ in range(repeats):
                for name, path in sides.items():
                    samples[name].append(_probe(path, case, folder)["build_s"])
            entry = {
                name: {"build_s": got, "median_build_s": statistics.median(got)}
                for name, got in samples.items()
            }
            if against:
                ratio = entry["this"]["median_build_s"] / entry["against"]["median_build_s"]
                entry["build_ratio"] = ratio
            results[case] = entry
    return {"commits": {name: _commit(path) for name, path in sides.items()}, "cases": results}


def _commit(checkout: Path) -> str:
    """The checkout's commit (and "+changes" when its tree differs), for the record."""

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(checkout), *args], capture_output=True, text=True, check=False
        ).stdout.strip()

    sha = git("rev-parse", "--short", "HEAD") or "unknown"
    return sha + ("+changes" if git("status", "--porcelain", "--untracked-files=no") else "")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--against", type=Path, default=None)
    parser.add_argument("--save", type=Path, default=None)
    args = parser.parse_args(argv)
    cases = [case for case in args.cases.split(",") if case]
    against = args.against.resolve() if args.against else None
    result = measure(cases, args.repeats, against)
    result |= {"date": time.strftime("%Y-%m-%d %H:%M"), "load_average": os.getloadavg()}
    for case, entry in result["cases"].items():
        this = entry["this"]
        line = f"{case}: build {this['median_build_s']:.3f} s"
        line += f" ({min(this['build_s']):.3f}-{max(this['build_s']):.3f})"
        if against:
            other = entry["against"]
            line += f"; against {other['median_build_s']:.3f} s"
            line += f" ({min(other['build_s']):.3f}-{max(other['build_s']):.3f}):"
            line += f" {entry['build_ratio']:.2f}x"
        print(line)
    if args.save:
        args.save.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
