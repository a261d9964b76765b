"""Meshcat playback: what the offline page and the live viewer hold, checked without a browser.

The page's scene is read back from its embedded meshcat commands (msgpack in base64), and
each animated pose is compared with Pinocchio's kinematics of the recorded joint angles at
the same time: the viewer's clock is the simulation's. The planar paper case and both
spatial scenarios (UR5, and Panda with its fingers locked) are played.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import gzip
import itertools
import json
import re
import shutil
import subprocess
import sys
import urllib.error
import urllib.request
import xml.etree.ElementTree as ElementTree
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from time import monotonic, sleep

import meshcat
import numpy as np
import pinocchio as pin
import psutil
import pytest
import umsgpack
from meshcat.animation import Animation

from coopctrl import viz
from coopctrl.errors import RunFolderError
from coopctrl.experiment import execute
from coopctrl.meshcat_page import RecordedScene, SharedMeshes
from coopctrl.meshcat_server import LOOPBACK, PARENT_POLL
from coopctrl.robots import RobotDescription, resolve
from coopctrl.runio import load_run, write_manifest
from coopctrl.scenario import load_scenario

DURATION = 0.2  # [s] of the test run
DISTURBANCE = (0.05, 0.1)  # [s] window of a leader disturbance inside the run
STEP_TIME = 0.1  # [s] of a step of the object's mass
FORCE_SCALE = 50.0  # [N/m] fixed for the arrow checks
POSITION_TOL = 1e-5  # [m] meshcat keys are sent as float64 but quaternions are re-derived
ANGLE_TOL = 1e-6  # [rad]
PATH_TOL = 1e-6  # [m] path points are sent as float32
ROOT = f"/meshcat/{viz.ROOT}"
SPATIAL = ("ur5_box", "panda_box")
COLLADA = "{http://www.collada.org/2005/11/COLLADASchema}"


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    """A short fig2 run with a leader disturbance and a parameter step inside it."""
    pulse = {"arm": "leader", "start": DISTURBANCE[0], "end": DISTURBANCE[1]}
    config = load_scenario(
        "fig2",
        {
            "duration": DURATION,
            "disturbance": [{**pulse, "torque": [5.0, 2.0, 0.5]}],
            "object.step": {"t": STEP_TIME, "mass": 25.0},
        },
    )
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


@pytest.fixture(scope="module")
def spatial_runs(tmp_path_factory) -> Callable[[str], tuple[Path, str]]:
    """Short runs of the spatial scenarios and their offline pages, each made once."""

    @functools.cache
    def make(name: str) -> tuple[Path, str]:
        config = load_scenario(name).override([f"duration={DURATION}"])
        folder = tmp_path_factory.mktemp(name)
        execute(config, "adaptive-robust", folder, figures=False)
        page = viz.play(folder, html=folder / "run.html", force_scale=FORCE_SCALE)
        return folder, page.read_text()

    return make


@pytest.fixture(params=SPATIAL)
def spatial(request, spatial_runs) -> tuple[Path, str]:
    """Each spatial run: its folder and page."""
    return spatial_runs(request.param)


@pytest.fixture(params=["fig2", *SPATIAL])
def played(request, run_folder, page, spatial_runs) -> tuple[Path, str]:
    """Each played run, planar and spatial: its folder and page."""
    return (run_folder, page) if request.param == "fig2" else spatial_runs(request.param)


@functools.lru_cache(maxsize=4)
def commands(html: str) -> list[dict]:
    """The meshcat commands embedded in an offline page, in the order the page applies them.

    The page holds them gzipped and base64-encoded, one msgpack message after another,
    with their lengths in the element's ``data-lengths`` (decoded once per page).
    """
    match = re.search(
        r'<script id="coopctrl-scene" type="application/gzip;base64" data-lengths="([^"]*)">'
        r"\s*([A-Za-z0-9+/=]+)\s*</script>",
        html,
    )
    assert match, "the page holds no scene"
    packed = gzip.decompress(base64.b64decode(match.group(2)))
    lengths = json.loads(match.group(1))
    assert sum(lengths) == len(packed)
    offsets = np.cumsum([0, *lengths])
    return [umsgpack.unpackb(packed[a:b]) for a, b in itertools.pairwise(offsets)]


def scene_objects(html: str) -> dict[str, dict]:
    """Node path -> the object set there, a copy of another node's standing for that object."""
    objects = {}
    for command in commands(html):
        if command["type"] == "set_object":
            objects[command["path"]] = command["object"]
        elif command["type"] == "coopctrl_copy":
            objects[command["path"]] = objects[command["source"]]  # its source came first
    return objects


