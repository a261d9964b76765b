"""Interrupted runs: Ctrl-C (exit 130) or a kill, during the simulation or while the folder
is written, leave the previous run folder intact or the new one complete, never a mix;
``play`` then works, or says in one line that there is no complete run. Leftovers of a
killed writer are cleaned by the next run into that folder."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
from ctrl_c import cli_command

from coopctrl.cli import main
from coopctrl.runio import load_run

pytestmark = pytest.mark.slow
#: fig2 with 20 RK4 steps a period: a few seconds of wall time, long enough to be
#: interrupted after the first progress line.
COMMAND = cli_command("run", "fig2", "--no-figures", "--set", "plant_substeps=20")
PROGRESS_AT = "fig2/adaptive-robust: t ="  # the first progress line (after 0.5 s simulated)
TIMEOUT = 120.0  # [s]


def _baseline(out: Path) -> Path:
    """A complete 0.2 s run in ``out``; its folder."""
    assert (
        main(["run", "fig2", "--until", "0.2", "--quiet", "--no-figures", "--out", str(out)]) == 0
    )
    return out / "fig2" / "adaptive-robust"


def _interrupt_while_simulating(out: Path, signum: int) -> subprocess.CompletedProcess:
    """Run fig2 into ``out``; send ``signum`` once its first progress line is out."""
    process = subprocess.Popen(
        [*COMMAND, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    seen = b""
    deadline = time.monotonic() + TIMEOUT
    while PROGRESS_AT.encode() not in seen and time.monotonic() < deadline:
        chunk = process.stderr.read1(256)
        if not chunk:
            break
        seen += chunk
    assert PROGRESS_AT.encode() in seen, seen.decode(errors="replace")
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=TIMEOUT)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, seen + stderr)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "term"])
def test_ctrl_c_or_a_term_while_simulating_keeps_the_previous_run(tmp_path, capsys, signum):
    # A TERM (kill, timeout, a batch scheduler) ends the command as Ctrl-C does.
    folder = _baseline(tmp_path)
    before = (folder / "run.json").read_bytes()
    done = _interrupt_while_simulating(tmp_path, signum)
    assert done.returncode == 130
    assert done.stderr.decode().rstrip().endswith("the run folder was left as it was")
    assert b"Traceback" not in done.stderr
    assert (folder / "run.json").read_bytes() == before
    assert load_run(tmp_path).info["duration_s"] == 0.2
    assert not _leftovers(folder)
    assert main(["play", str(tmp_path), "--html", str(tmp_path / "page.html")]) == 0


def test_a_kill_while_simulating_leaves_no_run_and_play_says_so(tmp_path, capsys):
    done = _interrupt_while_simulating(tmp_path, signal.SIGKILL)
    assert done.returncode == -signal.SIGKILL
    capsys.readouterr()
    assert main(["play", str(tmp_path), "--html", str(tmp_path / "page.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("coopctrl: error:") and "no complete run" in err and "\n" not in err
    folder = _baseline(tmp_path)  # the next run works
    assert load_run(folder).info["duration_s"] == 0.2


def test_a_kill_while_writing_leaves_the_previous_run_or_the_new_one(tmp_path):
    """Killed as soon as the temporary folder appears (or later, if the write was faster
    than the poll): the folder holds the old run or the whole new one; the next run
    cleans what the killed writer left."""
    folder = _baseline(tmp_path)
    process = subprocess.Popen(
        [*COMMAND, "--quiet", "--out", str(tmp_path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + TIMEOUT
    while process.poll() is None and time.monotonic() < deadline:
        if any(".partial." in name for name in _leftovers(folder)):
            process.send_signal(signal.SIGKILL)
            break
        time.sleep(0.001)
    process.wait(timeout=TIMEOUT)
    record = load_run(folder)
    assert record.info["duration_s"] in (0.2, 10.0)
    if record.info["duration_s"] == 0.2:
        assert process.returncode == -signal.SIGKILL
    _baseline(tmp_path)
    assert not _leftovers(folder)
    assert json.loads((folder / "run.json").read_text())["duration_s"] == 0.2
