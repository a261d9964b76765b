"""The command line: one-line errors with a non-zero status, runs that write their folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from coopctrl.cli import main
from coopctrl.scenario import SCENARIO_DIR


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "fig9", "--out", "OUT"], "fig9"),
        (["run", "fig2", "--set", "object.nope=3", "--out", "OUT"], "object.nope"),
        (["run", "fig2", "--set", "object.mass=-3", "--out", "OUT"], "object.mass"),
        (["run", "fig2", "--set", "gains.K_pb=-1", "--out", "OUT"], "K_pb"),
        (["run", "fig2", "--set", "robust.leader.eps=0", "--out", "OUT"], "eps"),
        (
            ["run", "fig2", "--set", "sensor.stiffness=[1.0,0.0,1.0]", "--out", "OUT"],
            "sensor.stiffness",
        ),
        (["run", "fig2", "--set", "duration=-1", "--out", "OUT"], "duration"),
        (["run", "fig2", "--set", "objectmass", "--out", "OUT"], "key=value"),
        (["run", "fig2", "--until", "-1", "--out", "OUT"], "--until"),
        (["run", "fig2", "--until", "0.0005", "--out", "OUT"], "one control period"),
        (["run", "ur5_box", "--set", "object.Ixx=-0.04", "--out", "OUT"], "object.Ixx"),
        (["run", "ur5_box", "--set", "system.follower_base=[nan,0,0]", "--out", "OUT"], "finite"),
        (["run", "ur5_box", "--set", "reference.x=[[0.03,nan]]", "--out", "OUT"], "reference.x"),
        (["run", "ur5_box", "--set", "estimate.initial=[nan]", "--out", "OUT"], "estimate.initial"),
        (["play", "OUT"], "no complete run"),
        (["bounds", "fig2", "--range", "object.mass=3"], "LOW:HIGH"),
        # Spatial arms: anisotropic rotational stiffness, a grasp out of reach, a held
        # joint that does not exist, a path that leaves the workspace half-way.
        (
            ["run", "ur5_box", "--set", "sensor.stiffness=[1e3,1e3,1e3,10,20,10]", "--out", "OUT"],
            "one rotational stiffness",
        ),
        (
            ["run", "ur5_box", "--set", "system.leader_base=[-1.5,0,0]", "--out", "OUT"],
            "leader start pose: no joint configuration within the limits",
        ),
        (
            ["run", "panda_box", "--set", 'system.leader_held_joints=["nope"]', "--out", "OUT"],
            "panda_joint3",
        ),
        (
            ["run", "ur5_box", "--set", "reference.end=[0.55,0.2,1.4,0,0,0]", "--out", "OUT"],
            "(path check)",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, needle, tmp_path, capsys):
    argv = [str(tmp_path) if a == "OUT" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("coopctrl: error:") and "\n" not in err
    assert needle in err
    assert "Traceback" not in err


def test_run_writes_the_folder(tmp_path, capsys):
    status = main(["run", "fig2", "--set", "duration=0.2", "--out", str(tmp_path), "--quiet"])
    assert status == 0
    folder = tmp_path / "fig2" / "adaptive-robust"
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["diverged"] is False
    for name in ("trajectory.npz", "run.json", "forces_errors.png", "estimates.png"):
        assert (folder / name).is_file()
    out = capsys.readouterr().out
    assert "RMS position error" in out and "(compiled loop)" in out


def test_progress_to_a_log_is_plain_lines(tmp_path, capsys):
    # Not a terminal (a log file, CI): whole lines, no carriage return rewriting one.
    argv = ["run", "fig2", "--set", "duration=1.2", "--no-figures", "--out", str(tmp_path)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "fig2/adaptive-robust: t =" in err
    assert "\r" not in err and err.endswith("\n")


def test_diverged_run_exits_3_and_says_so(tmp_path, capsys):
    argv = [
        "run",
        "fig2",
        "--controller",
        "inverse-dynamics",
        "--set",
        "duration=2.0",
        "--set",
        "gains.K_pb=1e7",
        "--set",
        "gains.K_db=1.0",
        "--out",
        str(tmp_path),
        "--quiet",
    ]
    assert main(argv) == 3
    assert "diverged" in capsys.readouterr().err
    metrics = json.loads((tmp_path / "fig2" / "inverse-dynamics" / "metrics.json").read_text())
    assert metrics["diverged"] is True


def test_spatial_run_prints_the_path_check(tmp_path, capsys):
    argv = ["run", "ur5_box", "--until", "0.05", "--out", str(tmp_path), "--quiet"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "path check: leader min manipulability" in out and "follower" in out
    metrics = json.loads((tmp_path / "ur5_box" / "adaptive-robust" / "metrics.json").read_text())
    assert set(metrics["path_check"]["min_manipulability"]) == {"leader", "follower"}
    assert set(metrics["rms_force_error"]) == {"F_x", "F_y", "F_z", "T_x", "T_y", "T_z"}


def test_bounds_of_a_redundant_spatial_pair(capsys):
    assert main(["bounds", "panda_box", "--range", "object.mass=2:3", "--samples", "3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "over the box object.mass in [2, 3] (3 samples of the path)"
    assert [line.split(":")[0] for line in lines[1:]] == ["leader", "follower"]


def test_bounds_take_the_scenario_box_and_its_samples_by_default(capsys):
    box = [
        "--set",
        "parameter_box.parameters=['object.mass']",
        "--set",
        "parameter_box.low=[18.0]",
        "--set",
        "parameter_box.high=[22.0]",
        "--set",
        "parameter_box.samples=3",
    ]
    assert main(["bounds", "fig2", *box]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "over the box object.mass in [18, 22] (3 samples of the path)"
    assert main(["bounds", "fig2", *box, "--samples", "2"]) == 0  # the option wins
    assert capsys.readouterr().out.splitlines()[0].endswith("(2 samples of the path)")


def test_bounds_of_a_reversed_box_are_refused_before_anything_is_printed(capsys):
    assert main(["bounds", "fig2", "--range", "object.mass=22:18"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "low <= high" in err and "22.0, 18.0" in err


def test_bounds_without_a_box_say_they_are_of_one_point(capsys):
    assert main(["bounds", "fig2", "--samples", "3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("at the scenario's true parameters only")
    assert [line.split(":")[0] for line in lines[1:]] == ["leader", "follower"]


def test_a_typo_in_a_scenario_file_is_refused(tmp_path, capsys):
    text = (Path(SCENARIO_DIR) / "fig2.toml").read_text().replace("K_pf =", "K_ppf =")
    (tmp_path / "typo.toml").write_text(text)
    assert main(["run", str(tmp_path / "typo.toml"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown scenario key 'gains.K_ppf'" in err and "K_pf" in err and "\n" not in err


def test_set_may_add_a_documented_key_the_file_leaves_out(tmp_path, capsys):
    argv = ["run", "ur5_box", "--set", "path_check.min_manipulability=0.05", "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "manipulability" in err and "below the minimum 0.05" in err


def test_relative_urdf_paths_resolve_against_the_scenario_file(tmp_path):
    from coopctrl.robots import shipped_urdf
    from coopctrl.scenario import load_scenario

    (tmp_path / "arms").mkdir()
    (tmp_path / "arms" / "my_arm.urdf").write_text(shipped_urdf("planar_3dof").read_text())
    text = (Path(SCENARIO_DIR) / "fig2.toml").read_text()
    text = text.replace('follower = "planar_3dof"', 'follower = "arms/my_arm.urdf"')
    (tmp_path / "mine.toml").write_text(text)
    scenario = load_scenario(tmp_path / "mine.toml")
    assert scenario.system.follower == str((tmp_path / "arms" / "my_arm.urdf").resolve())


def test_sweep_plot_without_the_sweep_extra_is_one_line(tmp_path, monkeypatch, capsys):
    # The table needs pandas (coopctrl's sweep extra): say so, as `coopctrl sweep` does.
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "pandas" else real(name, *a)
    )
    from coopctrl.cli import main

    assert main(["sweep-plot", str(tmp_path)]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pandas" in err[0] and "sweep" in err[0]


def test_version_is_printed(capsys):
    from coopctrl import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"coopctrl {__version__}"