def legend(html: str) -> dict:
    """The legend command of a page (title, HTML)."""
    (command,) = [c for c in commands(html) if c["type"] == "coopctrl_legend"]
    return command


def placed(html: str, path: str) -> pin.SE3:
    """The last placement set on the node at ``path`` (meshcat sends column-major 4x4)."""
    matrix = next(
        c["matrix"]
        for c in reversed(commands(html))
        if c["type"] == "set_transform" and c["path"] == path
    )
    return pin.SE3(np.array(matrix).reshape(4, 4).T)


def line_points(html: str, path: str) -> np.ndarray:
    """The N x 3 points of the line drawn at ``path``."""
    (geometry,) = scene_objects(html)[path]["geometries"]
    position = geometry["data"]["attributes"]["position"]
    return np.frombuffer(position["array"].data, dtype=np.float32).reshape(-1, position["itemSize"])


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


@functools.cache
def full_visuals(description: RobotDescription) -> tuple[pin.Model, pin.GeometryModel]:
    """The URDF's own model (no joint locked) and visual geometry, meshes resolved."""
    return pin.buildModelsFromUrdf(
        str(description.urdf_path),
        package_dirs=[str(folder) for folder in description.package_dirs],
        geometry_types=pin.GeometryType.VISUAL,
    )


def unlocked(q: np.ndarray, arm_model: pin.Model, full_model: pin.Model) -> np.ndarray:
    """``q`` of an arm's model in the URDF's full model, locked joints at their neutral."""
    q_full = pin.neutral(full_model)
    for joint in range(1, arm_model.njoints):
        inner = arm_model.joints[joint]
        outer = full_model.joints[full_model.getJointId(arm_model.names[joint])]
        q_full[outer.idx_q : outer.idx_q + outer.nq] = q[inner.idx_q : inner.idx_q + inner.nq]
    return q_full


def wrapped(angle: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped into (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(angle)))


def test_page_is_self_contained(page):
    assert not re.search(r"""(?:src|href)\s*=\s*["']?(?:https?:)?//""", page)
    assert "MeshCat.Viewer" in page  # meshcat's viewer is inlined, not fetched
    assert "<title>coopctrl: fig2 / inverse-dynamics</title>" in page
    assert legend(page)["title"] == "coopctrl: fig2 / inverse-dynamics"
    assert f"{FORCE_SCALE:g} N per m" in legend(page)["html"]
    # The legend names the markers the run has: here a pulse and a parameter step.
    assert "red sphere: disturbance" in legend(page)["html"]
    assert "purple sphere: parameter step" in legend(page)["html"]


def test_the_legend_names_only_the_markers_a_run_shows(tmp_path):
    # fig2 as shipped has pulses (at 2-3 s) and no parameter step (a user's trial: the
    # legend named one); in its first 0.05 s it shows neither.
    scenario = load_scenario("fig2", ["disturbance[0].start=0.01", "disturbance[0].end=0.03"])
    for name, config, expected in (
        ("pulse", scenario, True),
        ("plain", load_scenario("fig2"), False),
    ):
        execute(config, "inverse-dynamics", tmp_path / name, figures=False, duration=0.05)
        text = legend(viz.play(tmp_path / name, html=tmp_path / f"{name}.html").read_text())
        assert ("red sphere: disturbance" in text["html"]) == expected, name
        assert "parameter step" not in text["html"]


