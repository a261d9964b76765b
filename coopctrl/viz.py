"""Meshcat playback of a run: both arms, the object, the sensor force and the object's paths.

:func:`play` rebuilds the two-arm system of a run folder, draws every URDF from its visual
geometry and turns the recorded trajectory into a meshcat animation on the simulation's
clock (one second in the viewer is one second of the run), served live or saved as one
offline HTML file (through :mod:`coopctrl.meshcat_page`: each mesh sent once, one legend).
:func:`arm_page` shows one arm alone.
"""

from __future__ import annotations

import atexit
import contextlib
import copy
import functools
import io
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
import webbrowser
import xml.etree.ElementTree as ElementTree
from collections.abc import Collection
from pathlib import Path
from typing import NamedTuple

import coal
import meshcat
import meshcat.geometry as mg
import meshcat.transformations as mtf
import numpy as np
import pinocchio as pin
from meshcat.animation import Animation, AnimationFrameVisualizer
from pinocchio.visualize import MeshcatVisualizer
from pinocchio.visualize.meshcat_visualizer import DaeMeshGeometry

from .arms import ARMS
from .errors import CoopCtrlError, OutputError, RunFolderError, UrdfError, ViewerError
from .meshcat_page import (
    RecordedScene,
    SharedMeshes,
    legend_command,
    page_script_command,
    server_delivery,
)
from .model import TwoArmSystem
from .robots import RobotDescription, configuration, load_model, resolve
from .runio import RunRecord, ensure_writable, load_run, write_text

FRAME_RATE = 30.0  # [frames/s] of the animation keys; three.js interpolates between them
STEP_MARKER_HOLD = 1.0  # [s] a parameter step is instantaneous; its marker stays this long
ARROW_FRACTION = 0.2  # the typical force is drawn this long, as a fraction of the scene size
MAX_PATH_POINTS = 2000  # the object's paths are drawn through at most this many samples

ROOT = "coopctrl"  # meshcat node holding the scene, in the world frame of the run
_VISUAL = pin.GeometryType.VISUAL
_AXES = {"x": 0, "y": 1, "z": 2}
_SIGNALS = ("t", "q_leader", "q_follower", "wrench", "object_pose", "object_pose_desired")
_CAMERA_FOV = 75.0  # [deg] vertical field of view of meshcat's default camera
_CAMERA_ASPECT = 4.0 / 3.0  # the narrowest window the camera distance is chosen for
_CAMERA_ELEVATION = np.radians(15.0)  # the camera looks slightly down on the scene
_CAMERA_MARGIN = 1.15  # the scene's box fills at most 1 / 1.15 of the view

_ARROW_SHAFT_RADIUS = 0.03  # [m] thicker than the paper's links, so it shows around them
_ARROW_HEAD = (0.1, 0.06)  # [m] length and radius of the arrow's cone
_OBJECT_OPACITY = 0.5  # the object's paths run through its centre, inside it
_MARKER_LIFT = 0.2  # [m] the parameter-step marker floats this far above the object
_DISTURBANCE_RADIUS = 0.15  # [m] red sphere around the base of a disturbed arm
_STEP_RADIUS = 0.06  # [m]

_COLLADA_NAMESPACE = "http://www.collada.org/2005/11/COLLADASchema"

_FORCE_COLOR = 0x20B040  # green
_DESIRED_COLOR = 0x404040  # dark grey
_ACTUAL_COLOR = 0x1F5FD0  # blue, like the object
_DISTURBANCE_COLOR = 0xE0201B  # red, like the disturbance windows of the figures
_STEP_COLOR = 0x9B30FF  # purple, like the parameter steps of the figures

#: Viewers served by :func:`play`, kept alive until :func:`serve_forever` or :func:`close`.
_LIVE: list[meshcat.Visualizer] = []
#: Loads each mesh file once per process: two identical arms parse their meshes once.
_MESH_LOADER = coal.CachedMeshLoader()


class Playback(NamedTuple):
    """A run drawn in a meshcat viewer and its animation."""

    animation: Animation
    frame_rate: float  # [frames/s]
    duration: float  # [s] time of the last frame, in the run's and the viewer's clock
    force_scale: float  # [N/m] the force arrow is |F| / force_scale long


