"""A run's output folder: written whole or not at all, read back only when complete.

A run folder holds ``run.json`` (the resolved scenario, the controller, the system's
description, divergence), ``metrics.json`` (:mod:`coopctrl.metrics`), optionally
``trajectory.npz`` (every logged signal, one row per control period) and figures, and
``manifest.json``, written last: every other file with its size and SHA-256. The manifest
defines a complete run::

    {"format": "coopctrl-run", "version": 1,
     "files": {"metrics.json": {"bytes": 2210, "sha256": "5be1..."}, ...}}

:class:`RunWriter` writes into a temporary folder beside the target
(``.NAME.partial.HOST.PID.TOKEN``), writes the manifest, sets an existing run aside
(``.NAME.old....``), moves the new one in and deletes the old. Leftovers of an
interrupted writer are recognised by those names and cleaned (or an old run put back) the
next time that target is written. :func:`load_run` refuses a folder whose manifest is
missing or does not match its files. JSON is strict everywhere: no NaN or Infinity.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import secrets
import shutil
import socket
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CoopCtrlError, OutputError, RunFolderError

TRAJECTORY = "trajectory.npz"
RUN_INFO = "run.json"
METRICS = "metrics.json"
MANIFEST = "manifest.json"
FORMAT = "coopctrl-run"
VERSION = 1
_HOST = re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname())[:40] or "host"
_LEFTOVER = re.compile(r"^(partial|old)\.([A-Za-z0-9-]+)\.(\d+)\.[0-9a-f]+$")
_SWAP_ATTEMPTS = 5  # a concurrent writer of the same target may move in between
#: Deflate level of trajectory.npz: the logged floats hardly compress further at
#: savez_compressed's level 6 (3.96 MB against 3.97 MB for fig2), which took 30 % longer.
NPZ_LEVEL = 1


def run_folder(out: str | Path, name: str, controller: str) -> Path:
    """``out/name/controller``, refusing any part that would lead outside ``out``.

    ``name`` is a scenario's label (:class:`~coopctrl.keys.Label` has refused separators
    and ``..`` already); this checks the resolved path again, so that nothing a scenario
    says writes outside ``out``.
    """
    root = Path(out).resolve()
    for part in (name, controller):
        if not part or part in (".", "..") or "/" in part or "\\" in part or part.startswith("."):
            raise OutputError(f"'{part}' cannot name a folder inside --out", value=part)
    target = (root / name / controller).resolve()
    if root not in target.parents:
        raise OutputError(f"run folder '{target}' would lie outside --out '{root}'", value=name)
    return target


def ensure_writable(folder: Path) -> None:
    """Make ``folder`` (and its parents) and prove a file can be written in it, or raise.

    Called before a run, so that an unwritable ``--out`` fails at once, not after it.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _write_probe(folder)
    except OSError as error:
        raise OutputError(
            f"cannot write into '{folder}': {error.strerror or error}{_under_a_file(folder)}",
            value=str(folder),
        ) from None


def _write_probe(folder: Path) -> None:
    """Write and remove an empty hidden file in ``folder`` (OSError if it cannot)."""
    probe = folder / f".coopctrl-probe.{os.getpid()}.{secrets.token_hex(4)}"
    probe.write_bytes(b"")
    probe.unlink()


def _probe(folder: Path) -> None:
    """:func:`ensure_writable` without making ``folder``: where it is missing, a file must
    be writable in its nearest existing parent (permission bits are not enough: root may
    write everywhere by them, yet not in /proc)."""
    if folder.is_dir():
        ensure_writable(folder)  # writes and removes a probe file, makes no folder
        return
    existing = next((path for path in (folder, *folder.parents) if path.exists()), None)
    if existing is None or not existing.is_dir():
        raise OutputError(
            f"cannot write into '{folder}': it cannot be made{_under_a_file(folder)}",
            value=str(folder),
        )
    try:
        _write_probe(existing)
    except OSError as error:
        raise OutputError(
            f"cannot write into '{folder}': '{existing}' is not writable"
            f" ({error.strerror or error})",
            value=str(folder),
        ) from None


def _under_a_file(path: Path) -> str:
    for parent in (path, *path.parents):
        if parent.exists() and not parent.is_dir():
            return f" ('{parent}' is a file)"
    return ""