def test_the_page_script_comes_first_and_every_copy_after_its_source(played):
    """The page applies its commands in order: the script installs the copy command."""
    _, page = played
    sent = commands(page)
    (first,) = [i for i, c in enumerate(sent) if c["type"] == "set_control"]
    assert "coopctrl_copy" in sent[first]["callback"]
    objects = set()
    for index, command in enumerate(sent):
        if command["type"] == "set_object":
            objects.add(command["path"])
        if command["type"] in ("set_object", "coopctrl_copy", "coopctrl_legend"):
            assert index > first
        if command["type"] == "coopctrl_copy":
            assert command["source"] in objects


def test_identical_arms_send_each_mesh_once(spatial):
    """The follower's meshes are copies of the leader's; no mesh file's data is sent twice."""
    _, page = spatial
    sent = commands(page)
    copies = {c["path"]: c["source"] for c in sent if c["type"] == "coopctrl_copy"}
    follower = f"{ROOT}/follower/visuals/"
    drawn = [path for path in scene_objects(page) if path.startswith(follower)]
    assert drawn and all(path in copies for path in drawn)
    for path in drawn:  # a copy of the leader's link, or of one it shares a mesh with
        assert copies[path].startswith(f"{ROOT}/leader/visuals/")
    assert copies[f"{follower}{drawn[0].removeprefix(follower)}"] == drawn[0].replace(
        "/follower/", "/leader/", 1
    )
    meshes = [
        c["object"]["object"]["data"]
        for c in sent
        if c["type"] == "set_object" and c["object"]["object"].get("type") == "_meshfile_object"
    ]
    assert meshes and len(meshes) == len(set(meshes))


def test_two_panda_page_is_below_17_mb(spatial_runs):
    _, page = spatial_runs("panda_box")
    assert len(page.encode()) < 17e6


def test_animation_spans_the_run_on_its_clock(played):
    run_folder, page = played
    t = load_run(run_folder).signals["t"]
    animated = tracks(page)
    assert {f"{ROOT}/object", f"{ROOT}/wrench"} <= set(animated)
    assert any(path.startswith(f"{ROOT}/leader/visuals/") for path in animated)
    assert any(path.startswith(f"{ROOT}/follower/visuals/") for path in animated)
    times, _ = animated[f"{ROOT}/object"][".position"]
    np.testing.assert_allclose(np.diff(times[:-1]), 1.0 / viz.FRAME_RATE, rtol=1e-9)
    assert times[0] == 0.0
    assert times[-1] == pytest.approx(t[-1])


def test_object_follows_its_recorded_pose(played):
    """The keyed object, read in the task's coordinates (x, y, phi or x, y, z, rpy)."""
    run_folder, page = played
    record = load_run(run_folder)
    task = viz.run_system(record).task
    node = tracks(page)[f"{ROOT}/object"]
    times, _ = node[".position"]
    for index, time in enumerate(times):
        keyed = task.pose(keyed_placement(node, index))
        recorded = record.signals["object_pose"][row_at(record.signals["t"], time)]
        dims = task.position_dims
        np.testing.assert_allclose(keyed[:dims], recorded[:dims], atol=POSITION_TOL)
        np.testing.assert_allclose(wrapped(keyed[dims:] - recorded[dims:]), 0.0, atol=ANGLE_TOL)