class _PartedMeshcatVisualizer(MeshcatVisualizer):
    """Pinocchio's MeshcatVisualizer, sending a COLLADA file that places several meshes in parts.

    meshcat's viewer merges the meshes of one COLLADA file into one geometry whose material
    list holds each mesh's material; a mesh with several materials puts a list in that list,
    and three.js draws none of its triangles (UR5's joint housings, parts of Panda's links).
    Sent as one document per mesh (under ``NODE/part_K``), every mesh keeps its materials.
    """

    def loadViewerGeometryObject(
        self,
        geometry_object: pin.GeometryObject,
        geometry_type: pin.GeometryType,
        color: np.ndarray | list[float] | None = None,
    ) -> None:
        mesh_path = geometry_object.meshPath
        parts = _collada_parts(mesh_path) if mesh_path.lower().endswith(".dae") else ()
        if len(parts) < 2:
            super().loadViewerGeometryObject(geometry_object, geometry_type, color)
            return
        node = self.viewer[self.getViewerNodeName(geometry_object, geometry_type)]
        whole = DaeMeshGeometry(mesh_path)  # reads the file's textures, if any
        for index, document in enumerate(parts):
            part = copy.copy(whole)
            part.uuid = str(uuid.uuid1())  # three.js tells objects apart by their uuid
            part.dae_raw = document
            part.path = node[f"part_{index}"].path
            node.window.send(part)


@functools.lru_cache(maxsize=32)
def _collada_parts(path: str) -> tuple[str, ...]:
    """The COLLADA file at ``path`` as one document per mesh it places.

    Each document keeps the file's scene, nodes and materials, but only one
    ``instance_geometry`` and the geometry it refers to. A file that does not parse, or
    places a geometry it does not hold, gives ``()`` and is sent whole.
    """
    try:
        root = ElementTree.parse(path).getroot()
    except (OSError, ElementTree.ParseError):
        return ()
    # Plain tag names and one default namespace: three.js' ColladaLoader finds elements by
    # their written name, which ElementTree would otherwise prefix (ns0:COLLADA).
    for element in root.iter():
        element.tag = element.tag.rpartition("}")[2]
    root.set("xmlns", _COLLADA_NAMESPACE)
    library = root.find("library_geometries")
    if library is None:
        return ()
    geometries = {geometry.get("id"): geometry for geometry in library}
    index = list(root).index(library)
    root.remove(library)  # copied once per part below without its (large) geometries
    count = sum(1 for _ in root.iter("instance_geometry"))
    parts = []
    for keep in range(count):
        document = copy.deepcopy(root)
        placed = [
            (parent, child)
            for parent in document.iter()
            for child in parent
            if child.tag == "instance_geometry"
        ]
        for number, (parent, child) in enumerate(placed):
            if number != keep:
                parent.remove(child)
        geometry = geometries.get(placed[keep][1].get("url", "").removeprefix("#"))
        if geometry is None:
            return ()
        kept = ElementTree.Element("library_geometries", library.attrib)
        kept.append(geometry)
        document.insert(index, kept)
        parts.append(ElementTree.tostring(document, encoding="unicode"))
    return tuple(parts)


class UrdfVisual:
    """One URDF's visual geometry, drawn by Pinocchio's MeshcatVisualizer under ``node``.

    COLLADA meshes go in parts, see :class:`_PartedMeshcatVisualizer`.

    The URDF is parsed on its own (fixed root), so its geometry is placed in the frame of
    ``node``; the caller places ``node`` in the world (an arm's base, the carried object).
    Meshes resolve against the description's ``package_dirs``. The model is the one the
    system uses: with locked joints (Panda's fingers) the links past them ride on the
    joint before, where the lock holds them. ``opacity`` scales the URDF colours' alpha
    (of primitives, STL and OBJ meshes; a COLLADA file keeps its own materials). Two arms
    of one robot draw it once: one arm with ``moving_only`` (its own links), the other
    with ``omit``, the names of the first's (:attr:`moving_names`).
    """

    def __init__(
        self,
        vis: meshcat.Visualizer,
        description: RobotDescription,
        node: str,
        *,
        opacity: float = 1.0,
        moving_only: bool = False,
        omit: Collection[str] = (),
    ) -> None:
        model = load_model(description)
        try:
            geometry = pin.buildGeomFromUrdf(
                model,
                str(description.urdf_path),
                _VISUAL,
                package_dirs=[str(folder) for folder in description.package_dirs],
                mesh_loader=_MESH_LOADER,
            )
        except (RuntimeError, ValueError) as error:
            first_line = (str(error).strip().splitlines() or ["no message"])[0]
            raise UrdfError(
                f"visual geometry of URDF '{description.urdf_path}' does not load: {first_line}"
            ) from error
        dropped = [
            item.name
            for item in geometry.geometryObjects
            if item.name in omit or (moving_only and item.parentJoint == 0)
        ]
        for name in dropped:
            geometry.removeGeometryObject(name)
        for item in geometry.geometryObjects:
            item.meshColor = np.append(item.meshColor[:3], item.meshColor[3] * opacity)
        self.viewer = _PartedMeshcatVisualizer(model, None, geometry)
        self.viewer.initViewer(viewer=vis)
        self.viewer.loadViewerModel(rootNodeName=node)
        self.viewer.display(pin.neutral(model))
        self._moving = [
            (index, self.viewer.getViewerNodeName(item, _VISUAL))
            for index, item in enumerate(geometry.geometryObjects)
            if item.parentJoint > 0
        ]

    @property
    def moving_names(self) -> tuple[str, ...]:
        """Names of the geometries that move with the joints."""
        return tuple(self.viewer.visual_model.geometryObjects[i].name for i, _ in self._moving)

    def keyframe(self, frame: AnimationFrameVisualizer, q: np.ndarray) -> None:
        """Key the placement of every geometry that moves with the joints at ``q``."""
        viewer = self.viewer
        pin.forwardKinematics(viewer.model, viewer.data, q)
        pin.updateGeometryPlacements(
            viewer.model, viewer.data, viewer.visual_model, viewer.visual_data
        )
        for index, name in self._moving:
            # Only position and orientation are keyed; a mesh's scale stays as displayed.
            _key_placement(frame[name], viewer.visual_data.oMg[index])


