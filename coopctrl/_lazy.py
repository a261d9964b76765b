"""Names of a package imported on first use (PEP 562), so that importing the package
loads no more than its user touches (the command line starts without the arms' dynamics)."""

from __future__ import annotations

import pkgutil
from collections.abc import Callable
from importlib import import_module, util
from typing import Any


def lazy_names(
    package: str,
    namespace: dict[str, Any],
    names: dict[str, str],
    computed: dict[str, Callable[[], Any]] | None = None,
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``.

    Each of ``names`` (name -> the relative module that defines it) is imported when
    first asked for, each of ``computed`` (name -> a function giving it) computed then;
    any other name that is a submodule (``coopctrl.model``) is imported as
    ``import coopctrl.model`` would. Each is then kept in ``namespace`` (the package's
    globals).
    """
    computed = computed or {}

    def attribute(name: str) -> Any:
        if name in names:
            value = getattr(import_module(names[name], package), name)
        elif name in computed:
            value = computed[name]()
        elif not name.startswith("_") and util.find_spec(f"{package}.{name}") is not None:
            value = import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        namespace[name] = value
        return value

    def names_listed() -> list[str]:
        modules = {
            module.name
            for module in pkgutil.iter_modules(namespace.get("__path__", []))
            if not module.name.startswith("_")
        }
        return sorted({*namespace, *names, *computed, *modules})

    return attribute, names_listed