@pytest.mark.parametrize("role", ["leader", "follower"])
def test_arm_geometry_sits_where_the_urdf_puts_it(played, role):
    """Keyed poses in an arm's node agree with the URDF's own model; the node sits at the base.

    The URDF is parsed here in full, so Panda's locked fingers are checked against the
    full model at their neutral (locked) position, not against the reduced model.
    """
    run_folder, page = played
    record = load_run(run_folder)
    system = viz.run_system(record)
    arm = system.arm(role)
    model, geometry = full_visuals(system.descriptions[role])
    data, geometry_data = model.createData(), geometry.createData()
    animated = tracks(page)
    base = placed(page, f"{ROOT}/{role}")
    np.testing.assert_allclose(
        base.homogeneous, system.base_placements[role].homogeneous, atol=1e-12
    )
    for item_id, item in enumerate(geometry.geometryObjects):
        path = f"{ROOT}/{role}/visuals/{item.name}"
        if item.parentJoint == 0:
            assert path not in animated
            continue
        times, _ = animated[path][".position"]
        for index in (0, len(times) // 2, len(times) - 1):
            q = record.signals[f"q_{role}"][row_at(record.signals["t"], times[index])]
            pin.forwardKinematics(model, data, unlocked(q, arm.model, model))
            pin.updateGeometryPlacements(model, data, geometry, geometry_data)
            np.testing.assert_allclose(
                keyed_placement(animated[path], index).homogeneous,
                geometry_data.oMg[item_id].homogeneous,
                atol=POSITION_TOL,
            )


def test_force_arrow_ends_at_the_tool_and_scales_with_the_force(played):
    run_folder, page = played
    record = load_run(run_folder)
    system = viz.run_system(record)
    follower = system.follower
    labels = system.task.wrench_labels
    animated = tracks(page)
    arrow, head = animated[f"{ROOT}/wrench"], animated[f"{ROOT}/wrench/head"]
    times, _ = arrow[".position"]
    head_times, head_positions = head[".position"]
    np.testing.assert_allclose(head_times, times)
    for index, time in enumerate(times):
        row = row_at(record.signals["t"], time)
        wrench = record.signals["wrench"][row]
        force = np.array(
            [wrench[labels.index(f"F_{axis}")] if f"F_{axis}" in labels else 0.0 for axis in "xyz"]
        )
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


def test_force_arrow_is_drawn_over_the_arms(page):
    """A spatial follower's wrist lies along the squeeze: the arrow must show through it."""
    for part in ("shaft", "head"):
        (material,) = scene_objects(page)[f"{ROOT}/wrench/{part}/body"]["materials"]
        assert material["depthTest"] is False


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


def test_spatial_scene_holds_every_link_of_both_arms_and_the_box(spatial):
    run_folder, page = spatial
    record = load_run(run_folder)
    system = viz.run_system(record)
    objects = scene_objects(page)
    for role in ("leader", "follower"):
        _, geometry = full_visuals(system.descriptions[role])
        links = {item.name for item in geometry.geometryObjects}
        assert len(links) >= 7  # a base and six or seven links, each with a mesh
        for name in links:
            node = f"{ROOT}/{role}/visuals/{name}"
            assert any(path == node or path.startswith(f"{node}/") for path in objects), name
    box = objects[f"{ROOT}/object/visuals/object_0"]
    (geometry,) = box["geometries"]
    assert geometry["type"] == "BoxGeometry"
    size = [geometry[key] for key in ("width", "height", "depth")]
    np.testing.assert_allclose(size, record.scenario.system.box.size)
    (material,) = box["materials"]
    assert material["transparent"] and 0.0 < material["opacity"] < 1.0  # its paths show


def test_follower_base_is_turned_to_face_the_leader(spatial):
    """The follower's node carries the scenario's base: 1.1 m along x, turned by yaw pi."""
    run_folder, page = spatial
    x, y, z, roll, pitch, yaw = load_run(run_folder).scenario.system.follower_base
    base = placed(page, f"{ROOT}/follower")
    np.testing.assert_allclose(base.translation, [x, y, z], atol=1e-12)
    np.testing.assert_allclose(base.rotation, pin.rpy.rpyToMatrix(roll, pitch, yaw), atol=1e-12)
    np.testing.assert_allclose(base.rotation[:, 0], [-1.0, 0.0, 0.0], atol=1e-12)


def test_spatial_paths_run_in_three_dimensions(spatial):
    """Both paths pass through the recorded x, y, z of the object (z included)."""
    run_folder, page = spatial
    signals = load_run(run_folder).signals
    for name, pose in (("desired", "object_pose_desired"), ("actual", "object_pose")):
        points = line_points(page, f"{ROOT}/paths/{name}")
        np.testing.assert_allclose(points, signals[pose][:, :3], atol=PATH_TOL)
        assert np.ptp(points[:, 2]) > 0.01  # [m] the scenario lifts the box


def test_collada_meshes_are_sent_one_mesh_per_document(spatial):
    """Each COLLADA document sent places one mesh, and together they place all of the file.

    meshcat's viewer drops a mesh with several materials when it merges the meshes of one
    document; alone in its document, the mesh keeps its materials.
    """
    run_folder, page = spatial
    system = viz.run_system(load_run(run_folder))
    objects = scene_objects(page)
    checked = 0
    for role in ("leader", "follower"):
        _, geometry = full_visuals(system.descriptions[role])
        for item in geometry.geometryObjects:
            if not item.meshPath.endswith(".dae"):
                continue
            node = f"{ROOT}/{role}/visuals/{item.name}"
            documents = [
                ElementTree.fromstring(sent["object"]["data"])
                for path, sent in objects.items()
                if path == node or path.startswith(f"{node}/")
            ]
            file = ElementTree.parse(item.meshPath).getroot()
            urls = Counter(e.get("url") for e in file.iter(f"{COLLADA}instance_geometry"))
            sent_urls = Counter()
            for document in documents:
                assert document.tag == f"{COLLADA}COLLADA"  # the default namespace is kept
                instances = list(document.iter(f"{COLLADA}instance_geometry"))
                assert len(instances) == 1, f"{item.meshPath}: a document places {len(instances)}"
                (instance,) = instances
                sent_urls[instance.get("url")] += 1
                ids = {e.get("id") for e in document.iter(f"{COLLADA}geometry")}
                assert instance.get("url").removeprefix("#") in ids
                materials = {e.get("id") for e in document.iter(f"{COLLADA}material")}
                bound = {
                    e.get("target").removeprefix("#")
                    for e in instance.iter(f"{COLLADA}instance_material")
                }
                assert bound <= materials
            assert sent_urls == urls, item.meshPath
            checked += len(urls) > 1
    assert checked  # some meshes of UR5 and Panda place several meshes


def chosen_force_scale(folder: Path, html: Path) -> float:
    """The force scale [N/m] that play chose for a run, read from its page's legend."""
    (scale,) = re.findall(
        r"([0-9.e+]+) N per m", legend(viz.play(folder, html=html).read_text())["html"]
    )
    return float(scale)


def test_force_scale_is_chosen_round(run_folder, tmp_path):
    scale = chosen_force_scale(run_folder, tmp_path / "auto.html")
    mantissa = scale / 10 ** np.floor(np.log10(scale))
    assert mantissa in (1.0, 2.0, 5.0)


@pytest.mark.parametrize("where", ["inside the disturbance", "at two frames"])
def test_force_scale_follows_the_typical_sensor_force_not_its_peaks(run_folder, tmp_path, where):
    """A force peak 100 times the rest (a disturbance, an impact) does not shrink the arrow.

    Were the scale set by the peak, it would grow 100 times (Kinova's arrow was a dot).
    Inside the disturbance the peak is left out; "at two frames" (two of the six frames
    outside the disturbance) it moves the median force by a rank, the scale by one round
    step (x2 or x2.5) at most.
    """
    plain = chosen_force_scale(run_folder, tmp_path / "plain.html")
    folder = tmp_path / "peaked"
    shutil.copytree(run_folder, folder)
    with np.load(folder / "trajectory.npz") as data:
        signals = {key: data[key] for key in data.files}
    t = signals["t"]
    if where == "inside the disturbance":
        peak = (t >= DISTURBANCE[0]) & (t < DISTURBANCE[1])
    else:
        peak = np.isin(np.arange(len(t)), [row_at(t, 0.0), row_at(t, 4 / viz.FRAME_RATE)])
    signals["wrench"][peak] *= 100.0
    np.savez_compressed(folder / "trajectory.npz", **signals)
    write_manifest(folder)  # the edited run is complete again
    peaked = chosen_force_scale(folder, tmp_path / "peaked.html")
    if where == "inside the disturbance":
        assert peaked == plain
    else:
        assert plain <= peaked <= 2.5 * plain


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


def _server_processes() -> list[psutil.Process]:
    """The meshcat servers this test process started (coopctrl.meshcat_server)."""
    return [
        child
        for child in psutil.Process().children(recursive=True)
        if "coopctrl.meshcat_server" in " ".join(child.cmdline())
    ]


def test_the_live_viewer_listens_on_loopback_only(run_folder):
    """Every listening socket of the server (web and ZeroMQ) is bound to a loopback
    address; the test only reads the sockets' addresses, it sends nothing."""
    url = viz.play(run_folder, open_server=False, realtime=False)
    try:
        (server,) = _server_processes()
        listening = [c for c in server.net_connections("inet") if c.status == psutil.CONN_LISTEN]
        addresses = {c.laddr.ip for c in listening}
        assert addresses and addresses <= set(LOOPBACK), addresses
        assert "127.0.0.1" in addresses
        web_port = int(re.fullmatch(r"http://127\.0\.0\.1:(\d+)/static/", url).group(1))
        bound = {c.laddr.port for c in listening}
        assert web_port in bound and len(bound) >= 2  # the web server and the ZeroMQ socket
    finally:
        viz.close()
    assert not _server_processes()


def test_the_viewer_server_stops_when_its_parent_does(tmp_path):
    """A server whose parent dies (a killed `coopctrl play`) stops by itself."""
    script = (
        "import subprocess, sys; "
        "p = subprocess.Popen([sys.executable, '-u', '-m', 'coopctrl.meshcat_server'],"
        " stdout=subprocess.PIPE, start_new_session=True); "
        "print(p.pid, flush=True); p.stdout.readline()"
    )
    parent = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True
    )
    server = int(parent.stdout.split()[0])
    deadline = monotonic() + 10 * PARENT_POLL + 10
    while psutil.pid_exists(server) and monotonic() < deadline:
        sleep(0.2)
    alive = psutil.pid_exists(server) and psutil.Process(server).status() != psutil.STATUS_ZOMBIE
    assert not alive


