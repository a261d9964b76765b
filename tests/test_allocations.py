"""A control period allocates nothing on the heap once its vectors are sized (what a
real-time loop must do): benchmarks/allocations.py counts the core's mallocs with gdb."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "allocations.py"

pytestmark = pytest.mark.skipif(shutil.which("gdb") is None, reason="needs gdb")


def _allocations():
    spec = importlib.util.spec_from_file_location("allocations", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("allocations", module)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("case", ["fig2", "panda_box"])  # planar square, spatial redundant
def test_a_control_period_allocates_nothing(case):
    result = _allocations().count(case, periods=5)
    assert result["all"] > 0  # gdb saw the bindings' own allocations: the count works
    assert result["core"] == 0, result["by_function"]
