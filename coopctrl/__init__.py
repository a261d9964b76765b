"""coopctrl: robust and adaptive force/position control of two cooperating arms on Pinocchio."""

from ._lazy import lazy_names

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


def _version() -> str:
    """The installed distribution's version (``coopctrl.__version__``)."""
    from importlib.metadata import version

    return version("coopctrl")


__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY, {"__version__": _version})
