"""Random overrides and random TOML thrown at ``coopctrl run``, in one process under a
memory cap; run by tests/test_property.py (``python tests/property_runs.py N``).

Each example is a command line: a shipped scenario or a TOML file (fig2 changed at random,
or random text), up to four random ``--set`` overrides, a controller, with
a small compute budget so that every run is short. The outcome must be one of: exit 0 or
3 with a complete, loadable run folder whose every number is finite; or exit 2 with one
``coopctrl: error:`` line. Anything else (an exception, another status, a NaN, a file
outside ``--out``) fails the example. The counts are printed as JSON on the last line.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import resource
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import psutil
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

from coopctrl.cli import main
from coopctrl.runio import load_run
from coopctrl.scenario import Scenario, load_scenario

MEMORY_CAP = 2 * 2**30  # [bytes] of address space above what the process holds at start
#: A budget that keeps every run short: about 2 s of simulated time at most.
BUDGET = ["--max-steps", "3000", "--max-ik", "4000", "--max-memory", "256M"]
#: The scenarios' motion held still for 50 ms: a run that ends well unless changed.
STILL = [
    "duration=0.05",
    "reference.end=[1.38, 0.0, 0.0]",
    "reference.x=[]",
    "reference.y=[]",
    "reference.phi=[]",
]
BASE = load_scenario("fig2", STILL).as_dict()
#: Every key of the model (a list's entries as [0] and [1]), and some it does not have.
KEYS = sorted(
    {name.replace("[]", f"[{i}]") for name, _, _ in Scenario.all_keys() for i in (0, 1)}
    | {"nope", "gains.nope", "object.weight", "disturbance[9].start", "system.box.nope"}
)
WORDS = [
    "known", "object.mass", "object.Izz", "leader.link3.mass", "ur5", "panda", "planar",
    "spatial", "leader", "follower", "planar_3dof", "object", "../escape", "/tmp", "", ".",
    "tool", "grasp", "contact", "nan", "inf",
]  # fmt: skip
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-3.0, max_value=3.0),
    st.floats(min_value=1e-3, max_value=1e3),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.sampled_from([0, 1, 2, -1, 0.5, 1e-30, 1e30, 1e-31, 1e31, 10**400, 5e-324, 1e308]),
)
TEXTS = st.one_of(st.sampled_from(WORDS), st.text(max_size=10))
SCALARS = st.one_of(NUMBERS, TEXTS, st.booleans())
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=7)
    | st.dictionaries(st.sampled_from(["arm", "start", "end", "torque", "t", "mass"]), inner,
                      max_size=4),
    max_leaves=12,
)  # fmt: skip


def toml_value(value) -> str:
    """``value`` as TOML text (NaN and infinities as TOML writes them)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    return "[" + ", ".join(toml_value(item) for item in value) + "]"


def toml_document(data: dict) -> str:
    """A TOML document of nested tables, lists of tables and values."""
    lines, tables = [], []
    for name, value in data.items():
        if isinstance(value, dict):
            tables.append((name, value))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            tables.extend((f"[{name}]", item) for item in value)
        else:
            lines.append(f"{json.dumps(name)} = {toml_value(value)}")
    text = "\n".join(lines) + "\n"
    for name, table in tables:
        header = f"[{name}]" if name.startswith("[") else name
        text += f"\n[{header}]\n" + _table_body(table, header)
    return text


def _table_body(table: dict, header: str) -> str:
    text, nested = "", []
    for key, value in table.items():
        if isinstance(value, dict):
            nested.append((key, value))
        else:
            text += f"{json.dumps(key)} = {toml_value(value)}\n"
    for key, value in nested:
        text += f"\n[{header.strip('[]')}.{json.dumps(key)}]\n" + _table_body(value, key)
    return text


@st.composite
def scenario_files(draw) -> bytes:
    """fig2 (held still for 50 ms) with random keys set or deleted, or random text."""
    kind = draw(st.sampled_from(["mutated", "mutated", "mutated", "text", "bytes"]))
    if kind == "text":
        return draw(st.text(max_size=200)).encode()
    if kind == "bytes":
        return draw(st.binary(max_size=200))
    data = json.loads(json.dumps(BASE))
    for _ in range(draw(st.integers(0, 3))):
        path = draw(st.sampled_from(KEYS)).replace("[0]", "").replace("[1]", "").split(".")
        node = data
        for part in path[:-1]:
            node = node.setdefault(part, {}) if isinstance(node.get(part, {}), dict) else {}
        if draw(st.booleans()):
            node.pop(path[-1], None)
        else:
            node[path[-1]] = draw(VALUES)
    return toml_document(data).encode()


