"""Build coopctrl's compiled core, ``core/*.cpp``, against Pinocchio's headers.

Everything else about the package is in ``pyproject.toml``. The headers come from its
build requirements: ``libpinocchio``, ``cmeel-boost`` and ``cmeel-eigen`` are cmeel
wheels, which install C++ headers into ``<site-packages>/cmeel.prefix/include``.
Pinocchio is used header-only (no library is linked), so the extension does not depend
on the version of ``pin`` installed beside it at run time.

The core's units compile two at a time (``COOPCTRL_BUILD_JOBS``, default 2). A developer
build that recompiles only the edited units keeps its objects in ``build/``:

    .venv/bin/python setup.py build_ext --inplace

(``core/model.cpp`` holds every Pinocchio algorithm and takes most of the time; a law's
unit recompiles in seconds. A unit is recompiled when it, or a header of ``core/`` that it
includes directly or through another header, is newer than its object.)
"""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

from pybind11.setup_helpers import ParallelCompile, Pybind11Extension, build_ext, naive_recompile
from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
#: What Pinocchio's own CMake configuration asks of every user of its headers.
PINOCCHIO_DEFINES = [
    ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
    ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
    ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
    ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
]


def header_dir(relative: str) -> str:
    """The ``cmeel.prefix/include`` folder on sys.path that holds ``relative``."""
    for entry in sys.path:
        include = Path(entry) / "cmeel.prefix" / "include"
        if (include / relative).exists():
            return str(include)
    raise RuntimeError(
        f"coopctrl's build needs {relative} in cmeel.prefix/include on sys.path; pip installs"
        " it from the build requirements of pyproject.toml (libpinocchio, cmeel-boost,"
        " cmeel-eigen)"
    )


class BuildPy(build_py):
    """Also put the top-level ``urdf/`` folder into the package, as ``coopctrl/urdf``."""

    def run(self) -> None:
        super().run()
        target = Path(self.build_lib) / "coopctrl" / "urdf"
        shutil.copytree(HERE / "urdf", target, dirs_exist_ok=True)


_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.MULTILINE)


def _headers(unit: Path, seen: set[Path] | None = None) -> set[Path]:
    """The headers of core/ that ``unit`` includes, directly or through another."""
    seen = set() if seen is None else seen
    for name in _INCLUDE.findall(unit.read_text()):
        header = unit.parent / name
        if header.exists() and header not in seen:
            seen.add(header)
            _headers(header, seen)
    return seen


def _stale(obj: str, src: str) -> bool:
    """Whether a unit's object is older than the unit or than a header of core/ it
    includes (directly or not): editing one law recompiles the units that use it."""
    if naive_recompile(obj, src):
        return True
    headers = _headers(HERE / src) if (HERE / src).exists() else set()
    newest = max((path.stat().st_mtime for path in headers), default=0.0)
    return Path(obj).stat().st_mtime < newest


ParallelCompile("COOPCTRL_BUILD_JOBS", default=2, needs_recompile=_stale).install()
includes = sorted(
    {
        header_dir("pinocchio/multibody.hpp"),
        header_dir("boost/variant.hpp"),
        header_dir("eigen3/Eigen"),
    }
)
setup(
    ext_modules=[
        Pybind11Extension(
            "coopctrl._loop",
            sorted(str(path.relative_to(HERE)) for path in (HERE / "core").glob("*.cpp")),
            depends=sorted(str(path.relative_to(HERE)) for path in (HERE / "core").glob("*.hpp")),
            include_dirs=[*includes, *(str(Path(d) / "eigen3") for d in includes)],
            define_macros=PINOCCHIO_DEFINES,
            cxx_std=17,
            extra_compile_args=["-O3", "-g0"],
            # Not optional: every run goes through the core (there is no Python loop to
            # fall back on), so an install that cannot compile it fails, saying why. The
            # binary wheel (`pip wheel .`) is the way onto a machine without a compiler.
        )
    ],
    cmdclass={"build_ext": build_ext, "build_py": BuildPy},
)
