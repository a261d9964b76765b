"""Arms known by name: which example-robot-data URDF holds each, and what a pair needs of it.

:data:`ARMS` maps a short name (``ur5``, ``baxter_left``) to an :class:`ArmSpec`: the joints
the arm moves (every other joint of its URDF is locked: grippers, fingers, and for a
dual-arm robot the other arm, head, torso and wheels), its tool frame, the links that
carry it, and defaults a scenario can take from it. :data:`DUAL_ARM_ROBOTS` names the two
arms that share one URDF and one base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Rpy = tuple[float, float, float]  # [rad] roll, pitch, yaw

#: How a tool whose approach axis is ``x`` or ``z`` meets a box from the side, as in
#: ``ur5_box``: (grasp_rpy, contact_rpy) of the box's frames, the leader's approach axis
#: pointing along the box's +x into its left end, the follower's along -x into its right.
SIDE_APPROACH: dict[str, tuple[Rpy, Rpy]] = {
    "z": ((0.0, math.pi / 2, 0.0), (0.0, -math.pi / 2, 0.0)),
    "x": ((0.0, 0.0, 0.0), (0.0, 0.0, math.pi)),
}


@dataclass(frozen=True)
class ArmSpec:
    """One arm of an example-robot-data URDF, and the defaults a scenario can take from it.

    ``joints`` are the joints the arm moves, from its base to its tool; every other movable
    joint of the URDF is locked at ``posture`` (name -> value [rad or m]), or at its
    neutral value when ``posture`` leaves it out. ``base_link`` is the URDF's root, which a
    scenario's base placement places; ``mount_link`` carries the first joint (fixed joints
    lead from one to the other). ``approach_axis`` is the tool frame's axis that points out
    of the wrist. Defaults: ``ik_seed`` [rad] (one value per joint, a start posture for the
    inverse kinematics, or ``None``), ``held_joints`` (the joints a redundant leader holds
    in q_db so the others form a square arm), ``grasp_rpy`` and ``contact_rpy`` (the box
    frames the leader's and the follower's tool meet; the side approach of
    :data:`SIDE_APPROACH` unless given). ``robot`` names the dual-arm robot the arm is one
    side of.
    """

    name: str
    urdf: str  # below example-robot-data's robots/ folder
    joints: tuple[str, ...]
    tool_frame: str
    base_link: str
    mount_link: str
    approach_axis: str
    posture: tuple[tuple[str, float], ...] = ()
    ik_seed: tuple[float, ...] | None = None
    held_joints: tuple[str, ...] = ()
    grasp_rpy: Rpy | None = None
    contact_rpy: Rpy | None = None
    robot: str | None = None
    source: str = ""  # where the defaults come from

    def __post_init__(self) -> None:
        side_grasp, side_contact = SIDE_APPROACH[self.approach_axis]
        if self.grasp_rpy is None:
            object.__setattr__(self, "grasp_rpy", side_grasp)
        if self.contact_rpy is None:
            object.__setattr__(self, "contact_rpy", side_contact)

    @property
    def dof(self) -> int:
        """Number of joints the arm moves."""
        return len(self.joints)

    def __repr__(self) -> str:
        return f"ArmSpec({self.name!r}: {self.dof} joints of {self.urdf}, tool {self.tool_frame})"


_UR_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
#: ur5_box's seeds (elbow up, wrist down); the UR3 and UR10 share the UR5's joint layout.
_UR_SEED = (0.0, -1.2, 1.8, -2.2, -1.57, 0.0)


def _ur(name: str) -> ArmSpec:
    return ArmSpec(
        name,
        f"ur_description/urdf/{name}_robot.urdf",
        _UR_JOINTS,
        "tool0",
        base_link="world",
        mount_link="base_link",
        approach_axis="z",
        ik_seed=_UR_SEED,
        source="seed and box frames of ur5_box",
    )


def _baxter(side: str, seed: tuple[float, ...]) -> ArmSpec:
    return ArmSpec(
        f"baxter_{side}",
        "baxter_description/urdf/baxter.urdf",
        tuple(f"{side}_{joint}" for joint in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")),
        f"{side}_gripper",
        base_link="base",
        mount_link=f"{side}_arm_mount",
        approach_axis="z",
        ik_seed=seed,
        held_joints=(f"{side}_e0",),  # the upper-arm roll, as panda_joint3
        robot="baxter",
        source="seed: Baxter's untucked arm posture",
    )


def _tiago(side: str, seed: tuple[float, ...]) -> ArmSpec:
    return ArmSpec(
        f"tiago_dual_{side}",
        "tiago_description/robots/tiago_dual.urdf",
        tuple(f"arm_{side}_{index}_joint" for index in range(1, 8)),
        f"hand_{side}_grasping_frame",
        base_link="base_footprint",
        mount_link="torso_lift_link",
        approach_axis="x",
        ik_seed=seed,
        held_joints=(f"arm_{side}_3_joint",),  # the upper-arm roll, as panda_joint3
        robot="tiago_dual",
        source="seed: a random search for the tool 0.4 m ahead of the shoulder, away from"
        " singularities with and without the held joint",
    )


#: The named arms, by name.
ARMS: dict[str, ArmSpec] = {
    spec.name: spec
    for spec in (
        _ur("ur3"),
        _ur("ur5"),
        _ur("ur10"),
        ArmSpec(
            "panda",
            "panda_description/urdf/panda.urdf",
            tuple(f"panda_joint{index}" for index in range(1, 8)),
            "panda_hand_tcp",
            base_link="panda_link0",
            mount_link="panda_link0",
            approach_axis="z",
            ik_seed=(0.0, -0.47, 0.0, -2.49, 0.0, 2.02, 0.785),
            held_joints=("panda_joint3",),
            grasp_rpy=(math.pi, 0.0, 0.0),  # the hands point down onto the box's ends
            contact_rpy=(math.pi, 0.0, 0.0),
            source="seed, held joint and box frames of panda_box",
        ),
        ArmSpec(
            "kinova",
            "kinova_description/robots/kinova.urdf",
            tuple(f"j2s6s200_joint_{index}" for index in range(1, 7)),
            "j2s6s200_end_effector",
            base_link="base",
            mount_link="j2s6s200_link_base",
            approach_axis="x",
            # The SRDF's arm_up, joint 3 wrapped into its limits (-1.5707 + 2 pi).
            ik_seed=(1.5707, 2.618, 4.7124, 3.1415, 2.618, 0.0),
            source="seed: the SRDF's arm_up",
        ),
        ArmSpec(
            "xarm7",
            "xarm_description/urdf/xarm7.urdf",
            tuple(f"joint{index}" for index in range(1, 8)),
            "link_eef",
            base_link="world",
            mount_link="link_base",
            approach_axis="z",
            ik_seed=(0.0, -0.5, 0.0, 1.2, 0.0, 1.7, 0.0),
            held_joints=("joint3",),  # the upper-arm roll, as panda_joint3
            source="seed: elbow and wrist bent, tool pointing down ahead of the base",
        ),
        ArmSpec(
            "z1",
            "z1_description/urdf/z1.urdf",
            tuple(f"joint{index}" for index in range(1, 7)),
            "gripperMover",  # the SRDF's end effector; its jaw joint is locked
            base_link="world",
            mount_link="link00",
            approach_axis="x",
            ik_seed=(0.0, 1.7, -1.0, 0.8, 0.0, 0.0),
            source="seed: a grid search for the tool 0.26 m ahead of the base, away from"
            " singularities",
        ),
        _baxter("left", (-0.08, -1.0, -1.19, 1.94, 0.67, 1.03, -0.5)),
        _baxter("right", (0.08, -1.0, 1.19, 1.94, -0.67, 1.03, 0.5)),
        _tiago("left", (0.95, 0.12, 1.55, 1.72, 1.5, 0.66, -0.21)),
        _tiago("right", (0.68, -0.09, 1.64, 1.62, 1.69, 0.9, -0.38)),
    )
}

#: Dual-arm robots: one URDF, one base, two arms of :data:`ARMS` (left, right).
DUAL_ARM_ROBOTS: dict[str, tuple[str, str]] = {
    "baxter": ("baxter_left", "baxter_right"),
    "tiago_dual": ("tiago_dual_left", "tiago_dual_right"),
}
