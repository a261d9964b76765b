"""coopctrl: robust and adaptive force/position control of two cooperating arms on Pinocchio."""

from importlib import import_module

#: Where each name of the package lives; imported on first use (PEP 562), so that
#: ``import coopctrl`` and the command line's start load no more than they use.
_LAZY = {
    "CoopCtrlError": ".errors",
    "Measurement": ".plant",
    "ParameterSet": ".parameters",
    "PlantInterface": ".plant",
    "SimulatedPlant": ".plant",
    "TwoArmSystem": ".model",
    "build_system": ".model",
    "set_parameters": ".parameters",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
