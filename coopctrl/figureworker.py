"""A second process that draws a run's figures, started before the run.

Importing matplotlib and drawing a run's pages take about as long as the rest of a
``coopctrl run fig2`` (0.4-0.6 s each, on one core). ``coopctrl run`` therefore starts
this process first: it imports :mod:`coopctrl.plots` while the command loads the arms
and simulates, then draws the pages into the run folder that is being written (which is
committed whole only once they are there, :class:`~coopctrl.runio.RunWriter`), while the
command writes the trajectory. The command then only waits, so the worker shares the
pages with a forked copy of itself (:func:`draw_pages`), matplotlib already imported.

The protocol is one exchange over the process's standard streams: the command sends one
pickled ``(folder, signals, info)``, the worker answers one JSON line, ``{"paths":
[...]}`` or ``{"error": "..."}``, and exits; both within DRAW_TIMEOUT. A worker that
fails to start, dies, hangs or reports an error costs time (at most DRAW_TIMEOUT), not
figures: :meth:`FigureWorker.draw` then draws them in the command's own process (with a
warning, unless the worker reported a plotting error, which is then raised there with
its traceback).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import pickle
import signal
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

#: How long [s] a worker may take to draw a run's pages before the command draws them.
DRAW_TIMEOUT = 60.0
#: The worker's command line (started in _HOME).
COMMAND = (sys.executable, "-m", "coopctrl.figureworker")
#: Signals larger than this [bytes] are drawn in the command's process: a copy in the
#: worker would double the memory the run's budget (:mod:`coopctrl.budget`) allowed.
COPY_LIMIT = 256 * 2**20
#: The folder that holds the coopctrl this command imported: the worker starts there, so
#: that ``python -m`` (which puts its working folder first on the path) imports the same
#: coopctrl, whichever folder the command was started from.
_HOME = Path(__file__).resolve().parents[1]
#: prctl's option: the signal a process gets when its parent ends (linux/prctl.h).
_PR_SET_PDEATHSIG = 1


class FigureWorker:
    """A worker process waiting for one run's signals (see the module's docstring).

    Use it as a context manager: leaving the block ends the process.
    """

    def __init__(self) -> None:
        #: Why the last :meth:`draw` drew in this process (None: the worker drew).
        self.fallback: str | None = None
        self._process: subprocess.Popen | None = None
        try:
            self._process = subprocess.Popen(
                list(COMMAND),
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                cwd=_HOME,
            )
        except OSError as error:
            self.fallback = f"the figure worker did not start ({error})"

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def draw(self, folder: Path, signals: dict, info: dict[str, Any]) -> list[Path]:
        """Draw the run's figures into ``folder`` (:func:`~coopctrl.plots.plot_run`), in the
        worker if it is alive, else here (:attr:`fallback` says why); the paths written."""
        paths = self._ask(Path(folder).resolve(), signals, info)
        if paths is None:
            from .plots import plot_run

            if self.fallback.startswith("the figure worker"):  # else as planned, or raises
                warnings.warn(f"{self.fallback}; drawing the figures in this process", stacklevel=2)
            return plot_run(folder, signals, info)
        return paths

    def _ask(self, folder: Path, signals: dict, info: dict[str, Any]) -> list[Path] | None:
        """Hand the run to the worker and wait for its answer, at most DRAW_TIMEOUT for
        both; the paths it drew, or None (and :attr:`fallback` says why)."""
        process, self._process = self._process, None
        if process is None:
            self.fallback = self.fallback or "the figure worker was ended before the run"
            return None
        size = sum(getattr(array, "nbytes", 0) for array in signals.values())
        if size > COPY_LIMIT:
            _end(process)
            self.fallback = f"the run's signals ({size / 2**20:.0f} MiB) stay in this process"
            return None
        try:
            message = pickle.dumps((str(folder), signals, info), pickle.HIGHEST_PROTOCOL)
            output, _ = process.communicate(message, timeout=DRAW_TIMEOUT)
            answer = json.loads(output or b"{}")
        except subprocess.TimeoutExpired:
            _end(process)
            self.fallback = f"the figure worker did not answer within {DRAW_TIMEOUT:g} s"
            return None
        except Exception as error:  # a pipe closed early, an answer cut short, a pickle
            _end(process)
            self.fallback = f"the figure worker failed ({type(error).__name__}: {error})"
            return None
        except BaseException:  # Ctrl-C while it draws: it must not outlive the command
            _end(process)
            raise
        if not isinstance(answer, dict) or "paths" not in answer:
            error = answer.get("error") if isinstance(answer, dict) else None
            self.fallback = (
                f"the worker answered: {error}"
                if error
                else f"the figure worker exited without an answer (status {process.returncode})"
            )
            return None
        self.fallback = None
        return [Path(path) for path in answer["paths"]]

    def close(self) -> None:
        """End the worker if it has not drawn (an error before the run, no figures)."""
        process, self._process = self._process, None
        if process is not None:
            _end(process)


def _end(process: subprocess.Popen) -> None:
    """Kill the worker (if it still runs; its copy ends with it), close its pipes and reap
    it."""
    process.kill()
    for stream in (process.stdin, process.stdout):
        if stream is not None:
            with contextlib.suppress(OSError, ValueError):
                stream.close()
    process.wait()


def _serve() -> int:
    """The worker's side: import the plots, read one run, draw it, answer on one line."""
    _die_with(os.getppid())
    from .plots import pages

    try:
        folder, signals, info = pickle.load(sys.stdin.buffer)
    except (EOFError, pickle.UnpicklingError):  # the command needed no figures
        return 0
    try:
        paths = draw_pages(pages(Path(folder), signals, info))
        answer = {"paths": [str(path) for path in paths]}
    except Exception as error:  # answered, and drawn again by the command, which raises
        answer = {"error": f"{type(error).__name__}: {error}"}
    sys.stdout.write(json.dumps(answer))
    sys.stdout.flush()
    return 0


