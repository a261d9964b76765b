"""Heap allocations the core makes in a control period, counted with gdb.

Run from the repository root (needs gdb; the Debian package ``gdb``):

    .venv/bin/python benchmarks/allocations.py [--case NAME ...] [--periods 10]

For each case (adaptive-robust) a child Python builds the run, runs 300 periods in the
core (every vector sized), and stops on SIGTRAP; gdb then breaks on ``malloc`` while the
core runs ``--periods`` more periods in one ``Loop.run`` call, and prints a backtrace at
each. An allocation counts as the core's when a frame of its backtrace is a ``coopctrl::``
function other than the Python bindings' (converting the arrays Python hands over is the
call's, not the period's). A real-time loop allocates nothing once it runs; the README's
Speed section quotes this count.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CASES = ("fig2", "fig3", "ur5_box", "panda_box")

CHILD = """
import os, signal, sys
import numpy as np
from coopctrl import compiled
import coopctrl.simulate as simulate_module
from coopctrl.build import build_run
from coopctrl.scenario import load_scenario
run = build_run(load_scenario(sys.argv[1]), "adaptive-robust")
periods = int(sys.argv[2])
steps = 300 + periods
log = simulate_module.Trajectory(steps)
log.columns["t"] = np.zeros(steps)
prepared = compiled.prepare(run.plant, run.controller, steps, log)
clocks = np.zeros((steps, 2))
prepared.loop.run(0, 300, prepared.packed, clocks)
os.kill(os.getpid(), signal.SIGTRAP)
prepared.loop.run(300, steps, prepared.packed, clocks)
os.kill(os.getpid(), signal.SIGTRAP)
"""

GDB = """set pagination off
set print frame-arguments none
handle SIGTRAP stop nopass
run
break malloc
commands
silent
bt 16
continue
end
continue
quit
"""


def count(case: str, periods: int) -> dict[str, int]:
    """Allocations in ``periods`` periods of ``case``: the core's by function, and all."""
    with tempfile.TemporaryDirectory(prefix="coopctrl-alloc-") as folder:
        child, commands = Path(folder) / "child.py", Path(folder) / "gdb.txt"
        child.write_text(CHILD)
        commands.write_text(GDB)
        program = [sys.executable, str(child), case, str(periods)]
        done = subprocess.run(
            ["gdb", "-q", "-batch", "-x", str(commands), "--args", *program],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=REPO,
            check=False,
        )
    traces = re.split(r"\n(?=#0 )", done.stdout)[1:]
    if not traces and done.returncode != 0:
        raise SystemExit(f"gdb failed on {case}: {done.stderr.strip().splitlines()[-1:]}")
    core: dict[str, int] = {}
    for trace in traces:
        frames = [line for line in trace.splitlines() if line.startswith("#")]
        ours = [f for f in frames if "coopctrl::" in f and "pybind11" not in f.split(" in ")[0]]
        ours = [f for f in ours if "(anonymous namespace)::PyLoop" not in f]
        if ours:
            name = re.search(r"(coopctrl::(?:\(anonymous namespace\)::)?[\w:~]+)", ours[0])
            key = name.group(1) if name else ours[0][:80]
            core[key] = core.get(key, 0) + 1
    return {"core": sum(core.values()), "all": len(traces), "by_function": core}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", action="append", choices=CASES, help="default: all four")
    parser.add_argument("--periods", type=int, default=10, help="periods counted per case")
    args = parser.parse_args(argv)
    if shutil.which("gdb") is None:
        print("allocations.py: gdb is not installed (apt-get install gdb)", file=sys.stderr)
        return 2
    for case in args.case or CASES:
        result = count(case, args.periods)
        print(
            f"{case}: {result['core']} allocations by the core in {args.periods} periods"
            f" ({result['all']} in all, the rest the bindings' and Python's)"
            + (f": {result['by_function']}" if result["by_function"] else "")
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
