"""Sweeps (coopctrl.sweep): the spec is checked whole before any run, every run is a row
exactly once whatever the backend, runs are resumable and idempotent, seeds reproducible,
and a lost Dask worker costs no run.

Every run here is fig2 squeezed into SHORT seconds (``duration``), so that the file stays
well under a minute.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest
from ctrl_c import cli_command

pd = pytest.importorskip("pandas")
pytest.importorskip("distributed")

from coopctrl.cli import main  # noqa: E402
from coopctrl.errors import CoopCtrlError, SweepSpecError, UnknownKeyError  # noqa: E402
from coopctrl.runio import check_complete  # noqa: E402
from coopctrl.scenario import Scenario  # noqa: E402
from coopctrl.sweep import ROWS, RUNS, comparable, read_table, run_sweep, run_task  # noqa: E402
from coopctrl.sweepspec import SEED_KEY, load_spec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHORT = 0.2  # [s] each run's whole motion
DASK = Path(sys.executable).parent / "dask"
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _spec(**extra) -> dict:
    """A small sweep of fig2: two masses, two controllers, runs of SHORT seconds."""
    spec = {
        "name": "test",
        "scenario": "fig2",
        "controllers": ["adaptive-robust", "inverse-dynamics"],
        "set": {"duration": SHORT},
        "grid": {"object.mass": [15.0, 25.0]},
    }
    return spec | extra


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _ids(out: Path) -> list[str]:
    return sorted(p.name for p in (out / RUNS).iterdir() if not p.name.startswith("."))


def test_a_typo_in_the_spec_is_refused_before_any_run(tmp_path, capsys):
    spec = _write(
        tmp_path / "typo.toml",
        f'scenario = "fig2"\n[set]\nduration = {SHORT}\n[grid]\n"object.mas" = [1.0, 2.0]\n',
    )
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--jobs", "1"]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1
    assert error.startswith("coopctrl: error: ") and "unknown scenario key 'object.mas'" in error
    assert not out.exists(), "nothing may be made before the spec is checked"
    # A bad value in one run of many refuses the whole sweep too, naming the run.
    with pytest.raises(UnknownKeyError):
        load_spec(_spec(grid={"gains.K_xx": [1.0]})).plan()
    bad = _spec(grid={"object.mass": [20.0, -1.0]})
    with pytest.raises(Exception, match=r"run 'fig2_mass=-1'.*object.mass"):
        run_sweep(bad, tmp_path / "bad", jobs=1, progress=False)
    assert not (tmp_path / "bad").exists()


def test_a_sweep_without_its_extra_is_refused_before_any_run(tmp_path, capsys, monkeypatch):
    # An install without coopctrl[sweep]: one line naming the missing libraries and the
    # install command, exit 2, and no folder, instead of a traceback after the runs.
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "pandas" else real(name, *a)
    )
    spec = _write(tmp_path / "ok.toml", f'scenario = "fig2"\n[set]\nduration = {SHORT}\n')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--jobs", "1"]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and "pandas" in error and "[sweep]" in error
    assert not out.exists()


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"controllers": ["adaptive-robustt"]}, "controllers"),
        ({"repetitions": 0}, "repetitions"),
        ({"grid": {"object.mass": []}}, "grid.object.mass"),
        ({"random": {"draws": 3, "keys": {"object.mass": {"distribution": "uniform"}}}}, "low"),
        ({"random": {"draws": 3, "keys": {"system.task": {"distribution": "normal"}}}}, "system"),
        ({"sweeps": 3}, "sweeps"),
    ],
)
def test_spec_errors_name_the_entry_and_what_was_expected(change, key):
    with pytest.raises(SweepSpecError, match="must be") as error:
        load_spec(_spec(**change))
    assert key in error.value.key


def test_diverged_and_refused_runs_are_rows(tmp_path):
    spec = _spec(
        controllers=["adaptive-robust"],
        grid={"gains.K_df": [0.6, 1e4]},  # 1e4 diverges in a few periods
        case=[
            {"label": "fine"},
            {"label": "singular", "set": {"path_check.min_manipulability": 10.0}},
        ],
    )
    table = run_sweep(spec, tmp_path, jobs=1, progress=False)
    status = dict(zip(table["label"], table["status"], strict=True))
    assert status == {
        "fig2_fine_K_df=0.6": "ok",
        "fig2_fine_K_df=10000": "diverged",
        "fig2_singular_K_df=0.6": "refused",
        "fig2_singular_K_df=10000": "refused",
    }
    reasons = dict(zip(table["label"], table["reason"], strict=True))
    assert "diverged" in reasons["fig2_fine_K_df=10000"]
    assert reasons["fig2_singular_K_df=0.6"].startswith("SingularityError: ")
    assert reasons["fig2_fine_K_df=0.6"] == ""
    assert list(table["id"]) == sorted(table["id"])
    ok = table[table["status"] == "ok"].iloc[0]
    assert ok["rms_force_error.F_x"] > 0 and ok["parameters.object.mass.estimate_final"] > 0
    # Written whole as Parquet and CSV, the same rows.
    assert read_table(tmp_path)["id"].tolist() == table["id"].tolist()
    assert len(pd.read_csv(tmp_path / "sweep.csv")) == 4


def test_draws_and_seeds_are_reproducible():
    draws = {
        "draws": 5,
        "keys": {
            "object.mass": {"distribution": "uniform", "low": 4.0, "high": 40.0},
            "object.Izz": {"distribution": "log-uniform", "low": 0.6, "high": 6.0},
        },
    }
    spec = _spec(grid={}, random=draws, repetitions=2, seed=7, controllers=["adaptive"])
    first, again = load_spec(spec).plan(), load_spec(spec).plan()
    assert [(r.id, r.seed, r.overrides) for r in first] == [
        (r.id, r.seed, r.overrides) for r in again
    ]
    assert len({r.id for r in first}) == 10 and len({r.seed for r in first}) == 10
    for run in first:
        assert 4.0 <= run.scenario.object.mass <= 40.0 and 0.6 <= run.scenario.object.Izz <= 6.0
        if SEED_KEY in {name for name, _, _ in Scenario.all_keys()}:
            assert run.scenario.uncertainty.seed == run.seed
    other = load_spec(spec | {"seed": 8}).plan()
    assert {r.scenario.object.mass for r in other}.isdisjoint(
        {r.scenario.object.mass for r in first}
    )
    # A seed depends on the run's values, not its place: a new grid value moves no other.
    wider = load_spec(_spec(grid={"object.mass": [10.0, 15.0, 25.0]})).plan()
    assert {r.id for r in load_spec(_spec()).plan()} < {r.id for r in wider}


def test_a_run_done_twice_leaves_one_folder_and_one_row(tmp_path):
    spec = load_spec(_spec(controllers=["adaptive-robust"], grid={}))
    (run,) = spec.plan()
    (tmp_path / RUNS).mkdir()
    task = {
        "run": run,
        "folder": str(tmp_path / RUNS / run.id),
        "trajectory": True,
        "figures": False,
    }
    with ProcessPoolExecutor(2) as pool:  # a resubmitted task, running at the same time
        rows = list(pool.map(run_task, [task, task]))
    assert [row["status"] for row in rows] == ["ok", "ok"]
    assert sorted(p.name for p in (tmp_path / RUNS).iterdir()) == [run.id], "no leftovers"
    check_complete(tmp_path / RUNS / run.id)
    again = run_task(task)
    assert again["wall_s"] is None, "a complete run is not run again"
    table = run_sweep(spec, tmp_path, jobs=1, progress=False)
    assert table["id"].tolist() == [run.id]


def test_a_folder_completed_before_its_row_was_written_counts_as_done(tmp_path, capsys):
    # An interrupt can fall between a run folder's commit and its row's write (a user's
    # trial: 35 complete folders, 23 rows, "23 done before"): the rerun takes the folder.
    table = run_sweep(_spec(), tmp_path, jobs=1, trajectories=False, progress=False)
    lost = sorted((tmp_path / ROWS).glob("*.json"))[:2]
    for path in lost:
        path.unlink()
    again = run_sweep(_spec(), tmp_path, jobs=1, trajectories=False, progress=True)
    assert "4/4 runs (0 not ok, 4 done before)" in capsys.readouterr().err.splitlines()[-1]
    assert all(path.is_file() for path in lost)
    assert again["id"].tolist() == table["id"].tolist()


def test_a_duration_beyond_the_scenario_s_is_said_once_when_the_sweep_is_planned():
    spec = load_spec(_spec(duration=1.0))  # the runs' scenario lasts SHORT seconds
    with pytest.warns(UserWarning, match=rf"duration 1 s is beyond .* 4 run\(s\).*{SHORT:g} s"):
        plan = spec.plan()
    assert len(plan) == 4
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # within the scenario's: no warning
        load_spec(_spec(duration=SHORT / 2)).plan()


def test_a_scheduler_that_is_no_address_is_refused_before_anything_is_written(tmp_path):
    spec = _spec(controllers=["adaptive-robust"])
    with pytest.raises(CoopCtrlError, match="--scheduler must be an address"):
        run_sweep(spec, tmp_path / "out", scheduler="notanaddress", progress=False)
    assert not (tmp_path / "out").exists()


def test_resume_after_an_interrupted_sweep_runs_only_the_rest(tmp_path):
    spec = _write(
        tmp_path / "spec.toml",
        f'scenario = "fig2"\ncontrollers = ["adaptive-robust", "robust"]\n'
        f"[set]\nduration = {SHORT}\n"
        '[grid]\n"object.mass" = [12.0, 16.0, 20.0, 24.0]\n',
    )
    out = tmp_path / "out"
    command = cli_command("sweep", str(spec), "--out", str(out))
    sweep = subprocess.Popen([*command, "--jobs", "1"], env=ENV, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(list((out / ROWS).glob("*.json"))) < 2:
            time.sleep(0.05)
        sweep.send_signal(signal.SIGINT)
        assert sweep.wait(timeout=30) == 130
        assert b"the same command resumes the sweep" in sweep.stderr.read()
    finally:
        sweep.kill()
    done = {p.stem: p.stat().st_mtime_ns for p in (out / ROWS).glob("*.json")}
    assert 2 <= len(done) < 8, "interrupted mid-sweep"
    finished = subprocess.run(
        [*command, "--jobs", "2"], env=ENV, capture_output=True, text=True, timeout=120
    )
    assert finished.returncode == 0, finished.stderr
    table = read_table(out)
    assert len(table) == 8 and table["id"].is_unique and set(table["status"]) == {"ok"}
    assert _ids(out) == sorted(table["id"])
    for name, mtime in done.items():
        assert (out / ROWS / f"{name}.json").stat().st_mtime_ns == mtime, f"{name} was rerun"


def _start(command: list[str]) -> subprocess.Popen:
    return subprocess.Popen(command, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_a_worker_killed_mid_sweep_costs_no_run_and_tables_match(tmp_path):
    """A scheduler and two workers started by hand on 127.0.0.1; one is killed mid-sweep."""
    from distributed import Client

    spec = _spec(grid={"object.mass": [10.0, 14.0, 18.0, 22.0, 26.0, 30.0]})
    reference = comparable(run_sweep(spec, tmp_path / "serial", jobs=1, progress=False))
    pool = comparable(run_sweep(spec, tmp_path / "pool", jobs=2, progress=False))
    pd.testing.assert_frame_equal(pool, reference)
    file = tmp_path / "scheduler.json"
    processes = [
        _start(
            [
                str(DASK),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(file),
            ]
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        worker = [
            str(DASK),
            "worker",
            "--scheduler-file",
            str(file),
            "--host",
            "127.0.0.1",
            "--nthreads",
            "1",
            "--no-nanny",
            "--no-dashboard",
        ]
        processes += [_start(worker), _start(worker)]
        with Client(scheduler_file=str(file), timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
            address = client.scheduler.address
        out = tmp_path / "dask"
        result: dict = {}
        thread = threading.Thread(
            target=lambda: result.update(
                table=run_sweep(spec, out, scheduler=address, progress=False)
            ),
            daemon=True,
        )
        thread.start()
        while thread.is_alive() and len(list((out / ROWS).glob("*.json"))) < 2:
            time.sleep(0.02)
        rows_when_killed = len(list((out / ROWS).glob("*.json")))
        processes[1].kill()
        thread.join(timeout=120)
        assert not thread.is_alive(), "the sweep did not finish after a worker was lost"
        assert rows_when_killed < 12, "the worker was killed after the sweep ended"
        table = result["table"]
        assert table["id"].is_unique and len(table) == 12
        assert set(table["status"]) <= {"ok", "diverged"}  # 10 kg diverges without adaptation
        assert _ids(out) == sorted(table["id"]), "one folder per run, nothing else"
        pd.testing.assert_frame_equal(comparable(table), reference)
    finally:
        for process in processes:
            process.kill()
            process.wait(timeout=30)


def test_a_local_dask_cluster_gives_the_same_table(tmp_path):
    spec = _spec(controllers=["adaptive-robust"])
    reference = comparable(run_sweep(spec, tmp_path / "serial", jobs=1, progress=False))
    table = run_sweep(spec, tmp_path / "dask", jobs=2, dask=True, progress=False)
    pd.testing.assert_frame_equal(comparable(table), reference)


def test_no_trajectories_keeps_complete_metrics_only_runs(tmp_path):
    table = run_sweep(_spec(grid={}), tmp_path, jobs=1, trajectories=False, progress=False)
    for run_id in table["id"]:
        manifest = check_complete(tmp_path / RUNS / run_id)
        assert set(manifest["files"]) == {"run.json", "metrics.json"}
    # Asking for trajectories later reruns exactly the runs that lack them.
    again = run_sweep(_spec(grid={}), tmp_path, jobs=1, progress=False)
    assert again["wall_s"].notna().all()
    assert all(
        "trajectory.npz" in check_complete(tmp_path / RUNS / i)["files"] for i in again["id"]
    )


def test_summary_figures_from_the_table(tmp_path, capsys):
    spec = _spec(
        controllers=["adaptive-robust"],
        grid={"object.mass": [15.0, 25.0], "object.Izz": [2.0, 4.0]},
    )
    run_sweep(spec, tmp_path, jobs=1, trajectories=False, progress=False)
    assert main(["sweep-plot", str(tmp_path)]) == 0
    for name in ("estimate_error_grid.png", "metrics.png"):
        assert (tmp_path / "figures" / name).read_bytes().startswith(b"\x89PNG")
    assert main(["sweep-plot", str(tmp_path), "--metric", "no_such_metric"]) == 2
    assert main(["sweep-plot", str(tmp_path), "--metric", "host"]) == 2  # text: one line
    assert "'host' of the sweep's table is not numeric" in capsys.readouterr().err


def test_a_sweep_without_figures_never_imports_matplotlib():
    code = (
        "import sys; from coopctrl.sweep import run_sweep;"
        f" run_sweep({_spec(grid={}, controllers=['adaptive'])!r}, sys.argv[1], jobs=1,"
        " progress=False); print('matplotlib' in sys.modules)"
    )
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        done = subprocess.run(
            [sys.executable, "-c", code, out], env=ENV, capture_output=True, text=True, timeout=60
        )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


def test_the_shipped_spec_resolves_and_names_its_runs():
    runs = load_spec("fig2_mass_grid").plan()
    assert len(runs) == 18 and len({run.id for run in runs}) == 18
    assert {run.controller for run in runs} == {"inverse-dynamics", "adaptive-robust"}
    assert "fig2_mass=20_Izz=3-adaptive-robust-" in " ".join(run.id for run in runs)
    assert all(run.scenario.estimate.initial == (14.0, 2.0) for run in runs)


def test_progress_prints_plain_lines_with_an_eta_off_a_terminal():
    import io

    from coopctrl.progress import Progress

    stream = io.StringIO()
    with Progress(4, "demo", stream=stream) as progress:
        progress.update(1, skipped=True)
        progress.update(2, failed=True)
        assert progress.eta() is not None
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("demo: 1/4 runs (0 not ok, 1 done before)")
    assert lines[-1].startswith("demo: 3/4 runs (2 not ok, 1 done before)") and "ETA" in lines[-1]


def test_a_logs_time_progress_ends_with_the_last_time_reached():
    # Not a terminal: plain lines every EVERY_S seconds, then the time the run reached
    # (a log that stopped at its first line read as a run stopped at 0.5 s).
    import io

    from coopctrl.progress import TimeProgress

    stream = io.StringIO()
    progress = TimeProgress("case", stream)
    for t in (0.5, 1.0, 5.0, 10.0):
        progress(t)
    progress.close()
    progress.close()  # once only
    lines = stream.getvalue().splitlines()
    assert [line.split("(")[0].strip() for line in lines] == [
        "case: t =   0.50 s",
        "case: t =  10.00 s",
    ]
