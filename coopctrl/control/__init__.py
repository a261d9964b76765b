"""The paper's control laws, one module per equation.

- :mod:`.leader`: inverse-dynamics position control of arm b, eq 7.
- :mod:`.follower`: inverse-dynamics force control of arm a, eq 17-18.
- :mod:`.adaptive`: the Lyapunov-based adaptive law, eq 29.
- :mod:`.robust`: the saturation-type robust control, eq 31-33, and its bounds.
- :mod:`.lyapunov`: the Lyapunov function eq 26 and the ellipsoid of eq 36-37.
- :mod:`.cooperative`: the four controllers a user picks from (panels a and b), and
  ``extended``;
- :mod:`.extended`, :mod:`.consistency`: the terms beyond the paper (``extended``) and
  the physically consistent parameter set they keep the estimates in.
"""

from .cooperative import CONTROLLERS, ControlOutput, CooperativeController, make_controller
from .gains import ForceGains, PositionGains, PostureGains, RobustGains

__all__ = [
    "CONTROLLERS",
    "ControlOutput",
    "CooperativeController",
    "ForceGains",
    "PositionGains",
    "PostureGains",
    "RobustGains",
    "make_controller",
]