def _arm_visuals(vis: meshcat.Visualizer, system: TwoArmSystem) -> dict[str, UrdfVisual]:
    """Both arms' visuals; two arms of one robot draw it once (the follower its own links,
    the leader the rest)."""
    one_robot = system.spec is not None and system.spec.robot is not None
    descriptions = system.descriptions
    if not one_robot:  # the leader first: the follower's meshes are copies of its own
        leader = UrdfVisual(vis, descriptions["leader"], f"{ROOT}/leader")
        follower = UrdfVisual(vis, descriptions["follower"], f"{ROOT}/follower")
        return {"leader": leader, "follower": follower}
    follower = UrdfVisual(vis, descriptions["follower"], f"{ROOT}/follower", moving_only=True)
    leader = UrdfVisual(vis, descriptions["leader"], f"{ROOT}/leader", omit=follower.moving_names)
    return {"leader": leader, "follower": follower}


def _key_placement(frame: AnimationFrameVisualizer, placement: pin.SE3) -> None:
    """Key a node's position and orientation (meshcat's ``set_transform``, its quaternion
    taken from Pinocchio instead of an eigen-decomposition per key)."""
    x, y, z, w = pin.Quaternion(placement.rotation).coeffs()
    frame.set_property("position", "vector3", [float(v) for v in placement.translation])
    frame.set_property("quaternion", "quaternion", [float(x), float(y), float(z), float(w)])


def play(
    run_folder: str | Path,
    *,
    html: str | Path | None = None,
    open_server: bool = True,
    realtime: bool = True,
    force_scale: float | None = None,
) -> str | Path:
    """Play a run folder in meshcat; return the HTML file written, or the viewer's URL.

    With ``html``, one self-contained file holding the whole animation is written (it opens
    offline; no server is started) and its path returned. Without, a meshcat server is
    started on localhost, its URL printed and returned; it lives until :func:`serve_forever`
    sees Ctrl-C (or :func:`close`), and ``open_server`` opens it in the default web browser.
    Both pages show the same legend. ``realtime`` starts the animation at 1x speed when the
    page loads; with ``False`` it waits for the play button of the viewer's Animations panel
    (which also pauses, resets and scrubs; meshcat's time slider acts once the animation has
    been played). ``force_scale`` [N/m] fixes the force arrow's scale, chosen from the run
    if ``None``. Meshes shared by identical arms are sent once (:class:`SharedMeshes`).

    A diverged run plays up to its divergence (the title says when). A folder that holds
    no complete run raises :class:`RunFolderError`;
    an ``html`` path that cannot be written, :class:`OutputError`, before anything is drawn.
    """
    record = load_run(run_folder, allow_diverged=True)
    target = None if html is None else _html_target(Path(html))
    system = run_system(record)
    _signals(record, system)  # refuse a partial run before starting a server
    options = {"realtime": realtime, "force_scale": force_scale}
    if target is not None:
        scene = RecordedScene()
        _draw_scene(meshcat.Visualizer(window=SharedMeshes(scene.store)), record, system, **options)
        write_text(target, scene.html(_title(record)))
        return target
    server = start_viewer()
    try:
        window = SharedMeshes(server_delivery(server.window))
        playback = _draw_scene(meshcat.Visualizer(window=window), record, system, **options)
    except BaseException:
        stop_viewer(server)
        raise
    _LIVE.append(server)
    url = server.url()
    print(
        f"meshcat viewer of '{record.folder}' at {url} (force arrow:"
        f" {playback.force_scale:g} N per m); Ctrl-C stops it",
        flush=True,
    )
    if open_server:
        webbrowser.open(url, new=2)
    return url