def test_a_folder_that_is_not_a_run_is_refused(tmp_path):
    for folder in (tmp_path / "missing", tmp_path):
        with pytest.raises(RunFolderError) as error:
            viz.play(folder, html=tmp_path / "never.html")
        assert "\n" not in str(error.value)
    assert not (tmp_path / "never.html").exists()


def test_a_diverged_run_plays_up_to_its_divergence(tmp_path):
    """A diverged run's folder holds figures up to the divergence, and play draws it with
    the divergence time in its title."""
    from coopctrl.experiment import execute
    from coopctrl.scenario import load_scenario

    out = tmp_path / "run"
    diverging = load_scenario("fig2", ["gains.K_pb=1e7", "gains.K_db=1.0"])
    result = execute(diverging, "adaptive-robust", out, duration=0.5)
    assert result.diverged
    info = json.loads((out / "run.json").read_text())
    last = float(result.signals["t"][-1])
    assert info["diverged_at_s"] == last < 0.5
    assert (out / "forces_errors.png").is_file() and (out / "estimates.png").is_file()
    page = viz.play(out, html=tmp_path / "diverged.html")
    assert f"diverged at t = {last:.3f} s" in Path(page).read_text()


def test_a_run_without_joint_angles_is_refused(run_folder, tmp_path):
    folder = tmp_path / "partial"
    shutil.copytree(run_folder, folder)
    with np.load(folder / "trajectory.npz") as data:
        signals = {key: data[key] for key in data.files if key != "q_follower"}
    np.savez_compressed(folder / "trajectory.npz", **signals)
    write_manifest(folder)
    with pytest.raises(RunFolderError, match="q_follower"):
        viz.play(folder, html=tmp_path / "never.html")


