"""Where robot descriptions come from: URDF files shipped in ``urdf/`` or example-robot-data.

Named arms (:data:`coopctrl.arms.ARMS`) resolve to their example-robot-data URDF with
every joint but the arm's locked.

example-robot-data's PyPI wheel ships its URDFs and meshes under the cmeel prefix
(``share/example-robot-data/robots``) but no Python loader, so the files are found through
the installed distribution's metadata.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.metadata
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .arms import ARMS, DUAL_ARM_ROBOTS, ArmSpec
from .errors import (
    DimensionError,
    FrameNotFoundError,
    ModelError,
    RobotNotFoundError,
    UrdfError,
)


def _urdf_dir() -> Path:
    """``urdf/`` inside an installed wheel, else the checkout's top-level ``urdf/``."""
    package = Path(__file__).resolve().parent
    inside = package / "urdf"
    return inside if inside.is_dir() else package.parent / "urdf"


#: Folder of the URDFs shipped with coopctrl (the paper's planar arm and object).
URDF_DIR = _urdf_dir()


@dataclass(frozen=True)
class RobotDescription:
    """A URDF file, the folder its ``package://`` meshes resolve against, and a tool frame.

    ``locked_joints`` are held fixed (Pinocchio's reduced model) at ``posture`` (name ->
    value), or at their neutral value when ``posture`` leaves them out. ``name`` is the
    registry name (:data:`coopctrl.arms.ARMS`) the description came from, if any.
    """

    urdf_path: Path
    package_dirs: tuple[Path, ...]
    tool_frame: str | None = None
    locked_joints: tuple[str, ...] = ()
    posture: tuple[tuple[str, float], ...] = ()
    name: str | None = None

    def __repr__(self) -> str:
        what = self.name or self.urdf_path.name
        count = len(self.locked_joints)
        locked = f", locks {count} joint{'s' * (count != 1)}" if count else ""
        return f"RobotDescription({what!r}, tool {self.tool_frame}{locked})"


def shipped_urdf(name: str) -> Path:
    """Path of a URDF shipped in coopctrl's ``urdf/`` folder, e.g. ``planar_3dof``."""
    path = URDF_DIR / f"{name}.urdf"
    if not path.is_file():
        known = sorted(p.stem for p in URDF_DIR.glob("*.urdf"))
        raise UrdfError(f"no shipped URDF named '{name}'; shipped: {', '.join(known)}")
    return path


@functools.cache
def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data distribution (looked up
    once a process: its file list has some 4,000 entries)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as error:
        raise RobotNotFoundError(
            "example-robot-data is not installed; `pip install example-robot-data`"
        ) from error
    for file in dist.files or ():
        parts = Path(str(file)).parts
        if "example-robot-data" in parts and "robots" in parts:
            index = parts.index("robots")
            return Path(str(dist.locate_file(Path(*parts[: index + 1]))))
    raise RobotNotFoundError("example-robot-data is installed but ships no robots folder")


