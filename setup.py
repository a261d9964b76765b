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
unit recompiles in seconds. A unit is recompiled when it, or any header of ``core/``, is
newer than its object.)
"""

from __future__ import annotations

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


def _stale(obj: str, src: str) -> bool:
    """Whether a unit's object is older than the unit or than any header of core/."""
    if naive_recompile(obj, src):
        return True
    newest_header = max(path.stat().st_mtime for path in (HERE / "core").glob("*.hpp"))
    return Path(obj).stat().st_mtime < newest_header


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
            # Without a C++17 compiler the install goes on without it: coopctrl then runs
            # the Python loop and says so (coopctrl.compiled). CI requires it to be built.
            optional=True,
        )
    ],
    cmdclass={"build_ext": build_ext, "build_py": BuildPy},
)
