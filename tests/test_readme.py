"""The README stays true: its Python example runs, and its set-up commands are the two CI uses."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def _section(title: str) -> str:
    text = README.read_text()
    start = text.index(f"## {title}")
    end = text.find("\n## ", start + 1)
    return text[start : end if end > 0 else None]


def test_python_api_example_runs(capsys):
    block = re.findall(r"(?:^    .*\n|^\n)+", _section("Python API"), flags=re.M)
    code = max(block, key=len)
    source = "\n".join(line[4:] for line in code.splitlines())
    exec(compile(source, "README.md", "exec"), {})
    assert capsys.readouterr().out.strip()


def test_setup_has_exactly_two_commands_and_ci_runs_the_test_one():
    commands = re.findall(r"```bash\n(.*?)\n```", _section("Set up"), flags=re.S)
    assert len(commands) == 2
    ci = (README.parent / ".ci" / "run").read_text()
    assert commands[1].strip() in ci
    assert "reproduce" in commands[0]


def test_every_scenario_key_is_documented():
    """README's "Scenario files" names every key the scenario schema accepts."""
    from coopctrl.scenario import SCHEMA

    text = _section("Scenario files")

    def keys(schema, prefix=""):
        for key, value in schema.items():
            yield key
            if isinstance(value, dict):
                yield from keys(value)
            elif isinstance(value, list):
                yield from keys(value[0])

    # A key is named as `key`, a table as [table], [[table]] or [parent.table].
    missing = sorted(
        {key for key in keys(SCHEMA) if not re.search(rf"[`\[.]{re.escape(key)}[`\].]", text)}
    )
    # Kinds and labels are documented as ranges (`mx` ... `mz`, `F_x` ... `T_z`).
    ranges = {"my", "Ixy", "Iyy", "Ixz", "Iyz", "F_y", "F_z", "T_x", "T_y"}
    assert not set(missing) - ranges, f"README does not name scenario keys {missing}"


def test_the_arms_table_is_the_registry():
    """README's "Arms by name" table lists every named arm with its DOF, reach and tool."""
    from coopctrl.arms import ARMS
    from coopctrl.robots import arm_summary

    table = README.read_text().split("<!-- arms-table:start -->")[1].split("<!-- arms-table:end")[0]
    rows = {}
    for line in table.strip().splitlines()[2:]:
        name, dof, reach, tool, _ = (cell.strip().strip("`") for cell in line.strip("|").split("|"))
        rows[name] = (int(dof), float(reach), tool)
    assert list(rows) == list(ARMS)
    for name, (dof, reach, tool) in rows.items():
        assert (dof, tool) == (ARMS[name].dof, ARMS[name].tool_frame)
        assert reach == round(arm_summary(name).reach, 2)
