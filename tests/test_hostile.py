"""Hostile input, case by case: each input that once crashed, hung or wrote nonsense (issue
11) gets its expected outcome. Refused: exit 2 with one ``coopctrl: error:`` line naming
the value. Diverged: exit 3. Accepted: exit 0 and a complete run folder. Nothing is ever
written outside ``--out``.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from coopctrl.cli import main
from coopctrl.errors import (
    CoopCtrlError,
    GainError,
    InertiaError,
    PlacementError,
    PlantError,
)
from coopctrl.experiment import execute
from coopctrl.model import build_system
from coopctrl.robots import shipped_urdf
from coopctrl.runio import MANIFEST, RUN_INFO, TRAJECTORY, load_run, write_manifest
from coopctrl.scenario import SCENARIO_DIR, load_scenario
from coopctrl.simulate import simulate

SHORT = ["--until", "0.05", "--quiet", "--no-figures"]  # an accepted case's quick run
#: fig2 held still at its start for 50 ms: a quick run that does not diverge.
STILL = [
    "duration=0.05",
    "reference.end=[1.38, 0.0, 0.0]",
    "reference.x=[]",
    "reference.y=[]",
    "reference.phi=[]",
]
#: The paper's arm with one link changed: (link, replacement of its <inertial> element).
BROKEN_LINKS = {
    "zero-mass": ("link2", '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0"'
                  ' iyy="0" iyz="0" izz="0"/></inertial>'),
    "no-inertial": ("link2", ""),
    "negative-mass": ("link3", '<inertial><origin xyz="0.25 0 0"/><mass value="-1.0"/>'
                      '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>'
                      "</inertial>"),
}  # fmt: skip


def broken_arm(folder: Path, case: str) -> Path:
    """The planar arm's URDF with one link's <inertial> replaced (BROKEN_LINKS)."""
    link, inertial = BROKEN_LINKS[case]
    text = shipped_urdf("planar_3dof").read_text()
    start = text.index(f'<link name="{link}">')
    body_start, body_end = text.index("<inertial>", start), text.index("</inertial>", start)
    text = text[:body_start] + inertial + text[body_end + len("</inertial>") :]
    path = folder / f"{case}.urdf"
    path.write_text(text)
    return path


def scenario_file(folder: Path, name: str, replace: tuple[str, str] = ("", ""), raw=None) -> Path:
    """fig2.toml with one text replaced, or ``raw`` bytes, written as ``name``."""
    path = folder / name
    if raw is not None:
        path.write_bytes(raw)
    else:
        path.write_text((SCENARIO_DIR / "fig2.toml").read_text().replace(*replace))
    return path


def _inputs(tmp: Path) -> dict[str, str]:
    """Files the cases refer to by {name}."""
    inputs = tmp / "inputs"
    inputs.mkdir()
    files = {case: str(broken_arm(inputs, case)) for case in BROKEN_LINKS}
    files["latin1"] = str(
        scenario_file(inputs, "latin1.toml", raw='name = "caf\xe9"\n'.encode("latin-1"))
    )
    files["pulse_inf"] = str(
        scenario_file(inputs, "inf.toml", ("start = 2.0\nend = 2.5", "start = -inf\nend = inf"))
    )
    files["a_file"] = str(inputs / "plain-file")
    Path(files["a_file"]).write_text("not a folder")
    return files


ERROR, DIVERGED, ACCEPTED = "error", "diverged", "accepted"
#: (id, argv with {name} for _inputs files and OUT for --out, outcome, text the output holds).
CASES = [
    # Output escapes --out: name is a label, not a path.
    ("name-dotdot", ["run", "fig2", "--set", "name='../../escaped'", *SHORT], ERROR, "'name'"),
    ("name-absolute", ["run", "fig2", "--set", "name='/tmp/escaped'", *SHORT], ERROR, "'name'"),
    ("name-hidden", ["run", "fig2", "--set", "name='.x'", *SHORT], ERROR, "leading '.'"),
    # Unbounded sizes: refused with the estimate, before anything is allocated.
    ("spacing-1e-9", ["run", "fig2", "--set", "path_check.spacing=1e-9"], ERROR, "path check"),
    ("substeps-1e9", ["run", "fig2", "--set", "plant_substeps=1000000000"], ERROR, "RK4 steps"),
    ("bounds-1e8", ["bounds", "fig2", "--range", "object.mass=18:22", "--samples", "100000000"],
     ERROR, "the bounds"),
    ("until-inf", ["run", "fig2", "--until", "inf"], ERROR, "--until"),
    ("until-nan", ["run", "fig2", "--until", "nan"], ERROR, "--until"),
    ("period-1e-12", ["run", "fig2", "--set", "control_period=1e-12"], ERROR, "memory"),
    ("duration-1e9", ["run", "fig2", "--set", "duration=1e9"], ERROR, "periods"),
    ("memory-limit", ["run", "fig2", "--max-memory", "1M"], ERROR, "1 MiB"),
    ("until-1e12", ["run", "fig2", "--until", "1e12", "--quiet", "--no-figures"], ACCEPTED,
     "--until) 1e+12 s is beyond"),
    # Finite but huge values: their products overflow, so they are refused up front.
    ("K_db-1e308", ["run", "fig2", "--set", "gains.K_db=1e308"], ERROR, "gains.K_db"),
    ("K_pb-denormal", ["run", "fig2", "--set", "gains.K_pb=5e-324"], ERROR, "gains.K_pb"),
    ("rates-1e300", ["run", "fig2", "--set", "estimate.rates=[1e300,1e300]"], ERROR, "rates[0]"),
    ("initial-1e300", ["run", "fig2", "--set", "estimate.initial=[1e300,2]"], ERROR, "initial[0]"),
    ("stiffness-1e300", ["run", "fig2", "--set", "sensor.stiffness=[1e300,1e300,1e300]"],
     ERROR, "sensor.stiffness[0]"),
    ("b3-1e300", ["run", "fig2", "--set", "robust.leader.b3=1e300"], ERROR, "robust.leader.b3"),
    ("mass-1e300", ["run", "fig2", "--set", "object.mass=1e300"], ERROR, "object.mass"),
    ("int-1e400", ["run", "fig2", "--set", f"object.mass={10**400}"], ERROR, "object.mass"),
    # NaN and inf never reach a run.
    ("pulse-inf-file", ["run", "{pulse_inf}", *SHORT], ERROR, "disturbance[0].start"),
    ("pulse-nan-torque", ["run", "fig2", "--set", "disturbance[0].torque=[nan,10,2]"], ERROR,
     "disturbance[0].torque[0]"),
    ("gravity-nan", ["run", "fig2", "--set", "system.gravity=[0,nan,0]"], ERROR, "gravity[1]"),
    ("gravity-2d", ["run", "fig2", "--set", "system.gravity=[0,-9.81]"], ERROR, "system.gravity"),
    # What used to end in tracebacks.
    ("not-utf8", ["run", "{latin1}", *SHORT], ERROR, "not UTF-8"),
    ("urdf-zero-mass", ["run", "fig2", "--set", "system.follower='{zero-mass}'", *SHORT], ERROR,
     "link 'link2'"),
    ("urdf-no-inertial", ["run", "fig2", "--set", "system.leader='{no-inertial}'", *SHORT],
     ERROR, "link 'link2'"),
    ("out-under-a-file", ["run", "fig2", "--out", "{a_file}/sub", *SHORT], ERROR, "is a file"),
    ("out-read-only", ["run", "fig2", "--out", "/proc/coopctrl-out", *SHORT], ERROR,
     "/proc/coopctrl-out"),
    ("until-abc", ["run", "fig2", "--until", "abc"], ERROR, "invalid float value"),
    # Nonsense that used to be accepted.
    ("urdf-negative-mass", ["run", "fig2", "--set", "system.follower='{negative-mass}'",
                            *SHORT], ERROR, "mass -1.0"),
    ("substeps-1.5", ["run", "fig2", "--set", "plant_substeps=1.5"], ERROR, "whole number"),
    ("step-negative", ["run", "fig3", "--set", "object.step.t=-1"], ERROR, "object.step.t"),
    ("step-after-end", ["run", "fig3", "--set", "object.step.t=20", *SHORT], ACCEPTED,
     "object.step at 20 s never acts"),
    ("box-Ixx-100", ["run", "ur5_box", "--set", "object.Ixx=100", *SHORT], ERROR,
     "non-physical"),
    ("reference-z-planar", ["run", "fig2", "--set", "reference.z=[[0.1,0.2]]"], ERROR,
     "reference.z"),
    ("one-parameter-name", ["run", "fig2", "--set", "estimate.parameters=object.mass",
                            "--set", "estimate.initial=[14.0]", "--set", "estimate.rates=[145.0]",
                            *SHORT], ACCEPTED, "object.mass"),
    ("initial-known", ["run", "fig2", "--set", "estimate.initial=known", *SHORT], ACCEPTED,
     "object.mass 20"),
    ("initial-known-quoted", ["run", "fig2", "--set", 'estimate.initial="known"', *SHORT],
     ACCEPTED, "object.Izz"),
    ("table-as-value", ["run", "fig2", "--set", "gains=3"], ERROR, "is a table"),
    ("list-index", ["run", "fig2", "--set", "disturbance[7].start=1"], ERROR, "4 entries"),
    # Divergence: stopped, reported, exit 3.
    ("diverges", ["run", "fig2", "--controller", "inverse-dynamics", "--set", "duration=2.0",
                  "--set", "gains.K_pb=1e7", "--set", "gains.K_db=1.0", "--quiet"], DIVERGED,
     "diverged"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("argv", "outcome", "text"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_hostile_command_line(argv, outcome, text, tmp_path, capsys):
    files = _inputs(tmp_path)
    out = tmp_path / "a" / "b"
    argv = [arg.format(**files) for arg in argv]
    if "--out" not in argv and argv[0] in ("run", "reproduce"):
        argv += ["--out", str(out)]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        status = main(argv)
    captured = capsys.readouterr()
    said = captured.out + captured.err + "".join(str(w.message) for w in caught)
    errors = [
        line for line in captured.err.splitlines() if not line.startswith("coopctrl: warning:")
    ]
    assert "Traceback" not in captured.err
    if outcome == ERROR:
        assert status == 2, captured.err
        assert len(errors) == 1 and errors[0].startswith("coopctrl: error:"), captured.err
        assert text in errors[0]
        assert not (out.exists() and any(out.rglob(MANIFEST)))  # refused before writing a run
    else:
        assert status == (3 if outcome == DIVERGED else 0), captured.err
        assert text in said
        record = load_run(out, allow_diverged=True)
        assert record.diverged == (outcome == DIVERGED)
        for signal in record.signals.values():
            assert np.all(np.isfinite(signal))
    outside = [
        path
        for path in tmp_path.rglob("*")
        if not (path.is_relative_to(out) or path.is_relative_to(tmp_path / "inputs"))
        and path not in (tmp_path / "a",)
    ]
    assert not outside, f"written outside --out: {outside}"


def test_a_re_run_replaces_the_folder_whole(tmp_path, capsys):
    """A diverged re-run leaves no PNG of the previous run beside its metrics: its own
    figures replace them."""
    assert main(["run", "fig2", "--until", "0.05", "--quiet", "--out", str(tmp_path)]) == 0
    folder = tmp_path / "fig2" / "adaptive-robust"
    before = {path.name: path.read_bytes() for path in folder.glob("*.png")}
    assert "forces_errors.png" in before
    diverging = ["--set", "gains.K_pb=1e7", "--set", "gains.K_db=1.0"]
    assert (
        main(["run", "fig2", *diverging, "--until", "0.5", "--quiet", "--out", str(tmp_path)]) == 3
    )
    after = {path.name: path.read_bytes() for path in folder.glob("*.png")}
    assert set(after) == set(before)
    assert all(after[name] != before[name] for name in before)
    assert json.loads((folder / "metrics.json").read_text())["diverged"] is True
    assert load_run(folder, allow_diverged=True).diverged
    assert not [p for p in folder.parent.iterdir() if p.name.startswith(".")]  # no leftovers


def _broken_runs(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Run folders broken in one way each, and what the one-line error says. A "sealed"
    folder got a manifest of its broken files: the readers' own checks must catch it."""
    good = tmp_path / "good"
    execute(load_scenario("fig2", STILL), "adaptive-robust", good, figures=False)
    data = (good / TRAJECTORY).read_bytes()
    with np.load(good / TRAJECTORY) as stored:
        signals = {key: stored[key] for key in stored.files}

    def variant(name: str, change, *, seal: bool) -> Path:
        target = tmp_path / name
        shutil.copytree(good, target)
        change(target)
        if seal:
            write_manifest(target)
        return target

    def truncate(folder: Path) -> None:
        (folder / TRAJECTORY).write_bytes(data[: len(data) // 2])

    def as_list(folder: Path) -> None:
        (folder / RUN_INFO).write_text("[]")

    def without_scenario(folder: Path) -> None:
        info = json.loads((folder / RUN_INFO).read_text())
        del info["scenario"]
        (folder / RUN_INFO).write_text(json.dumps(info))

    def bad_windows(folder: Path) -> None:
        info = json.loads((folder / RUN_INFO).read_text())
        info["disturbance_windows"] = [[2.0, "later", "leader"]]
        (folder / RUN_INFO).write_text(json.dumps(info))

    def arrays(change):
        def write(folder: Path) -> None:
            changed = {key: value.copy() for key, value in signals.items()}
            change(changed)
            np.savez_compressed(folder / TRAJECTORY, **changed)

        return write

    def nan_q(s):
        s["q_leader"][3, 1] = np.nan

    def narrow_q(s):
        s["q_follower"] = s["q_follower"][:, :2]

    (tmp_path / "empty").mkdir()
    return {
        "truncated-npz": (variant("t", truncate, seal=False), "no complete run: trajectory.npz"),
        "truncated-npz-sealed": (variant("ts", truncate, seal=True), "npz' is unreadable"),
        "run-json-list": (variant("l", as_list, seal=False), "no complete run: run.json"),
        "run-json-list-sealed": (variant("ls", as_list, seal=True), "holds a JSON list"),
        "no-scenario": (variant("s", without_scenario, seal=True), "'scenario' must be"),
        "bad-windows": (variant("b", bad_windows, seal=True), "'disturbance_windows' must be"),
        "nan-in-q": (variant("n", arrays(nan_q), seal=True), "non-finite"),
        "q-width": (variant("w", arrays(narrow_q), seal=True), "shape"),
        "no-manifest": (variant("m", lambda f: (f / MANIFEST).unlink(), seal=False), "no complete"),
        "empty": (tmp_path / "empty", "no complete run"),
    }


def test_play_on_broken_run_folders_says_so_in_one_line(tmp_path, capsys):
    for case, (folder, needle) in _broken_runs(tmp_path).items():
        status = main(["play", str(folder), "--html", str(tmp_path / f"{case}.html")])
        err = capsys.readouterr().err.strip()
        assert status == 2, (case, err)
        assert err.startswith("coopctrl: error:") and "\n" not in err, (case, err)
        assert needle in err, (case, err)
        assert not (tmp_path / f"{case}.html").exists()


@pytest.fixture(scope="module")
def good_run(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("played") / "run"
    execute(load_scenario("fig2", STILL), "inverse-dynamics", folder, figures=False)
    return folder


@pytest.mark.parametrize(
    ("target", "needle"),
    [
        ("/proc/coopctrl.html", "cannot write"),
        ("FOLDER", "is a folder"),
        ("FILE/x.html", "is a file"),
    ],
    ids=["unwritable", "a-folder", "under-a-file"],
)
def test_play_html_to_a_bad_path_is_one_line(good_run, tmp_path, capsys, target, needle):
    (tmp_path / "FILE").write_text("a file")
    (tmp_path / "FOLDER").mkdir()
    target = target.replace("FOLDER", str(tmp_path / "FOLDER")).replace(
        "FILE", str(tmp_path / "FILE")
    )
    assert main(["play", str(good_run), "--html", target]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("coopctrl: error:") and "\n" not in err and needle in err, err


@pytest.fixture(scope="module")
def short_run():
    from coopctrl.build import build_run

    return build_run(load_scenario("fig2", STILL), "inverse-dynamics")


@pytest.mark.parametrize("duration", [math.inf, None, "1", 1e-4, -1.0, math.nan], ids=str)
def test_simulate_refuses_a_duration_that_is_not_one_period_or_more(short_run, duration):
    with pytest.raises(GainError, match="duration must be") as error:
        simulate(short_run.plant, short_run.controller, duration)
    assert error.value.key == "duration"


def test_simulate_refuses_a_plant_whose_measurement_is_not_one(short_run):
    class Foreign:
        time = 0.0

        def measure(self): ...

        def step(self, tau_leader, tau_follower, duration): ...

    with pytest.raises(PlantError, match=r"measure\(\) gave NoneType, without t, q_leader"):
        simulate(Foreign(), short_run.controller, 0.01)
    with pytest.raises(PlantError, match=r"measure\(\) gave NoneType"):
        execute(load_scenario("fig2", STILL), "inverse-dynamics", plant=Foreign())


@pytest.mark.parametrize(
    ("options", "error", "needle"),
    [
        ({"leader_base": "abc"}, PlacementError, "leader_base"),
        ({"gravity": [0, -9.81]}, PlacementError, "gravity"),
        ({"gravity": [0, np.inf, 0]}, PlacementError, "gravity"),
        ({"follower_base": [np.nan, 0, 0]}, PlacementError, "finite"),
        ({"leader_base": np.diag([1.0, 1.0, -1.0, 1.0])}, PlacementError, "right-handed"),
        ({"leader_base": np.diag([2.0, 1.0, 1.0, 1.0])}, PlacementError, "rigid"),
    ],
    ids=["base-text", "gravity-2d", "gravity-inf", "base-nan", "base-reflection", "base-scaled"],
)
def test_build_system_refuses_bad_placements(options, error, needle):
    with pytest.raises(error, match=needle):
        build_system(**options)


@pytest.mark.parametrize("case", sorted(BROKEN_LINKS))
def test_build_system_refuses_a_moving_body_without_physical_inertia(tmp_path, case):
    with pytest.raises(InertiaError) as error:
        build_system(follower=broken_arm(tmp_path, case))
    assert error.value.link == BROKEN_LINKS[case][0]
    assert error.value.link in str(error.value)


def test_a_non_physical_inertia_in_a_urdf_is_refused(tmp_path):
    text = shipped_urdf("object").read_text()
    text = re.sub(r'ixx="[^"]*"', 'ixx="100"', text, count=1)
    (tmp_path / "object.urdf").write_text(text)
    with pytest.raises(InertiaError, match="non-physical") as error:
        build_system(object_=tmp_path / "object.urdf")
    assert error.value.link == "object"


def test_errors_carry_the_key_and_the_value():
    with pytest.raises(CoopCtrlError) as error:
        load_scenario("fig2", ["gains.K_db=-1"])
    assert (error.value.key, error.value.value) == ("gains.K_db", -1)
    with pytest.raises(CoopCtrlError) as error:
        load_scenario("fig2", ["gains.K_ppf=1"])
    assert error.value.key == "gains.K_ppf" and "K_pf" in error.value.known


def test_an_overflow_mid_run_stops_it_as_diverged_naming_period_and_signal(tmp_path):
    """A plant whose sensor reads 1e200 from 20 ms on: the run stops there, nothing
    beyond 1e100 is written, and the message names the period and the signal."""
    from coopctrl.build import build_run

    scenario = load_scenario("fig2", STILL)
    plant = build_run(scenario, "inverse-dynamics").plant

    class Overflowing(type(plant)):
        def measure(self):
            m = super().measure()
            if self.time >= 0.02 - 1e-9:
                return type(m)(**{**vars(m), "wrench": np.full(3, 1e200)})
            return m

    overflowing = Overflowing(
        plant.system, plant.stiffness, plant.q_leader, plant.q_follower, plant.v_leader
    )
    result = execute(scenario, "inverse-dynamics", tmp_path / "run", plant=overflowing)
    assert result.diverged
    assert re.search(r"t = 0\.0200 s \(period 20\): signal 'wrench' overflowed", result.message)
    record = load_run(tmp_path / "run", allow_diverged=True)
    assert len(record.signals["t"]) == 20
    for signal in record.signals.values():
        assert np.all(np.abs(signal) <= 1e100)
    assert record.metrics["diverged"] is True and "period 20" in record.metrics["message"]
