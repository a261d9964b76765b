"""Names of a package imported on first use (PEP 562), so that importing the package
loads no more than its user touches (the command line starts without the arms' dynamics)."""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module
from typing import Any


def lazy_names(
    package: str, namespace: dict[str, Any], names: dict[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``: each of ``names`` (name -> the
    relative module that defines it) is imported when first asked for, then kept in
    ``namespace`` (the package's globals)."""

    def attribute(name: str) -> Any:
        if name in names:
            value = getattr(import_module(names[name], package), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def names_listed() -> list[str]:
        return sorted({*namespace, *names})

    return attribute, names_listed
