"""The package's names load on first use: every name it lists is there, and the command
line starts without the arms' dynamics or matplotlib (what a command's start costs)."""

from __future__ import annotations

import subprocess
import sys

import pytest

import coopctrl
import coopctrl.control


@pytest.mark.parametrize("package", [coopctrl, coopctrl.control], ids=lambda p: p.__name__)
def test_every_listed_name_imports(package):
    for name in package.__all__:
        assert getattr(package, name) is not None
        assert name in dir(package)
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        package.nothing_here  # noqa: B018


def test_submodules_and_the_version_are_attributes_as_before_the_lazy_names():
    code = (
        "import coopctrl, coopctrl.control\n"
        "print(coopctrl.model.pseudo_inverse.__name__,"
        " coopctrl.control.consistency.consistency_violations.__name__,"
        " 'plant' in dir(coopctrl), coopctrl.__version__.count('.') >= 1)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["pseudo_inverse", "consistency_violations", "True", "True"]


def test_the_command_line_starts_without_pinocchio_or_matplotlib():
    code = (
        "import sys, coopctrl.cli, coopctrl.control\n"
        "heavy = ('pinocchio', 'matplotlib', 'coopctrl.model')\n"
        "print(sorted(name for name in heavy if name in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