def run_system(record: RunRecord) -> TwoArmSystem:
    """The two-arm system of a run folder, from its recorded description."""
    try:
        return record.system_spec.build()
    except CoopCtrlError as error:
        raise RunFolderError(
            f"the system of the run in '{record.folder}' cannot be built: {error}"
        ) from None


def _draw_scene(
    vis: meshcat.Visualizer,
    record: RunRecord,
    system: TwoArmSystem,
    *,
    realtime: bool,
    force_scale: float | None,
) -> Playback:
    """The page script first (it handles what follows), the run and its animation, the legend."""
    root = vis[ROOT]
    root.window.send(page_script_command(root.path.lower()))
    playback = draw_run(vis, record, system, force_scale=force_scale)
    vis.set_animation(playback.animation, play=realtime, repetitions=1)
    end = playback.duration  # markers the played span shows, no others
    pulses = [w for w in record.info.get("disturbance_windows") or () if w[0] < end]
    steps = [t for t in record.info.get("parameter_change_times") or () if t <= end]
    markers = [
        *(["red sphere: disturbance"] if pulses else []),
        *(["purple sphere: parameter step"] if steps else []),
    ]
    lines = [
        f"{playback.duration:.2f} s of the run",
        f"green arrow: sensor force on the object, {playback.force_scale:g} N per m",
        "dark grey line: desired path \N{MIDDLE DOT} blue line: actual path of the object",
        *([" \N{MIDDLE DOT} ".join(markers)] if markers else []),
    ]
    root.window.send(legend_command(root.path.lower(), _title(record), lines))
    return playback


def _title(record: RunRecord) -> str:
    title = f"{record.info['scenario'].get('name', 'run')} / {record.info.get('controller', '?')}"
    diverged_at = record.info.get("diverged_at_s")
    return title if diverged_at is None else f"{title} (diverged at t = {diverged_at:.3f} s)"


def arm_page(arm: str | Path, html: str | Path, q: np.ndarray | None = None) -> Path:
    """Write an offline page that shows one arm (a name or URDF, as :func:`build_system`).

    The arm stands at its base at ``q`` (one value per joint), by default its IK seed
    (:data:`coopctrl.arms.ARMS`) or else its neutral posture; the legend names it.
    """
    target = _html_target(Path(html))
    description = resolve(arm)
    scene = RecordedScene()
    vis = meshcat.Visualizer(window=SharedMeshes(scene.store))
    root = vis[ROOT]
    root.window.send(page_script_command(root.path.lower()))
    drawn = UrdfVisual(vis, description, f"{ROOT}/arm")
    model, viewer = drawn.viewer.model, drawn.viewer
    spec = ARMS.get(str(arm))
    if q is None and spec is not None and spec.ik_seed is not None:
        q = np.array(spec.ik_seed)
    q = pin.neutral(model) if q is None else configuration(model, q)
    viewer.display(q)
    # Seen from ahead and to the right (the arms face +x), the whole of every mesh in view.
    _place_scene(vis, _mesh_corners(viewer), np.array([0.0, 0.0, 1.0]), np.array([1.0, -1.0]))
    title = spec.name if spec is not None else description.urdf_path.stem
    lines = [f"{model.nv} joints, tool frame {description.tool_frame or '(none named)'}"]
    root.window.send(legend_command(root.path.lower(), title, lines))
    write_text(target, scene.html(title))
    return target


def _html_target(path: Path) -> Path:
    """``--html FILE``: refuse a folder, a path under a file or an unwritable folder first."""
    if path.is_dir():
        raise OutputError(f"--html '{path}' is a folder; give a file name", value=str(path))
    ensure_writable(path.parent)
    return path


