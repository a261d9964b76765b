"""Heap allocations the core makes in a control period, counted with gdb.

Run from the repository root (needs gdb; the Debian package ``gdb``):

    .venv/bin/python benchmarks/allocations.py [--case NAME ...] [--controller NAME ...]
        [--periods 10]

For each case and controller a child Python builds the run and runs 300 periods in the
core (every vector sized), then, between SIGTRAP stops, one ``Loop.run`` call of no
period and one of ``--periods`` periods. gdb breaks on malloc, calloc, realloc,
posix_memalign and aligned_alloc in both and prints a backtrace at each. The periods'
allocations are the second call's count less the first's (what the bindings and Python
allocate around a call is the same for both); the backtraces that pass through a
``coopctrl::`` function of the core name where they come from. The child checks that
every call ran its periods without a failure, and the count needs all three stops. A
real-time loop allocates nothing once it runs; the README's Speed section quotes this.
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
CONTROLLERS = ("adaptive-robust", "extended")
ALLOCATORS = ("malloc", "calloc", "realloc", "posix_memalign", "aligned_alloc")
SIZED = 300  # periods run before counting

CHILD = f"""
import os, signal, sys
import numpy as np
from coopctrl import compiled
import coopctrl.simulate as simulate_module
from coopctrl.build import build_run
from coopctrl.scenario import load_scenario
run = build_run(load_scenario(sys.argv[1]), sys.argv[2])
periods = int(sys.argv[3])
steps = {SIZED} + periods
log = simulate_module.Trajectory(steps)
log.columns["t"] = np.zeros(steps)
prepared = compiled.prepare(run.plant, run.controller, steps, log)
clocks = np.zeros((steps, 2))

def call(first, last):
    done, failure, message = prepared.loop.run(first, last, prepared.packed, clocks)
    if done != last - first or failure:
        sys.exit(f"the run stopped after {{done}} of {{last - first}} periods: {{message}}")

call(0, {SIZED})
os.kill(os.getpid(), signal.SIGTRAP)
call({SIZED}, {SIZED})
os.kill(os.getpid(), signal.SIGTRAP)
call({SIZED}, steps)
os.kill(os.getpid(), signal.SIGTRAP)
"""

_BREAK = "break {0}\ncommands\nsilent\nbt 16\ncontinue\nend\n"
GDB = (
    "set pagination off\nset print frame-arguments none\nset breakpoint pending on\n"
    "handle SIGTRAP stop nopass\nrun\necho @@SIZED\\n\n"
    + "".join(_BREAK.format(name) for name in ALLOCATORS)
    + "continue\necho @@NONE\\n\ncontinue\necho @@PERIODS\\n\ncontinue\nquit\n"
)


class NoTraceError(RuntimeError):
    """gdb could not trace the child (not installed, or ptrace forbidden here)."""


def count(case: str, periods: int, controller: str = "adaptive-robust") -> dict:
    """Allocations of ``periods`` periods of ``case`` under ``controller``: ``per_period``
    (all of them, less a call of no period, over ``periods``) and ``by_function`` (those
    whose backtrace passes through the core, by its first core function)."""
    with tempfile.TemporaryDirectory(prefix="coopctrl-alloc-") as folder:
        child, commands = Path(folder) / "child.py", Path(folder) / "gdb.txt"
        child.write_text(CHILD)
        commands.write_text(GDB)
        program = [sys.executable, str(child), case, controller, str(periods)]
        done = subprocess.run(
            ["gdb", "-q", "-batch", "-x", str(commands), "--args", *program],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=REPO,
            check=False,
        )
    output = done.stdout + done.stderr
    if "ptrace" in output and "not permitted" in output:
        raise NoTraceError("gdb may not trace processes here (ptrace not permitted)")
    marks = [output.find(mark) for mark in ("@@SIZED", "@@NONE", "@@PERIODS")]
    if min(marks) < 0 or marks != sorted(marks):
        tail = " ".join(output.strip().splitlines()[-3:])
        raise RuntimeError(f"{case}/{controller}: the child did not reach its stops: {tail}")
    none = _traces(output[marks[0] : marks[1]])
    counted = _traces(output[marks[1] : marks[2]])
    return {
        "per_period": (len(counted) - len(none)) / periods,
        "around_a_call": len(none),
        "by_function": _core_functions(counted),
    }


def _traces(text: str) -> list[str]:
    return re.split(r"\n(?=#0 )", "\n" + text)[1:]


def _core_functions(traces: list[str]) -> dict[str, int]:
    """The first core function of each backtrace that has one (the bindings' excepted)."""
    found: dict[str, int] = {}
    for trace in traces:
        frames = [line for line in trace.splitlines() if line.startswith("#")]
        ours = [f for f in frames if "coopctrl::" in f and "pybind11" not in f.split(" in ")[0]]
        ours = [f for f in ours if "(anonymous namespace)::PyLoop" not in f]
        if ours:
            name = re.search(r"(coopctrl::(?:\(anonymous namespace\)::)?[\w:~]+)", ours[0])
            key = name.group(1) if name else ours[0][:80]
            found[key] = found.get(key, 0) + 1
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", action="append", choices=CASES, help="default: all four")
    parser.add_argument("--controller", action="append", choices=CONTROLLERS)
    parser.add_argument("--periods", type=int, default=10, help="periods counted per run")
    args = parser.parse_args(argv)
    if shutil.which("gdb") is None:
        print("allocations.py: gdb is not installed (apt-get install gdb)", file=sys.stderr)
        return 2
    for case in args.case or CASES:
        for controller in args.controller or CONTROLLERS:
            try:
                result = count(case, args.periods, controller)
            except RuntimeError as error:
                print(f"allocations.py: {error}", file=sys.stderr)
                return 2
            print(
                f"{case} / {controller}: {result['per_period']:g} allocations a period"
                f" ({args.periods} periods; {result['around_a_call']} around a call of none)"
                + (f", in the core: {result['by_function']}" if result["by_function"] else "")
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
