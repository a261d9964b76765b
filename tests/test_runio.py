"""Run folders: written whole or not at all, read back only when complete, never outside
--out; interrupted writers leave the previous run or the new one, and their leftovers are
cleaned the next time."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from coopctrl import runio
from coopctrl.errors import OutputError, RunFolderError
from coopctrl.runio import (
    MANIFEST,
    RunWriter,
    check_complete,
    clean_leftovers,
    find_runs,
    load_run,
    read_json,
    run_folder,
    write_json,
)

INFO = {"scenario": {"name": "x"}, "controller": "robust", "diverged": False, "system": {}}


def write(target: Path, value: float = 1.0, extra: str | None = None) -> Path:
    """A small run folder: run.json, metrics.json, a trajectory and maybe one more file."""
    with RunWriter(target) as writer:
        writer.write_json("run.json", INFO)
        writer.write_json("metrics.json", {"value": value})
        writer.write_arrays("trajectory.npz", {"t": np.arange(3.0), "x": np.full(3, value)})
        if extra:
            writer.path(extra).write_text("extra")
        return writer.commit()


def dead_pid() -> int:
    process = subprocess.Popen(["true"])
    process.wait()
    return process.pid


def test_the_manifest_lists_every_file_with_size_and_hash(tmp_path):
    folder = write(tmp_path / "run", extra="figure.png")
    manifest = json.loads((folder / MANIFEST).read_text())
    assert manifest["format"] == "coopctrl-run" and manifest["version"] == 1
    assert set(manifest["files"]) == {"run.json", "metrics.json", "trajectory.npz", "figure.png"}
    for name, entry in manifest["files"].items():
        data = (folder / name).read_bytes()
        assert entry == {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    record = load_run(folder)
    assert record.metrics == {"value": 1.0} and record.signals["x"].tolist() == [1.0] * 3
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_rewrite_replaces_the_whole_folder(tmp_path):
    write(tmp_path / "run", 1.0, extra="old-figure.png")
    folder = write(tmp_path / "run", 2.0)
    assert not (folder / "old-figure.png").exists()
    assert load_run(folder).metrics == {"value": 2.0}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_an_error_while_writing_leaves_the_previous_run(tmp_path):
    write(tmp_path / "run", 1.0)
    with pytest.raises(KeyboardInterrupt), RunWriter(tmp_path / "run") as writer:
        writer.write_json("metrics.json", {"value": 2.0})
        raise KeyboardInterrupt
    assert load_run(tmp_path / "run").metrics == {"value": 1.0}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_an_interrupt_between_the_two_moves_puts_the_old_run_back(tmp_path, monkeypatch):
    write(tmp_path / "run", 1.0)
    original = Path.rename

    def rename(self, target):
        if ".partial." in self.name:  # the new run moving in, after the old was set aside
            raise KeyboardInterrupt
        return original(self, target)

    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(KeyboardInterrupt):
        write(tmp_path / "run", 2.0)
    monkeypatch.undo()
    assert load_run(tmp_path / "run").metrics == {"value": 1.0}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_leftovers_of_a_killed_writer_are_cleaned_and_an_old_run_put_back(tmp_path):
    target = tmp_path / "run"
    write(target, 1.0)
    pid, host = dead_pid(), runio._HOST
    # Killed between setting the old run aside and moving the new one in.
    target.rename(tmp_path / f".run.old.{host}.{pid}.abc123")
    (tmp_path / f".run.partial.{host}.{pid}.def456").mkdir()
    # A writer that still runs (this process), and one on another machine: left alone.
    (tmp_path / f".run.partial.{host}.{os.getpid()}.aaaa").mkdir()
    (tmp_path / ".run.partial.elsewhere.1.bbbb").mkdir()
    with pytest.raises(RunFolderError, match="is not a folder"):
        load_run(target)
    clean_leftovers(target)
    assert load_run(target).metrics == {"value": 1.0}
    assert {p.name for p in tmp_path.iterdir()} == {
        f".run.partial.{host}.{os.getpid()}.aaaa",
        ".run.partial.elsewhere.1.bbbb",
        "run",
    }


def test_an_old_run_beside_a_new_complete_one_is_deleted(tmp_path):
    target = tmp_path / "run"
    write(target, 1.0)
    old = tmp_path / f".run.old.{runio._HOST}.{dead_pid()}.abc123"
    write(old, 0.5)
    write(target, 2.0)  # the next write cleans first
    assert not old.exists() and load_run(target).metrics == {"value": 2.0}


def test_a_folder_that_is_not_a_run_is_never_replaced(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "thesis.tex").write_text("precious")
    with pytest.raises(OutputError, match="not a coopctrl run folder"):
        write(tmp_path / "run")
    assert (tmp_path / "run" / "thesis.tex").read_text() == "precious"


def test_two_writers_of_one_target_leave_one_complete_run(tmp_path):
    errors = []

    def one(value: float) -> None:
        try:
            for _ in range(5):
                write(tmp_path / "run", value)
        except Exception as error:  # reported below
            errors.append(error)

    threads = [threading.Thread(target=one, args=(value,)) for value in (1.0, 2.0)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors
    assert load_run(tmp_path / "run").metrics["value"] in (1.0, 2.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize("name", ["..", "../x", "/abs", "a/b", "a\\b", ".hidden", ""], ids=repr)
def test_a_run_folder_never_leaves_out(tmp_path, name):
    with pytest.raises(OutputError):
        run_folder(tmp_path, name, "robust")


def test_json_is_strict_both_ways(tmp_path):
    with pytest.raises(OutputError, match="non-finite"):
        write_json(tmp_path / "x.json", {"value": float("nan")})
    assert not list(tmp_path.iterdir())
    (tmp_path / "y.json").write_text('{"value": NaN}')
    with pytest.raises(ValueError, match="NaN"):
        read_json(tmp_path / "y.json")
    with pytest.raises(OutputError, match="non-finite"), RunWriter(tmp_path / "run") as writer:
        writer.write_arrays("trajectory.npz", {"x": np.array([1.0, np.inf])})


def test_a_changed_file_makes_the_run_incomplete(tmp_path):
    folder = write(tmp_path / "run")
    text = (folder / "metrics.json").read_text()
    (folder / "metrics.json").write_text(text.replace("1.0", "3.0"))  # same size
    with pytest.raises(RunFolderError, match=r"metrics\.json differs from the manifest"):
        check_complete(folder)
    (folder / "metrics.json").unlink()
    with pytest.raises(RunFolderError, match=r"metrics\.json is missing"):
        load_run(folder)


def test_find_runs_lists_run_folders_below_a_root_and_skips_writers_leftovers(tmp_path):
    for name in ("fig2/robust", "fig2/adaptive", "fig3/robust"):
        write(tmp_path / name)
    (tmp_path / "fig3" / f".robust.partial.{runio._HOST}.1.abc").mkdir()
    write(tmp_path / "fig3" / f".robust.old.{runio._HOST}.1.def")
    found = find_runs(tmp_path)
    assert found == sorted(
        tmp_path / name for name in ("fig2/robust", "fig2/adaptive", "fig3/robust")
    )
    assert [load_run(path).metrics for path in found] == [{"value": 1.0}] * 3


def test_the_check_before_a_run_leaves_no_folder_behind(tmp_path):
    target = tmp_path / "out" / "fig2" / "adaptive-robust"
    writer = RunWriter(target)
    writer.check()  # what execute does before the run; the run may then be refused
    assert not (tmp_path / "out").exists()
    (tmp_path / "file").touch()
    with pytest.raises(OutputError, match="cannot write"):
        RunWriter(tmp_path / "file" / "run").check()  # still refused at once
    with writer:
        writer.write_json("run.json", {"ok": True})
        writer.commit()
    assert (target / "run.json").is_file()


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_a_folder_that_cannot_be_made_is_refused_before_the_run_even_for_root(tmp_path):
    # Permission bits let root write anywhere, /proc included; a probe file tells the truth.
    with pytest.raises(OutputError, match="'/proc' is not writable"):
        RunWriter(Path("/proc/coopctrl-out/fig2/adaptive-robust")).check()
    RunWriter(tmp_path / "new" / "fig2" / "adaptive-robust").check()  # a folder that can be
    assert not (tmp_path / "new").exists() and list(tmp_path.iterdir()) == []