def _mesh_corners(viewer: MeshcatVisualizer) -> np.ndarray:
    """The world corners of each visual geometry's bounding box, as displayed, and the origin."""
    corners = [np.zeros(3)]
    signs = np.array([[sx, sy, sz] for sx in (0, 1) for sy in (0, 1) for sz in (0, 1)])
    for item, placement in zip(
        viewer.visual_model.geometryObjects, viewer.visual_data.oMg, strict=True
    ):
        item.geometry.computeLocalAABB()
        low, high = item.geometry.aabb_local.min_, item.geometry.aabb_local.max_
        corners.extend(placement.act(low + sign * (high - low)) for sign in signs)
    return np.array(corners)


def serve_forever() -> None:
    """Keep the viewers started by :func:`play` served until Ctrl-C, then stop them.

    SIGTERM stops them too: meshcat's servers run in their own session and would
    otherwise outlive a terminated process.
    """
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if in_main_thread else None
    try:
        while _LIVE and all(vis.window.server_proc.poll() is None for vis in _LIVE):
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)
        close()


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def close() -> None:
    """Stop every meshcat server started by :func:`play`."""
    while _LIVE:
        stop_viewer(_LIVE.pop())


def draw_run(
    vis: meshcat.Visualizer,
    record: RunRecord,
    system: TwoArmSystem,
    *,
    force_scale: float | None = None,
    frame_rate: float = FRAME_RATE,
) -> Playback:
    """Draw ``record`` (a run of ``system``) into ``vis`` and build its animation.

    Drawn: both arms and the object (translucent) from their URDFs; the sensor force F_a
    that the follower applies to the object, as an arrow ending at the follower's tool,
    |F| / ``force_scale`` long and drawn over the rest; the desired (grey) and actual
    (blue) path of the object's centre, in 3-D for the spatial task; a red sphere around
    the base of an arm while a disturbance acts on it and a purple sphere above the object
    for :data:`STEP_MARKER_HOLD` after a parameter step.
    """
    signals = _signals(record, system)
    t = signals["t"]
    # Keys every 1 / frame_rate from t = 0 and one at the last sample, each showing the last
    # control period that started at or before its time: the viewer's clock is the run's.
    frame_times = np.append(np.arange(np.ceil(t[-1] * frame_rate - 1e-9)) / frame_rate, t[-1])
    rows = np.clip(np.searchsorted(t, frame_times + 1e-9, side="right") - 1, 0, len(t) - 1)
    animation = Animation(default_framerate=frame_rate)
    # meshcat's keys count frames; three.js divides them by the clip's rate into seconds.
    frames = [animation.at_frame(vis, float(time * frame_rate)) for time in frame_times]

    leader, follower = system.leader, system.follower
    arms = _arm_visuals(vis, system)
    for role, placement in system.base_placements.items():
        vis[f"{ROOT}/{role}"].set_transform(placement.homogeneous)
    carried = UrdfVisual(
        vis, system.descriptions["object"], f"{ROOT}/object", opacity=_OBJECT_OPACITY
    )
    object_name = leader.model.frames[system.object_frame_id].name
    object_model = carried.viewer.model
    root_in_object = object_model.frames[object_model.getFrameId(object_name)].placement.inverse()

    objects, tools, joints = [], [], []
    for frame, row in zip(frames, rows, strict=True):
        q_b, q_a = signals["q_leader"][row], signals["q_follower"][row]
        arms["leader"].keyframe(frame, q_b)
        arms["follower"].keyframe(frame, q_a)
        pin.forwardKinematics(leader.model, leader.data, q_b)
        pin.forwardKinematics(follower.model, follower.data, q_a)
        objects.append(
            pin.updateFramePlacement(leader.model, leader.data, system.object_frame_id).copy()
        )
        tools.append(
            pin.updateFramePlacement(
                follower.model, follower.data, follower.tool_frame_id
            ).translation.copy()
        )
        for arm in (leader, follower):
            joints.extend(arm.data.oMi[j].translation.copy() for j in range(1, arm.model.njoints))
        _key_placement(frame[f"{ROOT}/object"], objects[-1] * root_in_object)

    centres = np.array([placement.translation for placement in objects])
    bases = np.array([placement.translation for placement in system.base_placements.values()])
    scene_points = np.vstack([np.array(joints), centres, np.array(tools), bases])
    forces = _forces(signals["wrench"][rows], system)
    if force_scale is None:
        windows = [(start, end) for start, end, _ in record.info.get("disturbance_windows", [])]
        quiet = ~_active(frame_times, windows)
        force_scale = _force_scale(forces[quiet] if quiet.any() else forces, scene_points)
    up = _up(system.gravity)
    _draw_paths(vis, system, signals)
    _draw_force(vis, frames, np.array(tools), forces, force_scale)
    _draw_markers(vis, frames, frame_times, record, system, centres + _MARKER_LIFT * up)
    _place_scene(vis, scene_points, up)
    return Playback(animation, frame_rate, float(frame_times[-1]), float(force_scale))


