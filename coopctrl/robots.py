"""Where robot descriptions come from: URDF files shipped in ``urdf/`` or example-robot-data.

example-robot-data's PyPI wheel ships its URDFs and meshes under the cmeel prefix
(``share/example-robot-data/robots``) but no Python loader, so the files are found through
the installed distribution's metadata.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pinocchio as pin

from .errors import RobotNotFoundError, UrdfError


def _urdf_dir() -> Path:
    """``urdf/`` inside an installed wheel, else the checkout's top-level ``urdf/``."""
    package = Path(__file__).resolve().parent
    inside = package / "urdf"
    return inside if inside.is_dir() else package.parent / "urdf"


#: Folder of the URDFs shipped with coopctrl (the paper's planar arm and object).
URDF_DIR = _urdf_dir()

#: example-robot-data models known by a short name: (URDF path below ``robots/``, tool
#: frame, joints locked at their neutral position: a gripper's fingers carry no task).
EXAMPLE_ROBOTS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0", ()),
    "panda": (
        "panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        ("panda_finger_joint1", "panda_finger_joint2"),
    ),
}


@dataclass(frozen=True)
class RobotDescription:
    """A URDF file, the folder its ``package://`` meshes resolve against, and a tool frame."""

    urdf_path: Path
    package_dirs: tuple[Path, ...]
    tool_frame: str | None = None
    locked_joints: tuple[str, ...] = ()


def shipped_urdf(name: str) -> Path:
    """Path of a URDF shipped in coopctrl's ``urdf/`` folder, e.g. ``planar_3dof``."""
    path = URDF_DIR / f"{name}.urdf"
    if not path.is_file():
        known = sorted(p.stem for p in URDF_DIR.glob("*.urdf"))
        raise UrdfError(f"no shipped URDF named '{name}'; shipped: {', '.join(known)}")
    return path


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data distribution."""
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


def resolve(spec: str | Path) -> RobotDescription:
    """Turn a user's robot spec into a :class:`RobotDescription`.

    ``spec`` is a path to a URDF file, the name of a shipped URDF (``planar_3dof``,
    ``object``) or an example-robot-data name (``ur5``, ``panda``).
    """
    text = str(spec)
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
    if text in EXAMPLE_ROBOTS:
        relative, tool, locked = EXAMPLE_ROBOTS[text]
        robots = example_robot_data_dir()
        urdf = robots / relative
        if not urdf.is_file():
            raise RobotNotFoundError(f"example-robot-data has no file {relative} for '{text}'")
        return RobotDescription(urdf, (robots, robots.parent, robots.parent.parent), tool, locked)
    shipped = sorted(p.stem for p in URDF_DIR.glob("*.urdf"))
    raise RobotNotFoundError(
        f"robot '{text}' is neither a URDF file, a shipped URDF ({', '.join(shipped)}) "
        f"nor an example-robot-data name ({', '.join(sorted(EXAMPLE_ROBOTS))})"
    )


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
    """Parse a URDF into a Pinocchio model, re-raising parser errors as :class:`UrdfError`."""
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
    if failure is not None:
        # urdfdom explains on stderr; keep its "Error:" lines, in one line.
        reasons = [
            line.split("Error:", 1)[1].strip()
            for line in parser_output.text.splitlines()
            if "Error:" in line
        ]
        text = str(failure).strip()
        first_line = text.splitlines()[0] if text else "parse error"
        why = f" ({'; '.join(reasons)})" if reasons else ""
        raise UrdfError(
            f"URDF '{description.urdf_path}' does not parse: {first_line}{why}"
        ) from failure
    if parser_output.text.strip():
        sys.stderr.write(parser_output.text)
    if not description.locked_joints:
        return model
    missing = [name for name in description.locked_joints if not model.existJointName(name)]
    if missing:
        raise UrdfError(f"URDF '{description.urdf_path}' has no joints {missing} to lock")
    locked = [model.getJointId(name) for name in description.locked_joints]
    reduced = pin.buildReducedModel(model, locked, pin.neutral(model))
    reduced.name = model.name
    return reduced