def _package_dirs(urdf: Path) -> tuple[Path, ...]:
    """Where the ``package://`` meshes of a user's URDF are looked for (playback only).

    The URDF's folder and its two parents (``PKG/urdf/x.urdf`` resolves ``package://PKG``),
    the folders of ``ROS_PACKAGE_PATH``, and example-robot-data's, if installed.
    """
    folders = [urdf.parent, urdf.parent.parent, urdf.parent.parent.parent]
    folders += [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    try:
        robots = example_robot_data_dir()
        folders += [robots, robots.parent, robots.parent.parent]
    except RobotNotFoundError:
        pass
    return tuple(dict.fromkeys(folders))


#: How a run folder names a URDF file of example-robot-data: this prefix, then its path
#: below the ``robots`` folder, so that it resolves on any machine that has the package.
EXAMPLE_ROBOT_DATA = "example-robot-data:"


def portable_spec(path: str | Path) -> str | None:
    """A name that resolves to the URDF file ``path`` on any machine, or None.

    A shipped URDF by its name (``planar_3dof``); a file of example-robot-data as
    ``example-robot-data:ur_description/urdf/ur5_robot.urdf``.
    """
    path = Path(path).resolve()
    if path.parent == URDF_DIR.resolve() and path.suffix == ".urdf":
        return path.stem
    try:
        relative = path.relative_to(example_robot_data_dir().resolve())
    except (ValueError, RobotNotFoundError):
        return None
    return f"{EXAMPLE_ROBOT_DATA}{relative.as_posix()}"


def resolve(spec: str | Path) -> RobotDescription:
    """Turn a user's robot spec into a :class:`RobotDescription`.

    ``spec`` is a path to a URDF file, the name of a shipped URDF (``planar_3dof``,
    ``object``), the name of an example-robot-data arm (:data:`coopctrl.arms.ARMS`:
    ``ur5``, ``panda``, ``baxter_left``, ...) or ``example-robot-data:PATH``, a file below
    example-robot-data's ``robots`` folder (:func:`portable_spec`).
    """
    text = str(spec)
    if text.startswith(EXAMPLE_ROBOT_DATA):
        robots = example_robot_data_dir()
        path = robots / text[len(EXAMPLE_ROBOT_DATA) :]
        if not path.is_file():
            raise RobotNotFoundError(f"example-robot-data has no file '{path.relative_to(robots)}'")
        return RobotDescription(path, (robots, robots.parent, robots.parent.parent))
    path = Path(text).expanduser()
    if text.endswith(".urdf") or path.is_file():
        if not path.is_file():
            raise UrdfError(
                f"URDF file '{text}' does not exist (relative paths are taken from the"
                f" current folder {Path.cwd()}, or from a scenario file's folder)"
            )
        return RobotDescription(path.resolve(), _package_dirs(path.resolve()))
    if (URDF_DIR / f"{text}.urdf").is_file():
        return RobotDescription(shipped_urdf(text), (URDF_DIR,))
    if text in ARMS:
        return _arm_description(ARMS[text])
    shipped = sorted(p.stem for p in URDF_DIR.glob("*.urdf"))
    raise RobotNotFoundError(
        f"robot '{text}' is neither a URDF file, a shipped URDF ({', '.join(shipped)}) "
        f"nor an example-robot-data arm ({', '.join(ARMS)}; `coopctrl arms` lists them)"
    )


def _arm_description(spec: ArmSpec) -> RobotDescription:
    """The description of a named arm: its URDF, every joint but the arm's locked."""
    robots = example_robot_data_dir()
    urdf = robots / spec.urdf
    if not urdf.is_file():
        raise RobotNotFoundError(f"example-robot-data has no file {spec.urdf} for '{spec.name}'")
    movable = _movable_joints(str(urdf))
    missing = [joint for joint in spec.joints if joint not in movable]
    if missing:
        raise UrdfError(f"URDF '{urdf}' of arm '{spec.name}' has no joints {missing}")
    locked = tuple(joint for joint in movable if joint not in spec.joints)
    return RobotDescription(
        urdf,
        (robots, robots.parent, robots.parent.parent),
        spec.tool_frame,
        locked,
        spec.posture,
        spec.name,
    )


@functools.lru_cache(maxsize=16)
def _movable_joints(urdf: str) -> tuple[str, ...]:
    """Names of the joints of a URDF that Pinocchio gives a degree of freedom."""
    model = load_model(RobotDescription(Path(urdf), ()))
    return tuple(model.names[index] for index in range(1, model.njoints))


class _Captured:
    text = ""


@contextlib.contextmanager
def _captured_stderr():
    """Collect what C++ code (urdfdom) writes to file descriptor 2 inside the block."""
    captured = _Captured()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            captured.text = sink.read().decode(errors="replace")


def load_model(description: RobotDescription) -> pin.Model:
    """Parse a URDF into a Pinocchio model, re-raising parser errors as :class:`UrdfError`.

    A continuous joint becomes a revolute joint with no position limits, its coordinate
    the angle (:func:`continuous_as_angles`), so every coordinate of q is one joint value.
    """
    model = _parsed(description)
    _rename_shadowed_joint_frames(model)
    model = continuous_as_angles(model)
    if not description.locked_joints:
        return model
    return _locked(model, description)


def _parsed(description: RobotDescription) -> pin.Model:
    """The model Pinocchio's URDF parser makes of ``description`` (continuous joints kept)."""
    try:
        xml = description.urdf_path.read_text()
    except OSError as error:
        raise UrdfError(f"cannot read URDF '{description.urdf_path}': {error}") from error
    with _captured_stderr() as parser_output:
        try:
            model = pin.buildModelFromXML(xml)
        except (RuntimeError, ValueError) as error:
            failure = error
        else:
            failure = None
    # urdfdom explains on stderr; keep its "Error:" lines, in one line.
    reasons = [
        line.split("Error:", 1)[1].strip()
        for line in parser_output.text.splitlines()
        if "Error:" in line
    ]
    if failure is None and any("inertial" in reason.lower() for reason in reasons):
        # urdfdom drops an inertial element it cannot read and parses on: the link would
        # silently lose its mass or inertia (izz="nan" becomes a zero inertia).
        raise UrdfError(
            f"URDF '{description.urdf_path}' has an inertial element the parser cannot read"
            f" ({'; '.join(reasons)}): expected finite numbers for mass and inertia"
        )
    if failure is not None:
        text = str(failure).strip()
        first_line = text.splitlines()[0] if text else "parse error"
        why = f" ({'; '.join(reasons)})" if reasons else ""
        raise UrdfError(
            f"URDF '{description.urdf_path}' does not parse: {first_line}{why}"
        ) from failure
    if parser_output.text.strip():
        sys.stderr.write(parser_output.text)
    return model


#: Pinocchio's continuous joints (q = (cos, sin) of the angle, nq = 2, nv = 1) and the
#: revolute joint about the same axis that takes the angle itself.
_AS_ANGLE = {
    "JointModelRUBX": pin.JointModelRX,
    "JointModelRUBY": pin.JointModelRY,
    "JointModelRUBZ": pin.JointModelRZ,
}


def continuous_joints(model: pin.Model) -> tuple[str, ...]:
    """Names of the continuous joints (nq = 2, nv = 1) of a model as Pinocchio parsed it."""
    return tuple(
        model.names[j]
        for j in range(1, model.njoints)
        if model.joints[j].nq == 2 and model.joints[j].nv == 1
    )


def continuous_as_angles(model: pin.Model) -> pin.Model:
    """``model`` with each continuous joint replaced by a revolute joint about the same axis
    with no position limits (-inf, inf), so that nq = nv and q holds angles.

    The two are the same mechanism: placements, inertias, frames (same indices), effort,
    velocity, friction and damping are kept, so H, C, g, the Jacobians and the regressors
    at angle theta equal the continuous joint's at (cos theta, sin theta). An angle grows
    without wrapping; a run of minutes turns a joint a few times at most, far from where
    a double loses the radian's last digits. A model without continuous joints is
    returned as it is.
    """
    if not continuous_joints(model):
        return model
    new = pin.Model()
    new.name, new.gravity = model.name, model.gravity
    for j in range(1, model.njoints):
        joint = model.joints[j]
        v, q = (
            slice(joint.idx_v, joint.idx_v + joint.nv),
            slice(joint.idx_q, joint.idx_q + joint.nq),
        )
        kind, low, high = joint, model.lowerPositionLimit[q], model.upperPositionLimit[q]
        if joint.nq == 2 and joint.nv == 1:
            kind = _AS_ANGLE.get(
                joint.shortname(), lambda j=joint: pin.JointModelRevoluteUnaligned(j.axis)
            )()
            low, high = np.full(1, -np.inf), np.full(1, np.inf)
        index = new.addJoint(
            model.parents[j], kind, model.jointPlacements[j], model.names[j],
            model.lowerEffortLimit[v], model.upperEffortLimit[v],
            model.lowerVelocityLimit[v], model.upperVelocityLimit[v], low, high,
            model.lowerDryFrictionLimit[v], model.upperDryFrictionLimit[v], model.damping[v],
        )  # fmt: skip
        new.inertias[index] = model.inertias[j]
    for frame in list(model.frames)[1:]:  # the universe frame comes with pin.Model()
        new.addFrame(pin.Frame(frame), False)  # their inertia is in the joints' already
    new.armature = model.armature.copy()
    new.rotorInertia = model.rotorInertia.copy()
    new.rotorGearRatio = model.rotorGearRatio.copy()
    return new


def _rename_shadowed_joint_frames(model: pin.Model) -> None:
    """Rename a fixed joint's frame that has its link's name (z1's gripperStator) NAME_joint.

    Frame names must be unique: Pinocchio finds frames by name when models are joined.
    """
    bodies = {frame.name for frame in model.frames if frame.type == pin.FrameType.BODY}
    for index, frame in enumerate(model.frames):
        if frame.type == pin.FrameType.FIXED_JOINT and frame.name in bodies:
            frame.name = f"{frame.name}_joint"
            model.frames[index] = frame


def _locked(model: pin.Model, description: RobotDescription) -> pin.Model:
    """``model`` reduced by the description's locked joints, held at its posture."""
    missing = [name for name in description.locked_joints if not model.existJointName(name)]
    if missing:
        raise UrdfError(f"URDF '{description.urdf_path}' has no joints {missing} to lock")
    reference = pin.neutral(model)
    for name, value in description.posture:
        if name not in description.locked_joints:
            raise UrdfError(
                f"URDF '{description.urdf_path}': posture names joint '{name}', which is not"
                f" locked (locked: {', '.join(description.locked_joints)})"
            )
        joint = model.joints[model.getJointId(name)]
        if joint.nq != 1:
            raise UrdfError(f"posture of joint '{name}': only one-coordinate joints can be set")
        reference[joint.idx_q] = value
    locked = [model.getJointId(name) for name in description.locked_joints]
    reduced = pin.buildReducedModel(model, locked, reference)
    reduced.name = model.name
    return reduced


#: Configurations sampled to estimate an arm's reach (fixed seed: the table is stable).
REACH_SAMPLES = 4096


class ArmSummary(NamedTuple):
    """What ``coopctrl arms`` lists about a named arm."""

    name: str
    dof: int  # joints the arm moves (nv = nq)
    reach: float  # [m] see arm_summary
    tool_frame: str
    continuous_joints: tuple[str, ...]  # taken as angles (:func:`continuous_as_angles`)


@functools.cache
def arm_summary(name: str) -> ArmSummary:
    """DOF, reach and tool frame of the named arm ``name`` (:data:`coopctrl.arms.ARMS`).

    The reach is the largest distance of the tool frame from the first joint's origin over
    :data:`REACH_SAMPLES` configurations drawn uniformly within the joint limits
    (continuous joints: any angle), so a slight underestimate of the true maximum.
    """
    if name not in ARMS:
        raise RobotNotFoundError(f"no arm named '{name}'; arms: {', '.join(ARMS)}")
    description = resolve(name)
    model = load_model(description)
    data = model.createData()
    tool = model.getFrameId(description.tool_frame)
    rng = np.random.default_rng(0)
    reach = 0.0
    for q in _sampled_configurations(model, REACH_SAMPLES, rng):
        pin.forwardKinematics(model, data, q)
        tip = pin.updateFramePlacement(model, data, tool).translation
        reach = max(reach, float(np.linalg.norm(tip - data.oMi[1].translation)))
    locked = set(description.locked_joints)
    continuous = tuple(n for n in continuous_joints(_parsed(description)) if n not in locked)
    return ArmSummary(name, model.nv, reach, description.tool_frame, continuous)


def _sampled_configurations(model: pin.Model, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` x nq configurations, each joint uniform within its limits (one with no
    limits, a continuous joint's angle: uniform over one turn)."""
    low, high = model.lowerPositionLimit, model.upperPositionLimit
    unlimited = ~(np.isfinite(low) & np.isfinite(high))
    low, high = np.where(unlimited, -np.pi, low), np.where(unlimited, np.pi, high)
    return rng.uniform(low, high, (count, model.nq))


def arms_table() -> str:
    """The named arms as a text table: DOF, reach, tool frame and what each needs."""
    lines = [
        f"{'name':<18}{'DOF':>4}{'reach [m]':>11}  {'tool frame':<27}notes",
    ]
    for name, spec in ARMS.items():
        summary = arm_summary(name)
        notes = [f"one arm of {spec.robot}, the rest locked"] if spec.robot else []
        if spec.held_joints:
            notes.append(f"a leader holds {', '.join(spec.held_joints)}")
        if summary.continuous_joints:
            notes.append(f"continuous joints {', '.join(summary.continuous_joints)} (as angles)")
        row = f"{name:<18}{summary.dof:>4}{summary.reach:>11.2f}  {summary.tool_frame:<27}"
        lines.append((row + "; ".join(notes)).rstrip())
    lines.append(
        f"reach: the tool frame's largest distance from the first joint over {REACH_SAMPLES}"
        " configurations sampled within the joint limits"
    )
    return "\n".join(lines)


def configuration(model: pin.Model, angles: np.ndarray | list[float]) -> np.ndarray:
    """A configuration of ``model`` from one value per joint [rad or m].

    A continuous joint (nq = 2) takes its angle as (cos, sin); the others take it as is.
    """
    angles = np.asarray(angles, dtype=float)
    if angles.shape != (model.nv,):
        raise DimensionError(
            f"'{model.name}' takes {model.nv} joint values, got shape {angles.shape}"
        )
    q = np.empty(model.nq)
    for joint, value in zip(model.joints[1:], angles, strict=True):
        if joint.nq == 2:
            q[joint.idx_q : joint.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            q[joint.idx_q] = value
    return q


def dual_arm(
    robot: str | Path,
    leader: str,
    follower: str,
    *,
    leader_joints: Sequence[str] | None = None,
    follower_joints: Sequence[str] | None = None,
    posture: Mapping[str, float] | None = None,
) -> tuple[RobotDescription, RobotDescription]:
    """The descriptions of two arms of one robot: one URDF, everything else locked.

    ``robot`` is a URDF path or a dual-arm robot of :data:`coopctrl.arms.DUAL_ARM_ROBOTS`
    (``baxter``, ``tiago_dual``). ``leader`` and ``follower`` name an arm of the registry
    (``baxter_left``) or a tool frame of the URDF. An arm named by its tool frame moves
    ``*_joints`` if given, else the movable joints from the root to the tool that the
    other arm's chain does not pass through (a shared torso is locked). Every other
    movable joint is locked at ``posture`` (name -> value [rad or m]), else at neutral.
    """
    urdf, package_dirs = _robot_urdf(robot)
    arms = _named_arms(urdf, str(robot), {"leader": leader, "follower": follower})
    joints = _dual_arm_joints(
        str(robot), arms, {"leader": leader_joints, "follower": follower_joints}
    )
    movable = _movable_joints(str(urdf))
    values = dict(posture or {})
    descriptions = []
    for role in ("leader", "follower"):
        spec, tool, _ = arms[role]
        missing = [joint for joint in joints[role] if joint not in movable]
        if missing:
            raise UrdfError(f"URDF '{urdf}': the {role} arm's joints {missing} are not movable")
        locked = tuple(joint for joint in movable if joint not in joints[role])
        kept = tuple((joint, values[joint]) for joint in locked if joint in values)
        registry = spec.name if spec is not None and joints[role] == spec.joints else None
        descriptions.append(RobotDescription(urdf, package_dirs, tool, locked, kept, registry))
    _check_posture(values, movable, joints)
    return descriptions[0], descriptions[1]


def _named_arms(urdf: Path, robot: str, names: dict[str, str]) -> dict[str, tuple]:
    """(registry spec or None, tool frame, chain of joints to it) of each named arm."""
    model = load_model(RobotDescription(urdf, ()))
    arms = {}
    for role, name in names.items():
        spec = ARMS.get(name) or registry_arm_by_tool(urdf.name, name)
        if spec is not None and Path(spec.urdf).name != urdf.name:
            raise RobotNotFoundError(
                f"{role} arm '{name}' is an arm of {spec.urdf}, not of the robot '{robot}'"
            )
        tool = spec.tool_frame if spec is not None else name
        if not model.existFrame(tool):
            known = [spec.name for spec in ARMS.values() if Path(spec.urdf).name == urdf.name]
            raise FrameNotFoundError(
                tool,
                robot,
                (frame.name for frame in model.frames),
                f" (the {role} arm: a tool frame of the URDF, or one of {known or 'no'} arms)",
            )
        arms[role] = (spec, tool, _chain(model, tool))
    return arms


def _dual_arm_joints(robot: str, arms: dict, given: dict) -> dict[str, tuple[str, ...]]:
    """Each arm's joints: given, the registry arm's, or its chain less the other's."""
    joints = {}
    for role, other in (("leader", "follower"), ("follower", "leader")):
        spec, _, chain = arms[role]
        if given[role] is not None:
            joints[role] = tuple(given[role])
        elif spec is not None:
            joints[role] = spec.joints
        else:
            joints[role] = tuple(joint for joint in chain if joint not in arms[other][2])
    shared = set(joints["leader"]) & set(joints["follower"])
    if shared:
        raise ModelError(
            f"robot '{robot}': joints {sorted(shared)} belong to both arms; an arm's joints"
            " must be its own (name them with leader_joints and follower_joints)"
        )
    return joints


def registry_arm_by_tool(urdf_name: str, tool: str) -> ArmSpec | None:
    """The registry arm whose URDF file is called ``urdf_name`` and whose tool is ``tool``."""
    return next(
        (
            spec
            for spec in ARMS.values()
            if Path(spec.urdf).name == urdf_name and spec.tool_frame == tool
        ),
        None,
    )


def _check_posture(values: Mapping[str, float], movable, joints) -> None:
    """Every joint of a dual-arm posture is a movable joint neither arm moves."""
    moved = set(joints["leader"]) | set(joints["follower"])
    wrong = [name for name in values if name not in movable or name in moved]
    if wrong:
        raise UrdfError(
            f"posture names joints {wrong}: a posture sets joints that are locked (movable"
            f" joints neither arm moves)"
        )


def _robot_urdf(robot: str | Path) -> tuple[Path, tuple[Path, ...]]:
    """The URDF file and mesh folders of a dual-arm robot's name or a URDF path."""
    text = str(robot)
    if text in DUAL_ARM_ROBOTS:
        robots = example_robot_data_dir()
        return robots / ARMS[DUAL_ARM_ROBOTS[text][0]].urdf, (
            robots,
            robots.parent,
            robots.parent.parent,
        )
    if text.startswith(EXAMPLE_ROBOT_DATA):
        description = resolve(text)
        return description.urdf_path, description.package_dirs
    path = Path(text).expanduser()
    if not path.is_file():
        raise RobotNotFoundError(
            f"robot '{text}' is neither a URDF file nor a dual-arm robot"
            f" ({', '.join(DUAL_ARM_ROBOTS)})"
        )
    return path.resolve(), _package_dirs(path.resolve())


def _chain(model: pin.Model, frame: str) -> tuple[str, ...]:
    """The joints of ``model`` from its root to the frame ``frame``, root first."""
    joint = model.frames[model.getFrameId(frame)].parentJoint
    chain = []
    while joint > 0:
        chain.append(model.names[joint])
        joint = model.parents[joint]
    return tuple(reversed(chain))