def _signals(record: RunRecord, system: TwoArmSystem) -> dict[str, np.ndarray]:
    """The signals playback needs, with the shapes ``system`` gives them, or an error."""
    where = f"the run in '{record.folder}'"
    if not record.has_trajectory:
        raise RunFolderError(f"{where} was written without its trajectory; nothing to play")
    missing = [name for name in _SIGNALS if name not in record.signals]
    if missing:
        raise RunFolderError(
            f"{where} has no signal {', '.join(missing)} to play"
            " (expected a trajectory.npz written by `coopctrl run`)"
        )
    signals = record.signals
    rows = len(signals["t"])
    if rows == 0:
        raise RunFolderError(f"{where} holds no samples; nothing to play")
    widths = {
        "q_leader": system.leader.nv,
        "q_follower": system.follower.nv,
        "wrench": system.task.dim,
        "object_pose": system.task.dim,
        "object_pose_desired": system.task.dim,
    }
    if signals["t"].shape != (rows,) or np.any(np.diff(signals["t"]) < 0):
        raise RunFolderError(f"{where}: its times t are not one increasing column")
    for name, width in widths.items():
        if signals[name].shape != (rows, width):
            raise RunFolderError(
                f"{where}: signal {name} has shape {signals[name].shape}, expected"
                f" ({rows}, {width}) for its arms",
                value=name,
            )
    return signals


def start_viewer() -> meshcat.Visualizer:
    """A meshcat viewer served on loopback only (:mod:`coopctrl.meshcat_server`).

    The server runs in its own session (Ctrl-C in a terminal reaches this process only,
    which stops it) and ends by itself when this process does.
    """
    with tempfile.TemporaryFile() as errors:
        process = subprocess.Popen(
            [sys.executable, "-u", "-m", "coopctrl.meshcat_server"],
            stdout=subprocess.PIPE,
            stderr=errors,
            start_new_session=True,
        )
        urls = {}
        while len(urls) < 2:
            line = process.stdout.readline().decode(errors="replace").strip()
            if not line and process.poll() is not None:
                errors.seek(0)
                lines = errors.read().decode(errors="replace").strip().splitlines()
                raise ViewerError(
                    f"the meshcat server stopped at its start (status {process.returncode}):"
                    f" {lines[-1] if lines else 'no message'}"
                )
            name, sep, value = line.partition("=")
            if sep and name in ("zmq_url", "web_url"):
                urls[name] = value
    atexit.register(_kill, process)
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat's URL banner is muted
        window = meshcat.visualizer.ViewerWindow(urls["zmq_url"], False, [])
    window.server_proc = process
    vis = meshcat.Visualizer(window=window)
    vis.delete()
    return vis


