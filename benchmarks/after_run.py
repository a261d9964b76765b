"""What share of a 10 s run ``simulate`` spends outside the core's loop (issue 12: < 5 %).

Run from the repository root:

    .venv/bin/python benchmarks/after_run.py [--case NAME ...] [--repeats 5] [--save PATH]

For each case (adaptive-robust, the whole scenario), ``simulate`` is timed whole, and
inside it :func:`coopctrl.compiled.run` (the inputs computed ahead, the loop in its
stretches, the state handed back); the rest is what ``simulate`` does before and after
the loop in Python (the checks, the log's columns, the object's pose and eq 34 of every
logged row, which the core computes in batches). Medians of ``--repeats`` runs; the
share is the median of the per-run shares.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings

from _common import machine, save_json

from coopctrl import compiled
from coopctrl.build import build_run
from coopctrl.progress import Progress
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate

CASES = ("fig2", "fig3", "ur5_box", "panda_box")
TARGET = 0.05


def time_case(case: str, repeats: int, bar: Progress | None = None) -> dict:
    """simulate's wall time, compiled.run's inside it, and the share outside, per run."""
    inner: list[float] = []
    run_compiled = compiled.run

    def timed(*args, **kwargs):
        start = time.perf_counter()
        try:
            return run_compiled(*args, **kwargs)
        finally:
            inner.append(time.perf_counter() - start)

    totals = []
    compiled.run = timed
    try:
        for _ in range(repeats):
            run = build_run(load_scenario(case), "adaptive-robust")
            start = time.perf_counter()
            log = simulate(run.plant, run.controller, run.duration)
            totals.append(time.perf_counter() - start)
            if log.diverged:
                raise SystemExit(f"{case} diverged: {log.message}")
            if bar is not None:
                bar.update()
    finally:
        compiled.run = run_compiled
    shares = [(total - loop) / total for total, loop in zip(totals, inner, strict=True)]
    return {
        "simulate_s": statistics.median(totals),
        "loop_s": statistics.median(inner),
        "outside_share": statistics.median(shares),
        "outside_share_range": [min(shares), max(shares)],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", dest="cases", action="append", choices=CASES)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--save", help="write the results as JSON to this file")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", UserWarning)
    results = {"machine": machine(), "target_share": TARGET, "cases": {}}
    cases = args.cases or CASES
    with Progress(len(cases) * args.repeats, "after_run") as bar:
        rows = {case: time_case(case, args.repeats, bar) for case in cases}
    for case, row in rows.items():
        results["cases"][case] = row
        low, high = (100 * share for share in row["outside_share_range"])
        print(
            f"{case:10s} simulate {row['simulate_s']:.3f} s, loop {row['loop_s']:.3f} s,"
            f" outside the loop {100 * row['outside_share']:.1f} % ({low:.1f}-{high:.1f})"
        )
    if args.save:
        save_json(args.save, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
