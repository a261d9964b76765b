"""The benchmark scripts keep working, and README's controller table keeps matching them.

Each benchmark runs in --quick mode (0.3 s of simulated time per run) so it cannot rot.
The committed ``benchmarks/results/controllers.json`` is a full run; README's table must
be exactly what ``controllers.py`` formats from it, and the file must still describe the
current code: same scenario files (SHA-256) and the same state after the first 0.5 s of
each case (its fingerprint), which the quick run recomputes.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
RERUN = (
    "rerun `.venv/bin/python benchmarks/controllers.py"
    " --save benchmarks/results/controllers.json --update-readme`"
)
#: The fingerprint may move by round-off when the loop is reorganised, not by more.
FINGERPRINT_RTOL = 1e-6
FINGERPRINT_ATOL = 1e-9


def _module(name: str):
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    return importlib.import_module(name)


@pytest.fixture(scope="module")
def controllers():
    return _module("controllers")


@pytest.fixture(scope="module")
def quick_controllers(controllers, tmp_path_factory) -> dict:
    """controllers.py --quick, called in-process with one worker."""
    path = tmp_path_factory.mktemp("controllers") / "quick.json"
    assert controllers.main(["--quick", "--jobs", "1", "--save", str(path)]) == 0
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def committed(controllers) -> dict:
    assert controllers.RESULTS.is_file(), f"{controllers.RESULTS} is missing; {RERUN}"
    return json.loads(controllers.RESULTS.read_text())


@pytest.mark.slow
def test_estimation_quick_runs_as_a_script(tmp_path):
    save, out = tmp_path / "estimation.json", tmp_path / "figures"
    command = [sys.executable, str(BENCHMARKS / "estimation.py"), "--quick", "--jobs", "2"]
    done = subprocess.run(
        [*command, "--save", str(save), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "gain sweep" in done.stdout and "summary over" in done.stdout
    data = json.loads(save.read_text())
    assert data["benchmark"] == "estimation" and data["quick"] is True
    expected = {"machine", "scenario_sha256", "settings", "runs", "summary", "sweeps", "timing"}
    assert expected <= set(data)
    kinds = {(r["case"], r["kind"]) for r in data["runs"]}
    assert kinds == {(case, kind) for case in ("fig2", "fig3") for kind in ("grid", "gains")}
    for record in data["runs"]:
        if record["diverged"]:
            assert "parameters" not in record and "max_position_error_m" not in record
            continue
        for values in record["parameters"].values():
            assert {"actual", "final", "relative_error", "time_within_5_percent_s"} <= set(values)
            assert ("overshoot" in values) == (record["kind"] == "gains")
    assert set(data["summary"]) == {"fig2", "fig3"}
    for sweep in data["sweeps"].values():
        assert {"object.mass", "object.Izz"} == set(sweep["paper_gains"])
    names = {path.name for path in out.iterdir()}
    assert names == {"estimated_vs_actual.png", "estimate_trajectories.png", "gain_tradeoff.png"}
    # --load reprints the same tables from the file alone; --compare against itself is quiet.
    again = subprocess.run(
        [*command[:2], "--load", str(save), "--compare", str(save)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert again.returncode == 0, again.stderr
    assert again.stdout.split("\n\nchange against")[0] == done.stdout.rstrip("\n")
    assert again.stdout.rstrip().endswith("no change")


def test_controllers_quick_output_has_every_case_and_controller(quick_controllers, controllers):
    data = quick_controllers
    assert data["benchmark"] == "controllers" and data["quick"] is True
    pairs = [(r["case"], r["controller"]) for r in data["runs"]]
    assert pairs == [(c, k) for c in ("fig2", "fig3") for k in controllers.CONTROLLERS]
    for record in data["runs"]:
        if not record["diverged"]:
            assert set(controllers.KEPT_METRICS) <= set(record)
            assert set(record["parameters"]) == {"object.mass", "object.Izz"}
    table = controllers.format_table(data).splitlines()
    assert len(table) == 2 + len(data["runs"])
    assert all(line.startswith("| ") and line.endswith(" |") for line in table)


def test_markdown_prints_exactly_the_readme_region(controllers, committed, capsys):
    assert controllers.main(["--load", str(controllers.RESULTS), "--markdown"]) == 0
    assert capsys.readouterr().out == controllers.readme_region(committed) + "\n"


def test_readme_table_is_the_committed_results(controllers, committed):
    assert not committed["quick"], f"{controllers.RESULTS} holds a --quick run; {RERUN}"
    assert controllers.readme_current() == controllers.readme_region(committed), (
        f"README's controller table differs from {controllers.RESULTS}; {RERUN}"
    )


def test_committed_results_match_the_shipped_scenarios(quick_controllers, committed):
    changed = [
        case
        for case, digest in quick_controllers["scenario_sha256"].items()
        if committed["scenario_sha256"].get(case) != digest
    ]
    assert not changed, f"scenario(s) {changed} changed since the results were made; {RERUN}"


def test_committed_results_match_the_current_code(quick_controllers, committed, controllers):
    """The first 0.5 s of each full case, recomputed now, equals the committed fingerprint."""
    for case, now in quick_controllers["fingerprint"].items():
        then = committed["fingerprint"][case]
        assert now["t"] == then["t"]
        for key in controllers.FINGERPRINT_SIGNALS:
            np.testing.assert_allclose(
                now[key],
                then[key],
                rtol=FINGERPRINT_RTOL,
                atol=FINGERPRINT_ATOL,
                err_msg=f"{case} {key} after {then['t']} s moved: the code changed; {RERUN}",
            )


def test_committed_estimation_results_match_the_shipped_scenarios(quick_controllers):
    path = BENCHMARKS / "results" / "estimation.json"
    data = json.loads(path.read_text())
    rerun = (
        "rerun `.venv/bin/python benchmarks/estimation.py --save"
        " benchmarks/results/estimation.json --out benchmarks/results` (about 70 s)"
    )
    assert not data["quick"], f"{path} holds a --quick run; {rerun}"
    assert data["scenario_sha256"] == quick_controllers["scenario_sha256"], (
        f"the shipped scenarios changed since {path} was made; {rerun}"
    )


def test_committed_results_cover_every_case_and_controller(committed, controllers):
    pairs = [(r["case"], r["controller"]) for r in committed["runs"]]
    assert pairs == [(c, k) for c in ("fig2", "fig3") for k in controllers.CONTROLLERS]


# The spatial arms (benchmarks/spatial.py): README's table is the committed full run, the
# run still matches the shipped scenarios, and it met issue 6's acceptance.
SPATIAL_RERUN = (
    "rerun `.venv/bin/python benchmarks/spatial.py --save benchmarks/results/spatial.json"
    " --update-readme` (about 1 min)"
)


@pytest.fixture(scope="module")
def spatial():
    return _module("spatial")


@pytest.fixture(scope="module")
def spatial_committed(spatial) -> dict:
    assert spatial.RESULTS.is_file(), f"{spatial.RESULTS} is missing; {SPATIAL_RERUN}"
    return json.loads(spatial.RESULTS.read_text())


@pytest.mark.slow
def test_spatial_quick_runs_every_case_and_controller(spatial, tmp_path, capsys):
    path = tmp_path / "spatial.json"
    assert spatial.main(["--quick", "--jobs", "1", "--save", str(path)]) == 0
    data = json.loads(path.read_text())
    pairs = [(r["case"], r["controller"]) for r in data["runs"]]
    assert pairs == [(c, k) for c in spatial.CASES for k in spatial.CONTROLLERS]
    assert all(not record["diverged"] for record in data["runs"])
    assert set(data["acceptance"]) == set(spatial.CASES)
    table = capsys.readouterr().out
    rows = len(spatial.CONTROLLERS)
    assert table.count("| ur5_box |") == rows and table.count("| panda_box |") == rows


def test_spatial_readme_table_is_the_committed_results(spatial, spatial_committed):
    assert not spatial_committed["quick"], f"{spatial.RESULTS} is a --quick run; {SPATIAL_RERUN}"
    assert spatial.readme_current() == spatial.readme_region(spatial_committed), SPATIAL_RERUN
    digests = _module("_common").scenario_sha256(spatial.CASES)
    assert spatial_committed["scenario_sha256"] == digests, (
        f"the spatial scenarios changed since {spatial.RESULTS} was made; {SPATIAL_RERUN}"
    )


def test_spatial_acceptance_recomputed_from_the_committed_runs(spatial, spatial_committed):
    """Issue 6: adaptive-robust beats inverse-dynamics >= 3x, mass within 5 %, both cases."""
    again = spatial.acceptance(spatial_committed["runs"])
    assert again == spatial_committed["acceptance"]
    for case, entry in again.items():
        assert entry["passed"], f"{case}: {entry}"


# Any arm (benchmarks/arms.py): README's table is the committed run's, and every case of
# issue 15's acceptance passed in it.


def test_arms_readme_table_is_the_committed_run(capsys):
    arms = _module("arms")
    results = BENCHMARKS / "results" / "arms.json"
    assert arms.main(["--load", str(results), "--markdown"]) == 0
    table = capsys.readouterr().out.strip()
    readme = (ROOT / "README.md").read_text()
    region = readme.split("<!-- arms-results:start -->\n")[1].split("\n<!-- arms-results:end")[0]
    assert region == table, "rerun: benchmarks/arms.py --load ... --markdown into README"
    cases = json.loads(results.read_text())["cases"]
    assert set(cases) == set(arms.CASES)
    for label in arms.CASES:
        assert cases[label]["path_check"] == "passed", label
        assert cases[label]["mass_relative_error_final"] <= arms.MASS_TOLERANCE, label


def test_the_noise_limit_is_the_covariance_of_the_efficient_estimator():
    """benchmarks/noise_limit.py: along a logged fig2 run, weighted least squares on
    simulated readings y_k = W_k theta - J_k^T n_k (efficient for this linear model) has
    the covariance I^-1 of the bound; and the noise cases parse into Sigma."""
    limit = _module("noise_limit")
    from coopctrl.build import build_run
    from coopctrl.experiment import execute
    from coopctrl.scenario import load_scenario

    scenario = load_scenario("fig2", ["duration=0.5"])
    with pytest.warns(UserWarning):
        run = build_run(scenario, "extended")
        signals = execute(scenario, "extended", figures=False).signals
    labels = run.controller.system.task.wrench_labels
    variances = limit.noise_variances(limit.NOISE, labels)
    np.testing.assert_array_equal(variances, [0.03**2, 0.03**2, 0.003**2])
    rows, jacobians = limit.regression_rows(run, signals)
    bound = np.linalg.inv(limit.fisher_information(rows, jacobians, variances))
    rng = np.random.default_rng(7)
    draws = 400
    weights = [np.linalg.inv(J.T.dot(variances[:, None] * J)) for J in jacobians]
    estimates = np.zeros((draws, len(bound)))
    for d in range(draws):
        score = sum(
            W.T.dot(C.dot(-J.T.dot(rng.normal(0.0, np.sqrt(variances)))))
            for W, J, C in zip(rows, jacobians, weights, strict=True)
        )
        estimates[d] = bound.dot(score)  # the estimate's error from the truth
    empirical = np.cov(estimates.T)
    # 400 draws: a standard deviation within about 7 %, here 15 % allowed.
    np.testing.assert_allclose(np.sqrt(np.diag(empirical)), np.sqrt(np.diag(bound)), rtol=0.15)