def _kill(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.kill()
        process.wait()


def stop_viewer(vis: meshcat.Visualizer) -> None:
    """Stop a viewer of :func:`start_viewer`: its socket and its server process."""
    vis.window.zmq_socket.close(linger=0)
    process = vis.window.server_proc
    if process is not None:
        _kill(process)
        if process.stdout is not None:
            process.stdout.close()


def _up(gravity: np.ndarray) -> np.ndarray:
    """Unit vector against gravity (world z without gravity): drawn up in the viewer."""
    norm = np.linalg.norm(gravity)
    return -gravity / norm if norm > 0 else np.array([0.0, 0.0, 1.0])


def _task_points(pose: np.ndarray, centres: np.ndarray, labels: tuple[str, ...]) -> np.ndarray:
    """Points whose coordinates named in ``labels`` (x, y, z) come from ``pose``.

    The others come from ``centres`` (for the planar task, z stays the object's).
    """
    points = centres.copy()
    for index, label in enumerate(labels):
        if label in _AXES:
            points[:, _AXES[label]] = pose[:, index]
    return points


def _forces(wrench: np.ndarray, system: TwoArmSystem) -> np.ndarray:
    """The force part of sensor wrenches (world axes [N]), by the task's wrench labels."""
    forces = np.zeros((len(wrench), 3))
    for index, label in enumerate(system.task.wrench_labels):
        if label.startswith("F_") and label[2:] in _AXES:
            forces[:, _AXES[label[2:]]] = wrench[:, index]
    return forces


def _force_scale(forces: np.ndarray, points: np.ndarray) -> float:
    """A round scale [N/m] (1, 2 or 5 times a power of ten) for the force arrow.

    The typical force, the median |F| over ``forces`` (the frames outside disturbances),
    then spans :data:`ARROW_FRACTION` of the scene's size at most; a peak (a disturbance,
    an impact, the start) is drawn longer instead of shrinking the rest.
    """
    typical = float(np.median(np.linalg.norm(forces, axis=1)))
    size = float(np.max(np.ptp(points, axis=0)))
    if not typical > 0 or not size > 0:
        return 1.0
    wanted = typical / (ARROW_FRACTION * size)
    decade = 10.0 ** np.floor(np.log10(wanted))
    return float(next(step * decade for step in (1, 2, 5, 10) if step * decade >= wanted))


def _draw_paths(
    vis: meshcat.Visualizer, system: TwoArmSystem, signals: dict[str, np.ndarray]
) -> None:
    """The desired and actual path of the object's centre, as lines in the world."""
    stride = max(1, int(np.ceil(len(signals["t"]) / MAX_PATH_POINTS)))
    rows = np.unique(np.append(np.arange(0, len(signals["t"]), stride), len(signals["t"]) - 1))
    leader = system.leader
    centres = []
    for row in rows:
        pin.forwardKinematics(leader.model, leader.data, signals["q_leader"][row])
        centres.append(
            pin.updateFramePlacement(
                leader.model, leader.data, system.object_frame_id
            ).translation.copy()
        )
    centres = np.array(centres)
    labels = system.task.pose_labels
    for name, pose, color in (
        ("desired", "object_pose_desired", _DESIRED_COLOR),
        ("actual", "object_pose", _ACTUAL_COLOR),
    ):
        points = _task_points(signals[pose][rows], centres, labels)
        vis[f"{ROOT}/paths/{name}"].set_object(
            mg.Line(
                mg.PointsGeometry(points.T.astype(np.float32)),
                mg.LineBasicMaterial(color=color, linewidth=2.0),
            )
        )


def _draw_force(
    vis: meshcat.Visualizer,
    frames: list[AnimationFrameVisualizer],
    tips: np.ndarray,
    forces: np.ndarray,
    force_scale: float,
) -> None:
    """An arrow along each force, ending at its point of application (the follower's tool).

    The arrow node's y axis (three.js' cylinder axis) points along F; the shaft is a unit
    cylinder scaled to length, the cone keeps its size unless the arrow is shorter.
    """
    head_length, head_radius = _ARROW_HEAD
    # Drawn over everything else: a spatial follower's wrist lies along its squeeze force.
    material = mg.MeshPhongMaterial(color=_FORCE_COLOR, opacity=0.9, depthTest=False)
    node = f"{ROOT}/wrench"
    vis[f"{node}/shaft/body"].set_object(mg.Cylinder(1.0, _ARROW_SHAFT_RADIUS), material)
    vis[f"{node}/shaft/body"].set_transform(mtf.translation_matrix([0.0, 0.5, 0.0]))
    vis[f"{node}/head/body"].set_object(
        mg.Cylinder(head_length, radiusTop=0.0, radiusBottom=head_radius), material
    )
    vis[f"{node}/head/body"].set_transform(mtf.translation_matrix([0.0, -head_length / 2, 0.0]))
    for frame, tip, force in zip(frames, tips, forces, strict=True):
        length = float(np.linalg.norm(force)) / force_scale  # [m]
        visible = length > 1e-6
        frame[node].set_property("visible", "boolean", visible)
        if not visible:
            continue
        direction = force / np.linalg.norm(force)
        rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), direction)
        _key_placement(frame[node], pin.SE3(rotation.matrix(), tip - length * direction))
        head = min(1.0, length / head_length)
        frame[f"{node}/head"].set_property("position", "vector3", [0.0, length, 0.0])
        frame[f"{node}/head"].set_property("scale", "vector3", [head, head, head])
        shaft = max(length - head * head_length, 1e-6)
        frame[f"{node}/shaft"].set_property("scale", "vector3", [1.0, shaft, 1.0])


