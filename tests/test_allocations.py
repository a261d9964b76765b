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


@pytest.mark.parametrize("controller", ["adaptive-robust", "extended"])
@pytest.mark.parametrize("case", ["fig2", "panda_box"])  # planar square, spatial redundant
def test_a_control_period_allocates_nothing(case, controller):
    allocations = _allocations()
    try:
        result = allocations.count(case, 5, controller)
    except allocations.NoTraceError as error:
        pytest.skip(str(error))
    assert result["around_a_call"] > 0  # gdb broke on the bindings' own: the count works
    assert result["per_period"] == 0, result["by_function"]
