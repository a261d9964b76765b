"""Meshcat playback: what the offline page and the live viewer hold, checked without a browser.

The page's scene is read back from its embedded meshcat commands (msgpack in base64), and
each animated pose is compared with Pinocchio's kinematics of the recorded joint angles at
the same time: the viewer's clock is the simulation's.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import re
import shutil
import urllib.error
import urllib.request
from pathlib import Path

import meshcat
import numpy as np
import pinocchio as pin
import pytest
import umsgpack
from meshcat.animation import Animation

from coopctrl import viz
from coopctrl.experiment import execute
from coopctrl.robots import resolve
from coopctrl.runio import RunFolderError, load_run
from coopctrl.scenario import apply_overrides, load_config, system_from_config

DURATION = 0.2  # [s] of the test run
DISTURBANCE = (0.05, 0.1)  # [s] window of a leader disturbance inside the run
STEP_TIME = 0.1  # [s] of a step of the object's mass
FORCE_SCALE = 50.0  # [N/m] fixed for the arrow checks
POSITION_TOL = 1e-5  # [m] meshcat keys are sent as float64 but quaternions are re-derived
ROOT = f"/meshcat/{viz.ROOT}"


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    """A short fig2 run with a leader disturbance and a parameter step inside it."""
    config = apply_overrides(load_config("fig2"), [f"duration={DURATION}"])
    config["disturbance"] = [
        {"arm": "leader", "start": DISTURBANCE[0], "end": DISTURBANCE[1], "torque": [5.0, 2.0, 0.5]}
    ]
    config["object"]["step"] = {"t": STEP_TIME, "mass": 25.0}
    folder = tmp_path_factory.mktemp("run")
    execute(config, "inverse-dynamics", folder, figures=False)
    return folder


@pytest.fixture(scope="module")
def page(run_folder, tmp_path_factory) -> str:
    """The offline HTML page of the run, with a fixed force scale."""
    target = tmp_path_factory.mktemp("page") / "sub" / "run.html"
    written = viz.play(run_folder, html=target, force_scale=FORCE_SCALE)
    assert written == target
    return target.read_text()


def commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a static page."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(blob)) for blob in blobs]


def tracks(html: str) -> dict[str, dict[str, tuple[np.ndarray, list]]]:
    """Animated node path -> track name -> (key times [s], values)."""
    (animation,) = [c for c in commands(html) if c["type"] == "set_animation"]
    result = {}
    for entry in animation["animations"]:
        clip = entry["clip"]
        result[entry["path"]] = {
            track["name"]: (
                np.array([key["time"] for key in track["keys"]]) / clip["fps"],
                [key["value"] for key in track["keys"]],
            )
            for track in clip["tracks"]
        }
    return result


def keyed_placement(node: dict, index: int) -> pin.SE3:
    _, positions = node[".position"]
    _, quaternions = node[".quaternion"]
    x, y, z, w = quaternions[index]
    return pin.SE3(pin.Quaternion(w, x, y, z).matrix(), np.array(positions[index]))


def row_at(t: np.ndarray, time: float) -> int:
    """The control period shown at viewer time ``time``: the last that started by then."""
    return int(np.searchsorted(t, time + 1e-9, side="right") - 1)


def test_page_is_self_contained(page):
    assert not re.search(r"""(?:src|href)\s*=\s*["']?(?:https?:)?//""", page)
    assert "MeshCat.Viewer" in page  # meshcat's viewer is inlined, not fetched
    assert "<title>coopctrl: fig2 / inverse-dynamics</title>" in page
    assert f"{FORCE_SCALE:g} N per m" in page


def test_animation_spans_the_run_on_its_clock(page, run_folder):
    t = load_run(run_folder).signals["t"]
    animated = tracks(page)
    assert {f"{ROOT}/object", f"{ROOT}/wrench"} <= set(animated)
    assert any(path.startswith(f"{ROOT}/leader/visuals/") for path in animated)
    assert any(path.startswith(f"{ROOT}/follower/visuals/") for path in animated)
    times, _ = animated[f"{ROOT}/object"][".position"]
    np.testing.assert_allclose(np.diff(times[:-1]), 1.0 / viz.FRAME_RATE, rtol=1e-9)
    assert times[0] == 0.0
    assert times[-1] == pytest.approx(t[-1])


def test_object_follows_its_recorded_pose(page, run_folder):
    signals = load_run(run_folder).signals
    node = tracks(page)[f"{ROOT}/object"]
    times, _ = node[".position"]
    for index, time in enumerate(times):
        placement = keyed_placement(node, index)
        x, y, phi = signals["object_pose"][row_at(signals["t"], time)]
        np.testing.assert_allclose(placement.translation[:2], [x, y], atol=POSITION_TOL)
        angle = np.arctan2(placement.rotation[1, 0], placement.rotation[0, 0])
        assert angle == pytest.approx(phi, abs=1e-6)