def write_json(path: str | Path, data: Any) -> None:
    """Write ``data`` as indented strict JSON (no NaN, no infinity), atomically."""
    path = Path(path)
    write_text(path, _json_text(data, path))


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` whole or not at all: into a temporary file beside ``path``, renamed."""
    write_bytes(path, text.encode())


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` whole or not at all: into a temporary file beside ``path``, renamed.

    The temporary name is unique to the writer (host, process, token), so that two
    writers of the same path never write into one file; the last rename wins whole.
    """
    path = Path(path)
    token = secrets.token_hex(4)
    temporary = path.with_name(f".{path.name}.partial.{_HOST}.{os.getpid()}.{token}")
    try:
        temporary.write_bytes(data)
        os.replace(temporary, path)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise OutputError(f"cannot write '{path}': {error.strerror or error}") from None


def _json_text(data: Any, path: Path) -> str:
    try:
        return json.dumps(data, indent=2, allow_nan=False, default=_jsonable) + "\n"
    except ValueError as error:
        raise OutputError(f"cannot write '{path}': {error} (a non-finite number)") from None


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def read_json(path: Path) -> Any:
    """Strict JSON from ``path``: NaN and Infinity tokens are refused."""

    def refuse(token: str) -> Any:
        raise ValueError(f"non-finite number {token}")

    return json.loads(path.read_text(), parse_constant=refuse)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_manifest(folder: Path) -> dict[str, Any]:
    """Write ``folder``'s manifest: each file in it (bar the manifest) with size and hash."""
    files = {}
    for path in sorted(folder.iterdir()):
        if path.name != MANIFEST and path.is_file():
            files[path.name] = {"bytes": path.stat().st_size, "sha256": _sha256(path)}
    manifest = {"format": FORMAT, "version": VERSION, "files": files}
    _write_synced(folder / MANIFEST, _json_text(manifest, folder / MANIFEST).encode())
    return manifest


def _write_synced(path: Path, data: bytes) -> None:
    with path.open("wb") as stream:
        stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())


