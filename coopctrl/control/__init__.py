"""The paper's control laws, one module per equation.

- :mod:`.leader`: inverse-dynamics position control of arm b, eq 7.
- :mod:`.follower`: inverse-dynamics force control of arm a, eq 17-18.
- :mod:`.adaptive`: the Lyapunov-based adaptive law, eq 29.
- :mod:`.robust`: the saturation-type robust control, eq 31-33, and its bounds.
- :mod:`.lyapunov`: the Lyapunov function eq 26 and the ellipsoid of eq 36-37.
- :mod:`.cooperative`: the four controllers a user picks from (panels a and b), and
  ``extended``;
- :mod:`.extended`, :mod:`.consistency`: the controller beyond the paper (``extended``:
  its terms' gains and state; the core computes them) and the physically consistent
  parameter set it keeps the estimates in.
"""

from .._lazy import lazy_names
from .names import CONTROLLERS

#: Where each name of the package lives; imported on first use (PEP 562), so that the
#: controller names load without the arms' dynamics (the command line lists them).
_LAZY = {
    "ControlOutput": ".cooperative",
    "CooperativeController": ".cooperative",
    "make_controller": ".cooperative",
    "ForceGains": ".gains",
    "PositionGains": ".gains",
    "PostureGains": ".gains",
    "RobustGains": ".gains",
}

__all__ = ["CONTROLLERS", *_LAZY]


__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY)