def _numbers(data, prefix=""):
    """(dotted key, value) of every number and list of numbers in scenario data."""
    for key, value in data.items():
        if isinstance(value, dict):
            yield from _numbers(value, f"{prefix}{key}.")
        elif _numeric(value) or (isinstance(value, list) and value and all(map(_numeric, value))):
            yield f"{prefix}{key}", value


def _numeric(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


#: fig2's numeric keys and values: a change of them by a factor is mostly a valid run.
PLAUSIBLE = sorted(_numbers(BASE))


@st.composite
def plausible(draw) -> str:
    """One of fig2's numbers scaled by a factor of 0.3 to 3 (a research value)."""
    key, value = draw(st.sampled_from(PLAUSIBLE))
    factor = draw(st.floats(min_value=0.3, max_value=3.0))
    changed = [v * factor for v in value] if isinstance(value, list) else value * factor
    return f"{key}={toml_value(changed)}"


@st.composite
def command_lines(draw) -> tuple[list[str], bytes | None]:
    """A ``coopctrl run`` command line (without --out) and the scenario file it names."""
    file = draw(scenario_files()) if draw(st.integers(0, 2)) == 0 else None
    name = draw(st.sampled_from(["fig2", "fig2", "fig3", "fig2-follower"]))
    argv = ["run", "SCENARIO" if file is not None else name]
    # Mostly held still; else the whole motion in 0.1 s, which often diverges.
    for change in STILL if draw(st.integers(0, 3)) else ["duration=0.1"]:
        argv += ["--set", change]
    for _ in range(draw(st.integers(0, 4))):
        kind = draw(st.integers(0, 9))
        if kind == 0:
            argv += ["--set", draw(st.text(max_size=20))]
        elif kind <= 6:
            argv += ["--set", draw(plausible())]
        else:
            argv += ["--set", f"{draw(st.sampled_from(KEYS))}={toml_value(draw(VALUES))}"]
    argv += ["--controller", draw(st.sampled_from(["adaptive-robust", "inverse-dynamics",
                                                   "robust", "adaptive"]))]  # fmt: skip
    return argv, file


COUNTS = {"examples": 0, "refused": 0, "ran": 0, "diverged": 0}


def check(case: tuple[list[str], bytes | None]) -> None:
    """Run one command line in a fresh folder and check its outcome (module docstring)."""
    argv, file = case
    root = Path(tempfile.mkdtemp(prefix="coopctrl-property-"))
    try:
        if file is not None:
            (root / "input").mkdir()
            (root / "input" / "scenario.toml").write_bytes(file)
            argv = [str(root / "input" / "scenario.toml") if a == "SCENARIO" else a for a in argv]
        out = root / "out"
        stdout, stderr = io.StringIO(), io.StringIO()
        with (
            contextlib.redirect_stdout(stdout),
            contextlib.redirect_stderr(stderr),
            warnings.catch_warnings(),
        ):
            warnings.simplefilter("ignore")
            status = main([*argv, "--out", str(out), "--quiet", "--no-figures", *BUDGET])
        _outcome(status, stderr.getvalue(), out)
        strays = [p for p in root.iterdir() if p.name not in ("input", "out")]
        assert not strays, f"written outside --out: {strays}"
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _outcome(status: int, err: str, out: Path) -> None:
    COUNTS["examples"] += 1
    if status == 2:
        lines = [line for line in err.splitlines() if not line.startswith("coopctrl: warning:")]
        assert len(lines) == 1 and lines[0].startswith("coopctrl: error:"), err
        COUNTS["refused"] += 1
        return
    assert status in (0, 3), (status, err)
    record = load_run(out, allow_diverged=True)  # complete, strict JSON, finite signals
    assert record.diverged == (status == 3)
    for name, signal in record.signals.items():
        assert np.all(np.isfinite(signal)), name
    COUNTS["diverged" if status == 3 else "ran"] += 1


def run(examples: int) -> dict:
    """Check ``examples`` random command lines (a fixed sequence); the counts."""
    start = time.perf_counter()
    # hypothesis keeps caches in its home folder: a temporary one, not the checkout.
    home = tempfile.mkdtemp(prefix="coopctrl-hypothesis-")
    set_hypothesis_home_dir(home)
    limit = psutil.Process().memory_info().vms + MEMORY_CAP
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    property_test = settings(
        max_examples=examples,
        derandomize=True,
        database=None,
        deadline=None,
        print_blob=True,
        suppress_health_check=list(HealthCheck),
    )(given(command_lines())(check))
    try:
        property_test()
    finally:
        shutil.rmtree(home, ignore_errors=True)
    return {**COUNTS, "wall_s": round(time.perf_counter() - start, 1)}


if __name__ == "__main__":
    print(json.dumps(run(int(sys.argv[1]))))