def test_mesh_robot_from_example_robot_data_is_drawn():
    """Generic URDFs with meshes (UR5's COLLADA files) load and animate like the planar arm."""
    description = resolve("ur5")
    # package://example-robot-data/... resolves against the folder above example-robot-data.
    share = next(p for p in description.urdf_path.parents if (p / "example-robot-data").is_dir())
    description = dataclasses.replace(description, package_dirs=(*description.package_dirs, share))
    recorded = RecordedScene()
    vis = meshcat.Visualizer(window=SharedMeshes(recorded.store))
    drawn = viz.UrdfVisual(vis, description, "ur5")
    animation = Animation()
    drawn.keyframe(animation.at_frame(vis, 0), pin.neutral(drawn.viewer.model))
    scene = commands(recorded.html("ur5"))
    meshes = [item.meshPath for item in drawn.viewer.visual_model.geometryObjects]
    assert meshes and all(Path(mesh).is_file() for mesh in meshes)
    drawn_paths = {c["path"] for c in scene if c["type"] == "set_object"}
    for item in drawn.viewer.visual_model.geometryObjects:
        node = f"/meshcat/ur5/visuals/{item.name}"  # its mesh, or the mesh's parts below it
        assert any(path == node or path.startswith(f"{node}/") for path in drawn_paths)
    assert len(animation.clips) == sum(
        item.parentJoint > 0 for item in drawn.viewer.visual_model.geometryObjects
    )