def _draw_markers(
    vis: meshcat.Visualizer,
    frames: list[AnimationFrameVisualizer],
    frame_times: np.ndarray,
    record: RunRecord,
    system: TwoArmSystem,
    above_object: np.ndarray,
) -> None:
    """Spheres shown only while a disturbance acts on an arm or a parameter step is new."""
    windows = record.info.get("disturbance_windows", [])
    for role in ("leader", "follower"):
        spans = [(start, end) for start, end, arm in windows if arm == role]
        if not spans:
            continue
        node = f"{ROOT}/markers/disturbance_{role}"
        vis[node].set_object(
            mg.Sphere(_DISTURBANCE_RADIUS),
            mg.MeshPhongMaterial(color=_DISTURBANCE_COLOR, opacity=0.6),
        )
        vis[node].set_transform(system.base_placements[role].homogeneous)
        _key_visibility(vis, frames, node, _active(frame_times, spans))
    steps = record.info.get("parameter_change_times", [])
    if steps:
        node = f"{ROOT}/markers/parameter_step"
        vis[node].set_object(mg.Sphere(_STEP_RADIUS), mg.MeshPhongMaterial(color=_STEP_COLOR))
        spans = [(t, t + STEP_MARKER_HOLD) for t in steps]
        _key_visibility(vis, frames, node, _active(frame_times, spans))
        for frame, point in zip(frames, above_object, strict=True):
            frame[node].set_property("position", "vector3", [float(x) for x in point])


def _active(times: np.ndarray, spans: list[tuple[float, float]]) -> np.ndarray:
    return np.array([any(start <= t < end for start, end in spans) for t in times])


def _key_visibility(
    vis: meshcat.Visualizer,
    frames: list[AnimationFrameVisualizer],
    node: str,
    visible: np.ndarray,
) -> None:
    vis[node].set_property("visible", bool(visible[0]))
    for frame, shown in zip(frames, visible, strict=True):
        frame[node].set_property("visible", "boolean", bool(shown))


def _place_scene(
    vis: meshcat.Visualizer,
    points: np.ndarray,
    up: np.ndarray,
    view: np.ndarray | None = None,
) -> None:
    """Turn the world so that ``up`` is the viewer's z, centre it, and aim the camera.

    The camera orbits meshcat's origin, so the scene's bounding box is centred there; the
    camera looks from the horizontal direction ``view`` (in the world turned up), by
    default across the box's thinner horizontal axis, from far enough to see it all.
    """
    rotation = pin.Quaternion.FromTwoVectors(up, np.array([0.0, 0.0, 1.0])).matrix()
    turned = points @ rotation.T
    low, high = turned.min(axis=0), turned.max(axis=0)
    centre = (low + high) / 2
    vis[ROOT].set_transform(pin.SE3(rotation, -centre).homogeneous)
    vis["/Grid"].set_transform(mtf.translation_matrix([0.0, 0.0, low[2] - centre[2]]))
    vis["/Axes"].set_property("visible", False)
    # A light background, so that the grey and blue paths and the blue object stand out.
    vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
    vis["/Background"].set_property("bottom_color", [0.78, 0.8, 0.84])
    half = np.maximum((high - low) / 2, 0.25)  # [m] a point-like scene still gets a view
    if view is None:
        view = -np.eye(3)[0 if half[0] < half[1] else 1]
    horizontal = np.array([view[0], view[1], 0.0]) / np.hypot(view[0], view[1])
    towards_camera = np.cos(_CAMERA_ELEVATION) * horizontal
    towards_camera[2] = np.sin(_CAMERA_ELEVATION)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    offset = _camera_distance(corners * half, towards_camera) * towards_camera
    # The camera sits in meshcat's y-up "rotated" frame: (x, y, z) there is (x, -z, y).
    camera = [float(offset[0]), float(offset[2]), float(-offset[1])]
    vis["/Cameras/default/rotated/<object>"].set_property("position", camera)


def _camera_distance(corners: np.ndarray, towards_camera: np.ndarray) -> float:
    """Distance [m] along ``towards_camera`` from which the camera sees every corner.

    The camera is a pinhole looking at the origin, with meshcat's field of view, an aspect
    of at least :data:`_CAMERA_ASPECT` and :data:`_CAMERA_MARGIN` to spare.
    """
    forward = -towards_camera
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    upward = np.cross(right, forward)
    half_view = np.tan(np.radians(_CAMERA_FOV) / 2)
    distance = float(np.max(np.linalg.norm(corners, axis=1)))
    while True:
        relative = corners - distance * towards_camera
        depth = relative @ forward
        if np.all(depth > 0):
            across = np.abs(relative @ right) / (depth * half_view * _CAMERA_ASPECT)
            along = np.abs(relative @ upward) / (depth * half_view)
            if max(across.max(), along.max()) * _CAMERA_MARGIN <= 1.0:
                return distance
        distance *= 1.05
