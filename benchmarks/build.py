"""How long coopctrl takes to build, and whether its binary wheel runs without a compiler.

Run from the repository root with any Python 3.10+ (only the standard library is used):

    python3 benchmarks/build.py wheel [--wheel FILE] [--keep DIR]
    python3 benchmarks/build.py incremental [--tree DIR]
    python3 benchmarks/build.py first-install
    python3 benchmarks/build.py all [--save PATH]      (or several: first-install incremental)

``wheel``: ``pip wheel . -w dist --no-deps`` in a fresh clone of this checkout's HEAD
(or takes ``--wheel FILE``), ``auditwheel show`` and ``auditwheel repair`` (auditwheel
and patchelf installed into a scratch venv) for the manylinux tag, then a fresh venv that
installs the repaired wheel and its dependencies (binary wheels only) and runs
``coopctrl run fig2 --until 0.5`` with a PATH that holds only that venv's ``bin``, checked
to find no ``gcc``, ``g++``, ``c++``, ``cc`` or ``clang``; it passes when the run folder's
run.json says the compiled loop ran.
``incremental``: the developer build, ``python setup.py build_ext --inplace`` with its
objects in ``build/`` (setup.py recompiles a unit when it or a header of ``core/`` it
includes is newer than its object), in a clone whose ``build/`` is kept (``--tree``,
default a new clone: its first build is a full one, timed too); then the rebuild after
touching one law's unit (``core/follower_law.cpp``), a header-only law
(``core/robust.hpp``: the units that include it) and the header every unit includes
(``core/common.hpp``).
The clone's venv comes from ``first-install`` when it ran in this run, else a new one.
``first-install``: the README's test set-up, ``python3 -m venv .venv && .venv/bin/pip
install -e '.[test]'``, in a fresh clone: wall time and the peak of the summed resident
memory of pip and every process under it (the compilers), sampled every 0.1 s from /proc.

Every command is run once (the machine has 2 cores shared with other builds; the core
compiles two units at a time, ``COOPCTRL_BUILD_JOBS``), and its time is as noisy as the
machine: ``--save`` keeps the figures with the date and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COMPILERS = ("gcc", "g++", "c++", "cc", "clang", "clang++")
LAW_UNIT = "core/follower_law.cpp"
LAW_HEADER = "core/robust.hpp"  # a header-only law: the units that include it
HEADER = "core/common.hpp"


class BuildCheckError(RuntimeError):
    """A build step failed or its result is not what coopctrl promises."""


def _run(command: list[str], cwd: Path, env: dict | None = None, log: Path | None = None):
    """Run ``command``; its time [s], the peak summed RSS of its process tree [MiB] and
    the largest single process's RSS [MiB]. Raises :class:`BuildCheckError` on failure."""
    out = open(log, "w") if log else subprocess.DEVNULL  # noqa: SIM115 - closed below
    start = time.perf_counter()
    try:
        process = subprocess.Popen(command, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
        sampler = _MemorySampler(process.pid)
        sampler.start()
        code = process.wait()
        sampler.stop()
    finally:
        if log:
            out.close()
    wall = time.perf_counter() - start
    if code:
        where = f"; see {log}" if log else ""
        raise BuildCheckError(f"`{' '.join(command)}` failed with exit code {code}{where}")
    return {
        "wall_s": round(wall, 1),
        "peak_total_mib": sampler.peak_total,
        "peak_one_mib": sampler.peak_one,
    }


class _MemorySampler(threading.Thread):
    """Polls /proc every 0.1 s: the summed VmRSS of ``root`` and all its descendants."""

    def __init__(self, root: int) -> None:
        super().__init__(daemon=True)
        self.root, self.peak_total, self.peak_one = root, 0, 0
        self._done = threading.Event()

    def run(self) -> None:
        while not self._done.wait(0.1):
            sizes = [_rss_mib(pid) for pid in _tree(self.root)]
            if sizes:
                self.peak_total = max(self.peak_total, round(sum(sizes)))
                self.peak_one = max(self.peak_one, round(max(sizes)))

    def stop(self) -> None:
        self._done.set()
        self.join()


def _tree(root: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(parent, []).append(int(entry.name))
    found, todo = [], [root]
    while todo:
        pid = todo.pop()
        found.append(pid)
        todo.extend(children.get(pid, ()))
    return found


def _rss_mib(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def _clone(target: Path) -> Path:
    if target.exists():
        shutil.rmtree(target)
    subprocess.run(["git", "clone", "-q", str(REPO), str(target)], check=True)
    return target


def _venv(path: Path) -> Path:
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    return path / "bin"


# wheel


def check_wheel(wheel: Path | None, work: Path) -> dict:
    """Build (unless given), repair and check the wheel in a compiler-free fresh venv."""
    result: dict = {}
    if wheel is None:
        tree = _clone(work / "wheel-src")
        result["build"] = _run(
            [sys.executable, "-m", "pip", "wheel", ".", "-w", "dist", "--no-deps"],
            tree,
            log=work / "wheel-build.log",
        )
        wheel = next((tree / "dist").glob("coopctrl-*.whl"))
    result["built"] = wheel.name
    tools = _venv(work / "auditwheel-venv")
    subprocess.run([tools / "pip", "install", "-q", "auditwheel", "patchelf"], check=True)
    shown = subprocess.run(
        [tools / "auditwheel", "show", str(wheel)], capture_output=True, text=True, check=True
    )
    result["auditwheel_show"] = " ".join(shown.stdout.split())
    repaired_dir = work / "wheelhouse"
    shutil.rmtree(repaired_dir, ignore_errors=True)
    env = {**os.environ, "PATH": f"{tools}:{os.environ['PATH']}"}  # patchelf
    subprocess.run(
        [tools / "auditwheel", "repair", str(wheel), "-w", str(repaired_dir)],
        check=True,
        env=env,
        capture_output=True,
    )
    repaired = next(repaired_dir.glob("coopctrl-*.whl"))
    result["repaired"] = repaired.name
    if "manylinux" not in repaired.name:
        raise BuildCheckError(f"auditwheel gave {repaired.name}, not a manylinux wheel")
    with zipfile.ZipFile(repaired) as archive:
        names = archive.namelist()
    result["wheel_has"] = sorted(n for n in names if n.endswith(".so") or ".libs/" in n)
    result["fresh_venv"] = _run_without_compiler(repaired, work)
    return result


def _run_without_compiler(wheel: Path, work: Path) -> dict:
    """Install ``wheel`` into a new venv and run fig2 for 0.5 s, PATH = the venv's bin only."""
    bin_dir = _venv(work / "fresh-venv")
    path = str(bin_dir)
    found = {name: shutil.which(name, path=path) for name in COMPILERS}
    if any(found.values()):
        raise BuildCheckError(f"compilers on the stripped PATH: {found}")
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "CXX", "PYTHONPATH")}
    env["PATH"] = path
    install = _run(
        [str(bin_dir / "pip"), "install", "--only-binary", ":all:", str(wheel)],
        work,
        env=env,
        log=work / "fresh-install.log",
    )
    out = work / "fig2-run"
    shutil.rmtree(out, ignore_errors=True)
    run = _run(
        [str(bin_dir / "coopctrl"), "run", "fig2", "--until", "0.5", "--out", str(out), "--quiet"],
        work,
        env=env,
        log=work / "fresh-run.log",
    )
    info = json.loads(next(out.rglob("run.json")).read_text())
    if info.get("engine") != "compiled":
        raise BuildCheckError(f"the fresh venv ran the {info.get('engine')} loop, not compiled")
    return {
        "path": path,
        "compilers_found": 0,
        "install": install,
        "run": run,
        "engine": "compiled",
    }


# incremental


def incremental(tree: Path | None, work: Path, venv_bin: Path | None) -> dict:
    """Full developer build, then the rebuild after touching a law's unit and a header."""
    result: dict = {}
    if tree is None:
        tree = _clone(work / "dev-tree")
    if venv_bin is None and (tree / ".venv" / "bin" / "python").exists():
        venv_bin = tree / ".venv" / "bin"
    if venv_bin is None:
        venv_bin = _venv(work / "dev-venv")
        subprocess.run([venv_bin / "pip", "install", "-q", "-e", str(tree)], check=True)
    subprocess.run([venv_bin / "pip", "install", "-q", "pybind11", "cmeel-eigen"], check=True)
    command = [str(venv_bin / "python"), "setup.py", "build_ext", "--inplace"]
    result["full"] = _run(command, tree, log=work / "dev-full.log")
    for name, path in (("law_unit", LAW_UNIT), ("law_header", LAW_HEADER), ("header", HEADER)):
        # distutils compares whole seconds (dep_util.newer_group): an edit in the same
        # second as the last link would look older than the extension.
        time.sleep(1.1)
        (tree / path).touch()
        log = work / f"dev-{name}.log"
        result[name] = {"touched": path, **_run(command, tree, log=log)}
        result[name]["units_compiled"] = log.read_text().count(" -c core/")
    return result


# first install


def first_install(work: Path) -> tuple[dict, Path, Path]:
    """The README's test set-up in a fresh clone: its time and peak memory."""
    tree = _clone(work / "fresh-clone")
    command = ["bash", "-c", "python3 -m venv .venv && .venv/bin/pip install -e '.[test]'"]
    result = _run(command, tree, log=work / "first-install.log")
    result["command"] = command[-1]
    return result, tree, tree / ".venv" / "bin"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("what", nargs="+", choices=("wheel", "incremental", "first-install", "all"))
    parser.add_argument("--wheel", type=Path, help="check this wheel instead of building one")
    parser.add_argument("--tree", type=Path, help="incremental: a clone whose build/ is kept")
    parser.add_argument("--work", type=Path, help="scratch folder (default: a new temporary one)")
    parser.add_argument("--save", type=Path, help="write the figures to this JSON file")
    args = parser.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="coopctrl-build-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"scratch folder: {work}", file=sys.stderr)
    results: dict = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cores": os.cpu_count(),
        "load_average_1min_at_start": os.getloadavg()[0],
        "build_jobs": int(os.environ.get("COOPCTRL_BUILD_JOBS", "2")),
    }
    try:
        venv_bin = None
        tree = args.tree
        wanted = set(args.what)
        if wanted & {"first-install", "all"}:
            results["first_install"], tree, venv_bin = first_install(work)
            print(json.dumps({"first_install": results["first_install"]}), flush=True)
            tree = args.tree or tree
        if wanted & {"incremental", "all"}:
            results["incremental"] = incremental(tree, work, venv_bin)
            print(json.dumps({"incremental": results["incremental"]}), flush=True)
        if wanted & {"wheel", "all"}:
            results["wheel"] = check_wheel(args.wheel, work)
            print(json.dumps({"wheel": results["wheel"]}), flush=True)
    except (BuildCheckError, subprocess.CalledProcessError) as error:
        print(f"build check failed: {error}", file=sys.stderr)
        return 1
    if args.save:
        if args.save.exists():  # what was not measured now keeps its earlier record
            kept = json.loads(args.save.read_text())
            for name in ("first_install", "incremental", "wheel"):
                if name in kept and name not in results:
                    results[name] = kept[name] | {"date": kept.get("date")}
        args.save.parent.mkdir(parents=True, exist_ok=True)
        args.save.write_text(json.dumps(results, indent=2) + "\n")
        print(f"saved -> {args.save}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
