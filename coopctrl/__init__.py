"""coopctrl: robust and adaptive force/position control of two cooperating arms on Pinocchio."""

from .errors import CoopCtrlError
from .model import TwoArmSystem, build_system
from .parameters import ParameterSet, set_parameters
from .plant import Measurement, PlantInterface, SimulatedPlant

__all__ = [
    "CoopCtrlError",
    "Measurement",
    "ParameterSet",
    "PlantInterface",
    "SimulatedPlant",
    "TwoArmSystem",
    "build_system",
    "set_parameters",
]
