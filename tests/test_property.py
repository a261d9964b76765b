"""Property-based hostile input: random overrides and random TOML at ``coopctrl run``
(tests/property_runs.py), in a subprocess whose address space is capped. Every example
must end in a finite, loadable run folder or in one clean ``coopctrl: error:`` line.

The examples are a fixed sequence (hypothesis' derandomize), so a failure is found again
by the same command; the counts (refused, ran, diverged, wall time) are written to
tests/artifacts/property_counts.json.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).with_name("property_runs.py")
ARTIFACTS = Path(__file__).with_name("artifacts")
EXAMPLES = 1000  # the figure, in CI
QUICK_EXAMPLES = 60  # the first of the same sequence, in the quick subset
TIMEOUT = 900  # [s] for 1000 examples; they take about 1.5 minutes on this 2-core machine


def _examples(count: int) -> dict:
    done = subprocess.run(
        [sys.executable, str(SCRIPT), str(count)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert done.returncode == 0, f"{done.stdout[-6000:]}\n{done.stderr[-6000:]}"
    counts = json.loads(done.stdout.strip().splitlines()[-1])
    assert counts["examples"] == count
    assert counts["examples"] == counts["refused"] + counts["ran"] + counts["diverged"]
    return counts


@pytest.mark.slow
def test_a_thousand_random_command_lines_end_cleanly():
    counts = _examples(EXAMPLES)
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "property_counts.json").write_text(json.dumps(counts, indent=2) + "\n")
    # The sequence exercises all three outcomes, not only refusals.
    assert counts["refused"] > 0 and counts["ran"] > 50 and counts["diverged"] > 0, counts


def test_random_command_lines_end_cleanly():
    counts = _examples(QUICK_EXAMPLES)
    assert counts["refused"] > 0 and counts["ran"] + counts["diverged"] > 0, counts
