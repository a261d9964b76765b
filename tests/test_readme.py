"""The README stays true: its Python example runs, and its set-up commands are the two CI uses."""

from __future__ import annotations

import json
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


def test_the_scenario_key_table_is_the_model_s():
    """README's key table is what the typed model generates (`coopctrl schema --markdown`)."""
    from coopctrl.scenario import key_table

    text = _section("Scenario files")
    start, end = "<!-- scenario-keys:start -->\n", "\n<!-- scenario-keys:end -->"
    region = text[text.index(start) + len(start) : text.index(end)]
    assert region == key_table(), "regenerate with: coopctrl schema --markdown"
    for key in ("gains.K_db", "disturbance[].torque", "object.step.t", "estimate.initial"):
        assert f"| `{key}` |" in region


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


def test_the_shipped_json_schema_is_current():
    """scenarios/scenario.schema.json is what the model generates (`coopctrl schema`)."""
    from coopctrl.scenario import SCHEMA_FILE, json_schema

    assert json.loads(SCHEMA_FILE.read_text()) == json_schema(), "regenerate: coopctrl schema"