def _die_with(parent: int) -> None:
    """On Linux, have the kernel kill this process when ``parent`` ends, however it ends
    (prctl PR_SET_PDEATHSIG; strictly, when the thread that started this process ends):
    the worker does not outlive a command that is killed, nor its copy the worker.
    Elsewhere, the worker ends at the end of its input, when the command is gone."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # no prctl: the end of the input still ends it
        return
    if os.getppid() != parent:  # the parent ended before the request took effect
        raise SystemExit(1)  # nothing to tear down yet (in the copy: its exit, below)


def draw_pages(jobs: list) -> list[Path]:
    """Draw the pages (:func:`coopctrl.plots.pages`), every second one by a forked copy of
    this process, which has matplotlib imported already: the command waits meanwhile,
    so the two share the machine's cores. Pages the copy did not draw (it failed, or it
    died) are drawn here, so that an error is raised here; the paths in the pages' order.
    Linux only (elsewhere forking a process that holds a GUI or BLAS library's threads
    is not safe); one process draws them all otherwise."""
    if len(jobs) < 2 or not sys.platform.startswith("linux"):
        return [draw() for draw in jobs]
    theirs = range(1, len(jobs), 2)
    read, write = os.pipe()
    worker = os.getpid()
    helper = os.fork()
    if helper == 0:
        _draw_as_copy(jobs, theirs, read, write, worker)
    os.close(write)
    try:
        drawn = {i: jobs[i]() for i in range(0, len(jobs), 2)}
    finally:
        with os.fdopen(read) as stream:
            answer = stream.read()
        os.waitpid(helper, 0)
    try:
        copied = [Path(path) for path in json.loads(answer)]
    except (ValueError, TypeError):  # no answer (it died), or null (it failed)
        copied = [jobs[i]() for i in theirs]
    drawn |= dict(zip(theirs, copied, strict=True))
    return [drawn[i] for i in range(len(jobs))]


def _draw_as_copy(jobs: list, theirs: range, read: int, write: int, worker: int) -> None:
    """The forked copy: its pages, one JSON answer on the pipe (the paths, or null if it
    failed: the worker draws them again), and its end without a teardown, whatever
    happens. It lets go of the command's pipes and dies with the worker."""
    try:
        _die_with(worker)
        os.close(read)
        quiet = os.open(os.devnull, os.O_RDWR)
        os.dup2(quiet, 0)
        os.dup2(quiet, 1)
        try:
            answer = json.dumps([str(jobs[i]()) for i in theirs])
        except BaseException:
            answer = "null"
        with os.fdopen(write, "w") as stream:
            stream.write(answer)
    finally:
        os._exit(0)


if __name__ == "__main__":
    status = _serve()
    # The command waits for the worker's end of its output (communicate), and tearing
    # down an interpreter that holds matplotlib's figures takes about 0.1 s: the pages
    # are written and closed, the answer flushed, so the worker ends without it.
    os._exit(status)