@pytest.mark.parametrize("role", ["leader", "follower"])
def test_arm_geometry_sits_where_pinocchio_puts_it(page, run_folder, role):
    """Keyed poses, in the arm's base frame, agree with the system's own model."""
    record = load_run(run_folder)
    system = system_from_config(record.config)
    arm = system.arm(role)
    description = system.descriptions[role]
    geometry = pin.buildGeomFromUrdf(arm.model, str(description.urdf_path), pin.GeometryType.VISUAL)
    data = geometry.createData()
    animated = tracks(page)
    base = system.base_placements[role]
    for item_id, item in enumerate(geometry.geometryObjects):
        path = f"{ROOT}/{role}/visuals/{item.name}"
        if item.parentJoint == 0:
            assert path not in animated
            continue
        times, _ = animated[path][".position"]
        for index in (0, len(times) // 2, len(times) - 1):
            q = record.signals[f"q_{role}"][row_at(record.signals["t"], times[index])]
            pin.forwardKinematics(arm.model, arm.data, q)
            pin.updateGeometryPlacements(arm.model, arm.data, geometry, data)
            keyed = base * keyed_placement(animated[path], index)
            np.testing.assert_allclose(
                keyed.homogeneous, data.oMg[item_id].homogeneous, atol=POSITION_TOL
            )


def test_force_arrow_ends_at_the_tool_and_scales_with_the_force(page, run_folder):
    record = load_run(run_folder)
    system = system_from_config(record.config)
    follower = system.follower
    animated = tracks(page)
    arrow, head = animated[f"{ROOT}/wrench"], animated[f"{ROOT}/wrench/head"]
    times, _ = arrow[".position"]
    head_times, head_positions = head[".position"]
    np.testing.assert_allclose(head_times, times)
    for index, time in enumerate(times):
        row = row_at(record.signals["t"], time)
        force = np.zeros(3)
        force[:2] = record.signals["wrench"][row][:2]  # F_x, F_y of the planar wrench
        length = head_positions[index][1]
        assert length == pytest.approx(np.linalg.norm(force) / FORCE_SCALE, rel=1e-9)
        tail = keyed_placement(arrow, index)
        direction = tail.rotation[:, 1]  # the arrow's y axis
        np.testing.assert_allclose(direction, force / np.linalg.norm(force), atol=1e-6)
        pin.forwardKinematics(follower.model, follower.data, record.signals["q_follower"][row])
        tool = pin.updateFramePlacement(follower.model, follower.data, follower.tool_frame_id)
        np.testing.assert_allclose(
            tail.translation + length * direction, tool.translation, atol=POSITION_TOL
        )


def test_markers_show_only_while_events_are_active(page):
    animated = tracks(page)
    assert f"{ROOT}/markers/disturbance_follower" not in animated  # no follower disturbance
    for path, (start, end) in (
        (f"{ROOT}/markers/disturbance_leader", DISTURBANCE),
        (f"{ROOT}/markers/parameter_step", (STEP_TIME, STEP_TIME + viz.STEP_MARKER_HOLD)),
    ):
        times, shown = animated[path][".visible"]
        expected = (times >= start - 1e-9) & (times < end - 1e-9)
        assert expected.any() and not expected.all()
        assert shown == expected.tolist()


def test_force_scale_is_chosen_round(run_folder, tmp_path):
    page = viz.play(run_folder, html=tmp_path / "auto.html").read_text()
    (scale,) = re.findall(r"([0-9.e+]+) N per m", page)
    mantissa = float(scale) / 10 ** np.floor(np.log10(float(scale)))
    assert mantissa in (1.0, 2.0, 5.0)


def test_live_viewer_serves_the_run_until_closed(run_folder):
    url = viz.play(run_folder, open_server=False, realtime=False)
    try:
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/static/", url)
        with urllib.request.urlopen(url, timeout=10) as reply:
            assert "MeshCat" in reply.read().decode()
    finally:
        viz.close()
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url, timeout=10)


def test_a_folder_that_is_not_a_run_is_refused(tmp_path):
    for folder in (tmp_path / "missing", tmp_path):
        with pytest.raises(RunFolderError) as error:
            viz.play(folder, html=tmp_path / "never.html")
        assert "\n" not in str(error.value)
    assert not (tmp_path / "never.html").exists()


def test_a_diverged_run_is_refused(run_folder, tmp_path):
    folder = tmp_path / "diverged"
    shutil.copytree(run_folder, folder)
    info = json.loads((folder / "run.json").read_text())
    info.update(diverged=True, message="state became NaN at t = 0.1 s")
    (folder / "run.json").write_text(json.dumps(info))
    with pytest.raises(RunFolderError, match="diverged") as error:
        viz.play(folder, html=tmp_path / "never.html")
    assert "\n" not in str(error.value)


def test_a_run_without_joint_angles_is_refused(run_folder, tmp_path):
    folder = tmp_path / "partial"
    shutil.copytree(run_folder, folder)
    with np.load(folder / "trajectory.npz") as data:
        signals = {key: data[key] for key in data.files if key != "q_follower"}
    np.savez_compressed(folder / "trajectory.npz", **signals)
    with pytest.raises(RunFolderError, match="q_follower"):
        viz.play(folder, html=tmp_path / "never.html")


def test_mesh_robot_from_example_robot_data_is_drawn():
    """Generic URDFs with meshes (UR5's COLLADA files) load and animate like the planar arm."""
    description = resolve("ur5")
    # package://example-robot-data/... resolves against the folder above example-robot-data.
    share = next(p for p in description.urdf_path.parents if (p / "example-robot-data").is_dir())
    description = dataclasses.replace(description, package_dirs=(*description.package_dirs, share))
    vis = meshcat.Visualizer()
    try:
        drawn = viz.UrdfVisual(vis, description, "ur5")
        animation = Animation()
        drawn.keyframe(animation.at_frame(vis, 0), pin.neutral(drawn.viewer.model))
        scene = commands(vis.static_html())
    finally:
        vis.window.server_proc.kill()
        vis.window.server_proc.wait()
    meshes = [item.meshPath for item in drawn.viewer.visual_model.geometryObjects]
    assert meshes and all(Path(mesh).is_file() for mesh in meshes)
    drawn_paths = {c["path"] for c in scene if c["type"] == "set_object"}
    visuals = {
        f"/meshcat/ur5/visuals/{item.name}" for item in drawn.viewer.visual_model.geometryObjects
    }
    assert visuals <= drawn_paths
    assert len(animation.clips) == sum(
        item.parentJoint > 0 for item in drawn.viewer.visual_model.geometryObjects
    )
