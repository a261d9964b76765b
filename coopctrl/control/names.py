"""The controllers a user picks from, by name: (adaptive law on, robust term on).

A module of its own, importing nothing, so that the command line can list the names
without loading the arms' dynamics.
"""

#: The paper's four controllers (panels a and b of Fig. 2-3 and the two in between) and
#: ``extended`` (:mod:`coopctrl.control.extended`): name -> (adaptive, robust).
CONTROLLERS: dict[str, tuple[bool, bool]] = {
    "inverse-dynamics": (False, False),
    "adaptive": (True, False),
    "robust": (False, True),
    "adaptive-robust": (True, True),
    "extended": (True, True),
}