def test_the_out_folder_of_one_run_stands_for_that_run(run_folder, tmp_path):
    """`coopctrl run ... --out OUT` writes OUT/<scenario>/<controller>; OUT plays that run."""
    shutil.copytree(run_folder, tmp_path / "out" / "fig2" / "inverse-dynamics")
    assert load_run(tmp_path / "out").folder == tmp_path / "out" / "fig2" / "inverse-dynamics"
    shutil.copytree(run_folder, tmp_path / "out" / "fig2" / "robust")
    with pytest.raises(RunFolderError, match="holds 2 runs") as error:
        load_run(tmp_path / "out")
    assert "\n" not in str(error.value)


def test_a_run_of_a_system_built_in_python_is_written_and_played_as_built(tmp_path):
    """execute(system=...) records that system, not the scenario's [system] table, and
    play redraws it: here gravity and the follower's base differ from fig2's."""
    from coopctrl import build_system

    system = build_system(follower_base=[2.76, 0.0, 0.0, 0.0, 0.0, 0.0], gravity=[0.0, -9.0, 0.0])
    scenario = load_scenario("fig2", [f"duration={DURATION}"])
    result = execute(scenario, "inverse-dynamics", tmp_path / "run", system=system, figures=False)
    assert not result.diverged, result.message
    record = load_run(result.folder)
    assert record.info["system"]["gravity"] == [0.0, -9.0, 0.0]
    assert scenario.system.gravity == (0.0, -9.81, 0.0)
    played = viz.run_system(record)
    np.testing.assert_array_equal(played.gravity, system.gravity)
    for role in ("leader", "follower"):
        np.testing.assert_array_equal(
            played.base_placements[role].homogeneous, system.base_placements[role].homogeneous
        )
    page = viz.play(result.folder, html=tmp_path / "page.html", force_scale=FORCE_SCALE)
    assert "fig2 / inverse-dynamics" in page.read_text()