def check_complete(folder: Path) -> dict[str, Any]:
    """``folder``'s manifest, once every file it lists is there with its size and hash.

    :class:`RunFolderError` ("holds no complete run: ...") otherwise.
    """
    where = f"'{folder}' holds no complete run"
    path = folder / MANIFEST
    if not path.is_file():
        raise RunFolderError(
            f"{where}: no {MANIFEST} (the run was interrupted, is still being written,"
            " or was written by a coopctrl without run manifests)",
            value=str(folder),
        )
    try:
        manifest = read_json(path)
        files = manifest["files"]
        if manifest.get("format") != FORMAT or not isinstance(files, dict):
            raise ValueError("not a coopctrl run manifest")
        expected = {name: (int(e["bytes"]), str(e["sha256"])) for name, e in files.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise RunFolderError(f"{where}: {MANIFEST} is unreadable ({error})") from None
    for name, (size, digest) in expected.items():
        file = folder / name
        if "/" in name or name.startswith(".") or not file.is_file():
            raise RunFolderError(f"{where}: {name} is missing", value=name)
        if file.stat().st_size != size:
            raise RunFolderError(
                f"{where}: {name} has {file.stat().st_size} bytes, the manifest says {size}",
                value=name,
            )
        if _sha256(file) != digest:
            raise RunFolderError(f"{where}: {name} differs from the manifest's hash", value=name)
    return manifest


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_leftovers(target: Path) -> None:
    """Remove what interrupted writers of ``target`` left beside it; put an old run back.

    Only leftovers of this machine's writers that are no longer running are touched.
    """
    prefix = f".{target.name}."
    if not target.parent.is_dir():
        return
    for entry in sorted(target.parent.iterdir()):
        match = (
            _LEFTOVER.match(entry.name[len(prefix) :]) if entry.name.startswith(prefix) else None
        )
        if match is None or match.group(2) != _HOST or _alive(int(match.group(3))):
            continue
        if match.group(1) == "old" and not target.exists():
            # Interrupted between setting the old run aside and moving the new one in.
            entry.rename(target)
        else:
            shutil.rmtree(entry, ignore_errors=True)


def _is_replaceable(target: Path) -> bool:
    """Whether ``target`` may be replaced: absent, an empty folder, or a run folder."""
    if not target.exists():
        return True
    if not target.is_dir():
        return False
    try:
        names = {path.name for path in target.iterdir()}
    except FileNotFoundError:  # another writer set it aside meanwhile
        return True
    return not names or bool(names & {MANIFEST, RUN_INFO, TRAJECTORY, METRICS})


@dataclass
class RunWriter:
    """Writes one run folder whole: use as a context manager, write files, :meth:`commit`.

    Leaving the block without a commit (an error, Ctrl-C) removes the temporary folder and
    leaves ``target`` as it was.
    """

    target: Path
    staging: Path | None = field(default=None, init=False)

    def check(self) -> None:
        """Before a run: the target can be written and replaced (it is a run folder or new).

        Makes no folder (a run refused after the check leaves nothing behind): a missing
        parent is proved writable at the nearest folder that exists; the block makes it.
        """
        self.target = Path(self.target)
        _probe(self.target.parent)
        self._check_replaceable()

    def _check_replaceable(self) -> None:
        if not _is_replaceable(self.target):
            raise OutputError(
                f"'{self.target}' exists and is not a coopctrl run folder; refusing to replace it",
                value=str(self.target),
            )

    def __enter__(self) -> RunWriter:
        self.target = Path(self.target)
        ensure_writable(self.target.parent)
        self._check_replaceable()
        clean_leftovers(self.target)
        name = f".{self.target.name}.partial.{_HOST}.{os.getpid()}.{secrets.token_hex(6)}"
        self.staging = self.target.parent / name
        try:
            self.staging.mkdir()
        except OSError as error:
            raise OutputError(f"cannot write into '{self.target.parent}': {error}") from None
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None

    @property
    def folder(self) -> Path:
        """The temporary folder being written (files put there are part of the run)."""
        if self.staging is None:
            raise CoopCtrlError("RunWriter.folder outside its with block")
        return self.staging

    def path(self, name: str) -> Path:
        """Where a file called ``name`` of the run is written (inside the temporary folder)."""
        if not name or "/" in name or name.startswith(".") or name == MANIFEST:
            raise OutputError(f"'{name}' cannot name a file of a run folder", value=name)
        return self.folder / name

    def write_json(self, name: str, data: Any) -> None:
        """A strict JSON file of the run."""
        path = self.path(name)
        _write_synced(path, _json_text(data, path).encode())

    def write_arrays(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        """An ``.npz`` of numeric arrays; a non-finite value is refused (it never is written).

        The file is what :func:`numpy.savez_compressed` writes (``np.load`` reads it), at
        deflate level :data:`NPZ_LEVEL`; it is written whole, as the rest of the run, inside
        the temporary folder that :meth:`commit` moves into place.
        """
        for key, array in arrays.items():
            if array.dtype.kind in "fc" and not np.all(np.isfinite(array)):
                raise OutputError(f"signal '{key}' holds non-finite values; not written", value=key)
        path = self.path(name)
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=NPZ_LEVEL) as archive:
            for key, array in arrays.items():
                with archive.open(f"{key}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)
        with path.open("rb+") as stream:
            os.fsync(stream.fileno())

    def commit(self) -> Path:
        """Write the manifest and move the run into place; returns the target.

        The existing run is set aside, the new one moved in, the old one deleted. An
        exception between the two moves (Ctrl-C) puts the old run back before it goes on.
        """
        if self.staging is None:
            raise CoopCtrlError("RunWriter.commit() outside its with block")
        write_manifest(self.staging)
        for _ in range(_SWAP_ATTEMPTS):
            old = self._set_aside()
            try:
                self.staging.rename(self.target)
            except OSError:
                _put_back(old, self.target)
                continue  # a concurrent writer moved in between: set it aside in turn
            except BaseException:
                _put_back(old, self.target)
                raise
            self.staging = None
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
            return self.target
        raise OutputError(f"could not move the run into '{self.target}' (written meanwhile?)")

    def _set_aside(self) -> Path | None:
        """Move the run in ``target`` aside (its new name), or None if there is none: also
        when a concurrent writer set it aside between the check and the move."""
        if not self.target.exists():
            return None
        old = self.target.with_name(
            f".{self.target.name}.old.{_HOST}.{os.getpid()}.{secrets.token_hex(6)}"
        )
        try:
            self.target.rename(old)
        except FileNotFoundError:
            return None
        return old


def _put_back(old: Path | None, target: Path) -> None:
    """The run set aside goes back into place; if another writer's complete run took the
    place meanwhile, the old one is superseded and deleted."""
    if old is None:
        return
    try:
        if not target.exists():
            old.rename(target)
            return
    except OSError:  # a concurrent writer's run moved in between the check and the move
        pass
    shutil.rmtree(old, ignore_errors=True)


@dataclass
class RunRecord:
    """A complete run as stored on disk (see :func:`load_run`)."""

    folder: Path
    info: dict[str, Any]
    metrics: dict[str, Any]
    signals: dict[str, np.ndarray]

    @property
    def scenario(self):
        """The run's scenario, typed (:class:`~coopctrl.scenario.Scenario`)."""
        from .scenario import Scenario

        try:
            return Scenario.from_dict(self.info["scenario"])
        except CoopCtrlError as error:
            raise RunFolderError(f"'{self.folder}/{RUN_INFO}': its scenario: {error}") from None

    @property
    def system_spec(self):
        """How to build the run's two-arm system (:class:`~coopctrl.model.SystemSpec`)."""
        from .model import SystemSpec

        data = self.info.get("system")
        if not isinstance(data, dict):
            raise RunFolderError(f"'{self.folder}/{RUN_INFO}' holds no system description")
        try:
            return SystemSpec.from_dict(data)
        except CoopCtrlError as error:
            raise RunFolderError(f"'{self.folder}/{RUN_INFO}': {error}") from None

    @property
    def diverged(self) -> bool:
        return bool(self.info.get("diverged", False))

    @property
    def has_trajectory(self) -> bool:
        return bool(self.signals)


def _is_window(item: Any) -> bool:
    return (
        isinstance(item, list)
        and len(item) == 3
        and all(isinstance(x, (int, float)) for x in item[:2])
        and isinstance(item[2], str)
    )


#: What run.json must hold for a reader to trust it: a check and what it expects.
_INFO_KEYS = {
    "scenario": (lambda v: isinstance(v, dict), "a JSON object"),
    "controller": (lambda v: isinstance(v, str), "a string"),
    "diverged": (lambda v: isinstance(v, bool), "true or false"),
    "system": (lambda v: v is None or isinstance(v, dict), "a JSON object or null"),
    "disturbance_windows": (
        lambda v: isinstance(v, list) and all(map(_is_window, v)),
        "a list of [start, end, arm]",
    ),
    "parameter_change_times": (
        lambda v: isinstance(v, list) and all(isinstance(t, (int, float)) for t in v),
        "a list of times",
    ),
}


#: Keys run.json may leave out, and what that means.
_ABSENT = {"disturbance_windows": [], "parameter_change_times": []}


def _check_info(folder: Path, info: dict[str, Any]) -> None:
    """run.json holds what the readers use, of the types they use it as."""
    for name, (valid, expected) in _INFO_KEYS.items():
        if not valid(info.get(name, _ABSENT.get(name))):
            raise RunFolderError(
                f"'{folder}/{RUN_INFO}' is not a run description: '{name}' must be {expected}",
                value=name,
            )


def load_run(folder: str | Path, *, allow_diverged: bool = False) -> RunRecord:
    """Read a complete run folder; :class:`RunFolderError` in one line if it is not one.

    A folder that holds exactly one run below it (the ``--out`` folder of one
    ``coopctrl run``) stands for that run. A diverged run is refused unless
    ``allow_diverged``.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise RunFolderError(f"'{folder}' is not a folder", value=str(folder))
    if not (folder / MANIFEST).exists() and not (folder / RUN_INFO).exists():
        inside = [path for path in find_runs(folder) if path.parent.parent == folder]
        if len(inside) == 1:
            return load_run(inside[0], allow_diverged=allow_diverged)
        if inside:
            raise RunFolderError(
                f"'{folder}' holds {len(inside)} runs; name one:"
                f" {', '.join(str(path) for path in inside)}"
            )
    manifest = check_complete(folder)
    info = _read_object(folder, RUN_INFO)
    _check_info(folder, info)
    metrics = _read_object(folder, METRICS)
    signals = _read_signals(folder) if TRAJECTORY in manifest["files"] else {}
    record = RunRecord(folder, info, metrics, signals)
    if record.diverged and not allow_diverged:
        raise RunFolderError(
            f"the run in '{folder}' diverged ({info.get('message', 'no message')}); nothing to play"
        )
    return record


def find_runs(root: str | Path) -> list[Path]:
    """Every folder below ``root`` (or ``root`` itself) that holds a manifest, sorted.

    Temporary and set-aside folders of writers (names starting with '.') are skipped;
    :func:`load_run` then says whether each is complete.
    """
    root = Path(root)
    return sorted(
        path.parent
        for path in root.rglob(MANIFEST)
        if not any(part.startswith(".") for part in path.relative_to(root).parts)
    )


def _read_object(folder: Path, name: str) -> dict[str, Any]:
    try:
        data = read_json(folder / name)
    except (OSError, ValueError) as error:
        raise RunFolderError(f"'{folder}/{name}' is unreadable: {error}") from None
    if not isinstance(data, dict):
        raise RunFolderError(
            f"'{folder}/{name}' holds a JSON {type(data).__name__}, expected an object"
        )
    return data


def _read_signals(folder: Path) -> dict[str, np.ndarray]:
    """The arrays of ``trajectory.npz``: numbers only, all finite."""
    try:
        with np.load(folder / TRAJECTORY, allow_pickle=False) as data:
            signals = {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as error:
        raise RunFolderError(f"'{folder}/{TRAJECTORY}' is unreadable: {error}") from None
    for key, array in signals.items():
        if array.dtype.kind not in "biuf":
            raise RunFolderError(f"'{folder}/{TRAJECTORY}': signal '{key}' is not numeric")
        if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
            raise RunFolderError(
                f"'{folder}/{TRAJECTORY}': signal '{key}' holds non-finite values", value=key
            )
    return signals
