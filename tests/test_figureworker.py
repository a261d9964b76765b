"""The figure worker (coopctrl.figureworker): the pages it draws are the command's own,
and a worker that is gone or fails costs time, never figures or an error's truth."""

from __future__ import annotations

import os
import sys
import time
import warnings

import pytest

from coopctrl.experiment import execute
from coopctrl.figureworker import FigureWorker, draw_pages
from coopctrl.plots import plot_run
from coopctrl.runio import load_run
from coopctrl.scenario import load_scenario


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """A short fig2 run read back: its signals and run info, as the command has them."""
    out = tmp_path_factory.mktemp("run") / "fig2"
    execute(load_scenario("fig2", ["duration=0.3"]), "adaptive-robust", out, figures=False)
    return load_run(out)


@pytest.mark.filterwarnings("ignore:disturbance")
def test_the_workers_pages_are_the_ones_drawn_here(record, tmp_path):
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir(), there.mkdir()
    expected = plot_run(here, record.signals, record.info)
    with FigureWorker() as worker:
        drawn = worker.draw(there, record.signals, record.info)
        assert worker.fallback is None  # the worker drew them
    assert [path.name for path in drawn] == [path.name for path in expected]
    for path in expected:
        assert (there / path.name).read_bytes() == path.read_bytes()


def test_a_dead_worker_costs_no_figure(record, tmp_path):
    with FigureWorker() as worker:
        worker.close()  # as if it had died before the run ended
        with pytest.warns(UserWarning, match="ended before the run; drawing the figures in"):
            drawn = worker.draw(tmp_path, record.signals, record.info)
    assert sorted(path.name for path in drawn) == ["estimates.png", "forces_errors.png"]
    assert all(path.stat().st_size > 10_000 for path in drawn)


def test_a_plotting_error_is_raised_by_the_command(record, tmp_path):
    signals = dict(record.signals)
    del signals["wrench"]
    with FigureWorker() as worker:
        with pytest.raises(KeyError, match="wrench"):
            worker.draw(tmp_path, signals, record.info)
        assert worker.fallback == "the worker answered: KeyError: 'wrench'"


def test_the_worker_draws_with_the_coopctrl_of_the_command(record, tmp_path, monkeypatch):
    # python -m puts the working folder first on the path: a folder holding another
    # coopctrl (an older checkout) must not lend the worker its plots.
    other = tmp_path / "elsewhere" / "coopctrl"
    other.mkdir(parents=True)
    (other / "__init__.py").write_text("")
    (other / "figureworker.py").write_text("raise SystemExit('the wrong coopctrl')\n")
    monkeypatch.chdir(other.parent)
    out = tmp_path / "out"
    out.mkdir()
    with FigureWorker() as worker:
        worker.draw(out, record.signals, record.info)
        assert worker.fallback is None
    assert sorted(path.name for path in out.iterdir()) == ["estimates.png", "forces_errors.png"]


def test_signals_too_large_to_copy_are_drawn_here_without_a_warning(record, tmp_path, monkeypatch):
    monkeypatch.setattr("coopctrl.figureworker.COPY_LIMIT", 1000)
    with FigureWorker() as worker, warnings.catch_warnings():
        warnings.simplefilter("error")
        drawn = worker.draw(tmp_path, record.signals, record.info)
        assert "stay in this process" in worker.fallback
    assert len(drawn) == 2


@pytest.mark.parametrize(
    ("worker", "reason"),
    [
        ("import time; time.sleep(60)", "did not answer within 1 s"),  # hung: never reads
        ("import sys; sys.stdin.buffer.read(); print('no json')", "failed (JSONDecodeError"),
        ("raise SystemExit(3)", "exited without an answer (status 3)"),  # gone before the end
    ],
    ids=["hung", "garbled", "gone"],
)
def test_a_worker_that_hangs_or_garbles_costs_at_most_the_timeout(
    record, tmp_path, monkeypatch, worker, reason
):
    monkeypatch.setattr("coopctrl.figureworker.COMMAND", (sys.executable, "-c", worker))
    monkeypatch.setattr("coopctrl.figureworker.DRAW_TIMEOUT", 1.0)
    start = time.perf_counter()
    with FigureWorker() as worker_, pytest.warns(UserWarning, match="drawing the figures in"):
        if "SystemExit" in worker:
            time.sleep(0.5)  # let it exit first
        drawn = worker_.draw(tmp_path, record.signals, record.info)
    assert reason in worker_.fallback
    assert len(drawn) == 2
    assert time.perf_counter() - start < 20


def _page_of(folder, name, fails=lambda: False):
    """A page that writes the pid of the process that drew it; it raises where ``fails()``."""

    def draw():
        if fails():
            raise RuntimeError(f"{name} failed in {os.getpid()}")
        path = folder / name
        path.write_text(str(os.getpid()))
        return path

    return draw


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pages are shared on Linux")
def test_pages_are_shared_by_two_processes_and_returned_in_order(tmp_path):
    names = [f"page{i}.png" for i in range(5)]
    paths = draw_pages([_page_of(tmp_path, name) for name in names])
    assert [path.name for path in paths] == names
    drawers = {path.read_text() for path in paths}
    assert str(os.getpid()) in drawers and len(drawers) == 2


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pages are shared on Linux")
def test_a_page_the_helper_fails_is_drawn_again_and_an_error_raised_here(tmp_path):
    here = os.getpid()
    in_helper = lambda: os.getpid() != here  # noqa: E731
    paths = draw_pages([_page_of(tmp_path, "a"), _page_of(tmp_path, "b", fails=in_helper)])
    assert [path.read_text() for path in paths] == [str(here), str(here)]  # b drawn again

    def dies_in_helper():
        if in_helper():
            os._exit(1)  # no answer at all
        return False

    paths = draw_pages([_page_of(tmp_path, "a"), _page_of(tmp_path, "b", fails=dies_in_helper)])
    assert [path.read_text() for path in paths] == [str(here), str(here)]
    with pytest.raises(RuntimeError, match=f"b failed in {here}"):
        draw_pages([_page_of(tmp_path, "a"), _page_of(tmp_path, "b", fails=lambda: True)])
