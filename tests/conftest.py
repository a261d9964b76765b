"""Shared fixtures: the paper's layout (section 6) and a contact configuration.

The leader's base stands at the origin and the follower's 2.76 m away on the x axis
(README "Open values of section 6"), the object's centre starts at (1.38, 0) and the
follower's tool touches the object's contact frame, pressed slightly into it so that the
sensor reads a squeeze.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from coopctrl.kinematics import solve_ik
from coopctrl.model import TwoArmSystem, build_system

#: The checkout's URDF folder, found from this file, not from the code under test.
URDF_DIR = Path(__file__).resolve().parents[1] / "urdf"

LEADER_BASE = (0.0, 0.0, 0.0)  # [m]
FOLLOWER_BASE = (2.76, 0.0, 0.0)  # [m]
GRAVITY = (0.0, -9.81, 0.0)  # [m/s^2] vertical x-y plane, y up
OBJECT_START = np.array([1.38, 0.0, 0.0])  # object centre (x [m], y [m], phi [rad])
HALF_LENGTH = 0.067  # [m] grasp and contact frames sit at the object's two ends
#: Follower tool pose minus contact pose: pushed 1 cm into the object, a little off.
PRESS = np.array([-0.01, 0.003, 0.01])  # [m, m, rad]
#: Diagonal of K_pp: stiff in translation, softer in rotation.
STIFFNESS = np.array([2.0e3, 2.0e3, 2.0e2])  # [N/m, N/m, N m/rad]


def make_system(gravity: tuple[float, float, float] = GRAVITY) -> TwoArmSystem:
    """The two planar arms of Table 1 with the object, in the paper's layout."""
    return build_system(leader_base=LEADER_BASE, follower_base=FOLLOWER_BASE, gravity=gravity)


@dataclass(frozen=True)
class Contact:
    """A configuration in which the leader holds the object and the follower touches it."""

    q_leader: np.ndarray  # [rad]
    q_follower: np.ndarray  # [rad]


def contact_configuration(system: TwoArmSystem) -> Contact:
    """Leader grasp at the object start, follower tool on the contact point (+ PRESS)."""
    grasp = OBJECT_START - np.array([HALF_LENGTH, 0.0, 0.0])
    q_b = solve_ik(
        system, "leader", system.leader.tool_frame_id, grasp, np.array([-0.5, 1.0, -0.5])
    )
    leader = system.leader
    pin.forwardKinematics(leader.model, leader.data, q_b)
    pin.updateFramePlacements(leader.model, leader.data)
    contact = system.task.pose(leader.data.oMf[system.contact_frame_id])
    q_a = solve_ik(
        system,
        "follower",
        system.follower.tool_frame_id,
        contact + PRESS,
        np.array([np.pi + 0.5, -1.0, 0.5]),
    )
    return Contact(q_b, q_a)


@pytest.fixture(scope="session")
def contact() -> Contact:
    """The contact configuration of the paper's layout (independent of gravity)."""
    return contact_configuration(make_system())


#: Before any test module is imported (some copy the environment for the commands they
#: start), passed path checks go to a folder of this process's own, never the user's.
os.environ["COOPCTRL_CACHE"] = tempfile.mkdtemp(prefix="coopctrl-test-store-")
atexit.register(shutil.rmtree, os.environ["COOPCTRL_CACHE"], True)


@pytest.fixture(autouse=True)
def _own_path_store(tmp_path_factory, monkeypatch):
    """Each test keeps passed path checks (coopctrl.pathstore) in a folder of its own,
    never in the user's cache, so that no test sees another's (the commands it starts
    inherit the variable)."""
    monkeypatch.setenv("COOPCTRL_CACHE", str(tmp_path_factory.mktemp("path-store")))
