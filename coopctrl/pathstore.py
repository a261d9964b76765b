"""Path checks kept on disk, so that commands of one desired motion check it once.

The path check (:mod:`coopctrl.pathcheck`) solves both arms' inverse kinematics along
the whole motion: 0.3-0.4 s of a 2 s ``coopctrl run fig2``. Its result depends only on
the motion (:func:`~coopctrl.build.motion_digest`: the arms, object, sensor, references
and duration), the arms' models as built, and the code that checks and the libraries it
runs on. A
:class:`PathStore` keeps each passed check's :class:`~coopctrl.pathcheck.PathReport` in
a JSON file named by a SHA-256 key of all three:

- the motion digest of the scenario;
- the Pinocchio models of both arms (their serialisation: what the URDFs contain, not
  their names), the task space and the frame ids the check reads;
- the installed coopctrl (the size and modification time of each file of the package,
  so that an edited checkout checks again), Python, Pinocchio and numpy (their versions).

A failed check is never kept (it is run again and raises again). A file that cannot be
read or parsed is treated as missing; files are written whole (a temporary file, then a
rename), so that two commands writing one key leave one whole file.

The folder is ``$COOPCTRL_CACHE``, else ``$XDG_CACHE_HOME/coopctrl``, else
``~/.cache/coopctrl``; ``COOPCTRL_CACHE=off`` (or ``0``, ``no``, ``none``, empty)
keeps nothing. The command line uses it (``coopctrl run``, ``reproduce``, ``sweep``);
the Python API does not unless given one: a :class:`~coopctrl.build.BuildCache` with a
store (for the systems that cache builds, as ``execute`` without ``system=`` does), or
``run_sweep(..., store=...)``. Temporary files of writers that were killed are removed
after an hour.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import stat as stat_module
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from .model import TwoArmSystem
from .pathcheck import PathReport

#: The environment variable that names the folder, or turns the store off.
ENVIRONMENT = "COOPCTRL_CACHE"
_OFF = ("off", "0", "no", "none", "")
_PACKAGE = Path(__file__).resolve().parent
_FORMAT = 1  # the file's layout; a change makes every old file a miss


@dataclass(frozen=True)
class PathStore:
    """Passed path checks in ``folder/paths/KEY.json`` (see the module's docstring)."""

    folder: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "folder", Path(self.folder).expanduser())  # str or Path

    @classmethod
    def default(cls) -> PathStore | None:
        """The store of ``$COOPCTRL_CACHE`` (or the user's cache folder); None when off."""
        value = os.environ.get(ENVIRONMENT)
        if value is not None:
            if value.strip().lower() in _OFF:
                return None
            return cls(Path(value).expanduser().absolute())
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        return cls(Path(base) / "coopctrl")

    def key(self, motion: str, system: TwoArmSystem) -> str:
        """The file name of a check: the motion digest, the models as built, the code."""
        digest = hashlib.sha256()
        for part in (str(_FORMAT), motion, system.task.name, _code_stamp(), _versions()):
            digest.update(part.encode())
        for arm in (system.leader, system.follower):
            digest.update(arm.model.saveToString().encode())
            digest.update(str(arm.tool_frame_id).encode())
        digest.update(f"{system.contact_frame_id} {system.object_frame_id}".encode())
        return digest.hexdigest()

    def load(self, key: str) -> PathReport | None:
        """The report kept under ``key``, or None (missing, unreadable or of another layout)."""
        try:
            data = json.loads((self.folder / "paths" / f"{key}.json").read_text())
            report = PathReport(**data)
        except (OSError, ValueError, TypeError):
            return None
        return report if _well_formed(report) else None

    def save(self, key: str, report: PathReport) -> None:
        """Keep ``report`` under ``key``, written whole; a folder that cannot be written
        keeps nothing (the store only saves time)."""
        folder = self.folder / "paths"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            _remove_stale(folder)
            handle, temporary = tempfile.mkstemp(dir=folder, prefix=f".{key[:12]}-")
        except OSError:
            return
        try:
            with os.fdopen(handle, "w") as stream:
                os.fchmod(stream.fileno(), 0o644)  # mkstemp's 0600 hides it from a shared folder
                json.dump(report.as_dict(), stream)
            os.replace(temporary, folder / f"{key}.json")
        except OSError:
            Path(temporary).unlink(missing_ok=True)


#: A temporary file older than this [s] was left by a writer that was killed.
_STALE_S = 3600.0


def _remove_stale(folder: Path) -> None:
    """Remove temporary files that killed writers left in ``folder``."""
    now = time.time()
    for path in folder.glob(".*"):
        with contextlib.suppress(OSError):
            if now - path.stat().st_mtime > _STALE_S:
                path.unlink()


def _well_formed(report: PathReport) -> bool:
    """Whether a report read back has the types a check writes (a file edited by hand
    or by another program is a miss)."""
    numbers = (
        report.min_manipulability,
        report.min_manipulability_time_s,
        report.min_joint_margin_rad,
    )
    return (
        isinstance(report.samples, int)
        and report.samples > 0
        and isinstance(report.spacing_s, float)
        and report.spacing_s > 0
        and all(
            isinstance(values, dict)
            and set(values) == {"leader", "follower"}
            and all(_number(value) for value in values.values())
            for values in numbers
        )
    )


def _number(value: object) -> bool:
    """A float or int that is not NaN (a limit-free joint's margin may be infinite)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value == value


@functools.cache
def _code_stamp() -> str:
    """Size and modification time of each file of the installed package (an editor's
    lock file or a file removed meanwhile is left out, not an error), once a process:
    the code a process runs is the code it imported."""
    entries = []
    for path in sorted(_PACKAGE.rglob("*")):
        if path.suffix not in (".py", ".so", ".toml", ".urdf") or "__pycache__" in path.parts:
            continue
        try:
            stat = path.stat()
        except OSError:
            continue
        if stat_module.S_ISREG(stat.st_mode):
            entries.append(f"{path.relative_to(_PACKAGE)}:{stat.st_size}:{stat.st_mtime_ns}")
    return "\n".join(entries)


@functools.cache
def _versions() -> str:
    """Python's, Pinocchio's and numpy's versions: the IK's results depend on them too."""
    import numpy
    import pinocchio

    return f"{sys.version} {pinocchio.__version__} {numpy.__version__}"
