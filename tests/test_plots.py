"""Figures: the paper's layout from two runs, and each run's pages, with units and legends.

Every figure is caught as it is saved and read back: its panels' labels, limits and
lines, against the run's own signals.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.figure
import matplotlib.image
import numpy as np
import pytest

from coopctrl import scenario
from coopctrl.cli import main
from coopctrl.experiment import execute
from coopctrl.plots import plot_paper_figure
from coopctrl.runio import load_run
from coopctrl.scenario import load_scenario

DURATION = 3.0  # [s] long enough for fig2's pulses (2-3 s) and fig3's step (2 s)
PAPER_ROWS = ["T_z [N m]", "F_x [N]", "F_y [N]", "E_x [mm]", "E_y [mm]"]
MIN_PANEL_PIXELS = 150  # a readable panel's height in a saved page
CONTROLLERS = ("inverse-dynamics", "adaptive-robust")


@pytest.fixture
def saved(monkeypatch) -> dict[str, matplotlib.figure.Figure]:
    """Figures by file name, caught as they are saved."""
    figures = {}
    original = matplotlib.figure.Figure.savefig

    def keep(self, path, *args, **kwargs):
        figures[Path(path).name] = self
        return original(self, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    return figures


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, dict[str, Path]]:
    """The paper's two cases, both controllers, first seconds, without figures."""
    folders = {}
    for case in ("fig2", "fig3"):
        config = load_scenario(case).override([f"duration={DURATION}"])
        for controller in CONTROLLERS:
            folder = tmp_path_factory.mktemp(f"{case}-{controller}")
            execute(config, controller, folder, figures=False)
            folders.setdefault(case, {})[controller] = folder
    return folders


def paper_figure(runs, case: str, path: Path) -> Path:
    baseline, adaptive = (load_run(runs[case][name]) for name in CONTROLLERS)
    return plot_paper_figure(
        path, (baseline.signals, baseline.info), (adaptive.signals, adaptive.info), case
    )


def legend_texts(figure: matplotlib.figure.Figure) -> list[str]:
    return [text.get_text() for legend in figure.legends for text in legend.get_texts()]


@pytest.mark.parametrize(("case", "event"), [("fig2", "disturbance"), ("fig3", "parameter step")])
def test_paper_figure_puts_a_b_c_side_by_side_on_shared_limits(runs, saved, tmp_path, case, event):
    paper_figure(runs, case, tmp_path / f"{case}.png")
    figure = saved[f"{case}.png"]
    a, b, c = figure.subfigs
    assert [sub.get_suptitle()[:3] for sub in (a, b, c)] == ["(a)", "(b)", "(c)"]
    assert "inverse dynamics" in a.get_suptitle() and "adaptive-robust" in b.get_suptitle()
    for column in (a, b):
        assert [axis.get_ylabel() for axis in column.axes] == PAPER_ROWS
        assert all(axis.get_xlabel() in ("", "t [s]") for axis in column.axes)
    for left, right in zip(a.axes, b.axes, strict=True):
        assert left.get_ylim() == right.get_ylim()
        for axis in (left, right):  # the limits hold both runs' data
            low, high = axis.get_ylim()
            for line in left.get_lines() + right.get_lines():
                values = line.get_ydata()
                if isinstance(values, np.ndarray):  # not a step line (axes coordinates)
                    assert low <= values.min() and values.max() <= high
    assert [axis.get_ylabel() for axis in c.axes] == ["object.mass [kg]", "object.Izz [kg m²]"]
    texts = legend_texts(figure)
    assert {"measured", "desired", "estimate", "actual", event} <= set(texts)
    height, width, _ = matplotlib.image.imread(tmp_path / f"{case}.png").shape
    assert width > height  # three columns side by side


def test_paper_figure_shows_position_errors_in_mm(runs, saved, tmp_path):
    paper_figure(runs, "fig2", tmp_path / "fig2.png")
    figure = saved["fig2.png"]
    signals = load_run(runs["fig2"]["adaptive-robust"]).signals
    error_x = signals["object_pose"][:, 0] - signals["object_pose_desired"][:, 0]  # [m]
    (line,) = figure.subfigs[1].axes[PAPER_ROWS.index("E_x [mm]")].get_lines()
    np.testing.assert_allclose(line.get_ydata(), 1e3 * error_x)
    # The 83x of the paper's cases is visible: (b)'s errors fill a sliver of (a)'s limits.
    low, high = figure.subfigs[1].axes[PAPER_ROWS.index("E_y [mm]")].get_ylim()
    assert np.ptp(line.get_ydata()) < 0.2 * (high - low)


def test_planar_run_page_has_units_mm_and_the_events_in_its_legend(runs, saved, tmp_path):
    record = load_run(runs["fig2"]["adaptive-robust"])
    from coopctrl.plots import plot_run

    paths = plot_run(tmp_path, record.signals, record.info)
    assert [path.name for path in paths] == ["forces_errors.png", "estimates.png"]
    page = saved["forces_errors.png"]
    assert [axis.get_ylabel() for axis in page.axes] == PAPER_ROWS
    assert {"measured", "desired", "disturbance"} <= set(legend_texts(page))
    estimates = saved["estimates.png"]
    assert [axis.get_ylabel() for axis in estimates.axes] == [
        "object.mass [kg]",
        "object.Izz [kg m²]",
    ]
    assert {"estimate", "actual", "disturbance"} <= set(legend_texts(estimates))
    assert estimates.get_suptitle().endswith("estimated vs actual")


def test_estimates_of_a_plant_that_reports_no_truth_claim_no_actual(runs, saved, tmp_path):
    from coopctrl.plots import plot_run

    record = load_run(runs["fig2"]["adaptive-robust"])
    signals = {key: value for key, value in record.signals.items() if key != "true_parameters"}
    plot_run(tmp_path, signals, record.info)
    estimates = saved["estimates.png"]
    assert "actual" not in legend_texts(estimates)
    assert not estimates.get_suptitle().endswith("actual")
    assert all(len(axis.get_lines()) == 1 for axis in estimates.axes)  # the estimate alone


def test_spatial_run_is_split_into_force_torque_and_pose_pages(saved, tmp_path):
    config = load_scenario("ur5_box").override(["duration=0.3"])
    execute(config, "adaptive-robust", tmp_path)
    labels = {name: [axis.get_ylabel() for axis in saved[name].axes] for name in saved}
    assert labels["forces.png"] == ["F_x [N]", "F_y [N]", "F_z [N]"]
    assert labels["torques.png"] == ["T_x [N m]", "T_y [N m]", "T_z [N m]"]
    assert labels["pose_errors.png"] == ["E_x [mm]", "E_y [mm]", "E_z [mm]", "|E_R| [mrad]"]
    assert labels["estimates.png"] == ["object.mass [kg]"]
    for name, panels in labels.items():
        height = matplotlib.image.imread(tmp_path / name).shape[0]
        assert height / len(panels) > MIN_PANEL_PIXELS, name
    assert not (tmp_path / "forces_errors.png").exists()


def test_reproduce_writes_the_two_paper_figures(tmp_path, monkeypatch, capsys):
    """`coopctrl reproduce` (here on the cases' first 0.3 s) writes DIR/fig2.png, fig3.png."""
    shipped = scenario.load_scenario
    monkeypatch.setattr(
        scenario,
        "load_scenario",
        lambda spec, overrides=(): shipped(spec, [*overrides, "duration=0.3"]),
    )
    assert main(["reproduce", "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    for case in ("fig2", "fig3"):
        assert (tmp_path / f"{case}.png").is_file()
        assert f"wrote {tmp_path / f'{case}.png'}" in out
