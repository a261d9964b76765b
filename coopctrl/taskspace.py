"""Task spaces: how a tool pose and its Jacobians are read, and where a sensor deflection
puts the tool (the deflection itself, eq 16, is the core's: core/task_space.cpp).

The paper's arms are planar, so its task space is (x, y, phi) with 3x3 Jacobians. A task
space picks the rows of Pinocchio's frame Jacobian (LOCAL_WORLD_ALIGNED: linear velocity
of the frame origin and angular velocity, both in world axes) that the task uses.

:class:`SpatialTaskSpace` is the 6-D generalisation: poses are read as position and
roll-pitch-yaw, but every orientation *difference* is the SO(3) log of the relative
rotation, never a difference of angles. With a sensor of stiffness K_pp = diag(k_t I,
k_r I) the wrench K_pp [p_a - p_c; log3(R_a R_c^T)] is the gradient of a spring energy,
so J^T F is exact and conserves energy (tests/test_spatial.py).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
import pinocchio as pin

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class TaskSpace(ABC):
    """Base class: a task space of dimension :attr:`dim` with rows :attr:`rows` of a twist."""

    #: Short name used in scenario files (``planar`` or ``spatial``).
    name: str
    #: Rows of a LOCAL_WORLD_ALIGNED 6-D twist [v; omega] kept by this task space.
    rows: tuple[int, ...]
    #: Labels of the wrench components, in the order of the task coordinates.
    wrench_labels: tuple[str, ...]
    #: Labels of the pose coordinates.
    pose_labels: tuple[str, ...]
    #: :attr:`rows` as an index array (``take`` is the fastest way to pick rows).
    row_index: np.ndarray

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        cls.row_index = np.array(cls.rows, dtype=np.intp)

    @property
    def dim(self) -> int:
        """Number of task coordinates."""
        return len(self.rows)

    def jacobian(self, model: pin.Model, data: pin.Data, frame_id: int) -> np.ndarray:
        """Task Jacobian of a frame; needs ``computeJointJacobians`` on ``data``."""
        return pin.getFrameJacobian(model, data, frame_id, _LWA).take(self.row_index, 0)

    def jacobian_dot(self, model: pin.Model, data: pin.Data, frame_id: int) -> np.ndarray:
        """Time derivative of :meth:`jacobian`; needs ``computeJointJacobiansTimeVariation``."""
        return pin.getFrameJacobianTimeVariation(model, data, frame_id, _LWA).take(
            self.row_index, 0
        )

    @abstractmethod
    def pose(self, placement: pin.SE3) -> np.ndarray:
        """Task coordinates of a frame placement in the world."""

    #: Whether the sensor's deflection rate needs the two placements (space: the rate of
    #: the SO(3) log), else it is the relative twist ``J_a qd_a - J_c qd_b`` itself.
    nonlinear_rate: bool = False

    @abstractmethod
    def displaced(self, contact: pin.SE3, deflection: np.ndarray):
        """The IK target of a tool placed at ``deflection`` from ``contact``: the inverse of
        the sensor's deflection e = x_a - x_c (eq 16; core/task_space.cpp ``deflection``)."""

    def check_stiffness(self, diagonal: np.ndarray) -> None:
        """Raise :class:`GainError` if K_pp cannot be the stiffness of this task's sensor.

        Any positive diagonal serves in the plane (checked by the caller).
        """
        return None

    def position_error(self, pose: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Distance between rows of poses (N x dim) [m]."""
        n = self.position_dims
        return np.linalg.norm(pose[:, :n] - desired[:, :n], axis=1)

    @abstractmethod
    def orientation_error(self, pose: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Orientation error between rows of poses (N x dim) [rad]."""

    #: How many leading pose coordinates are a position.
    position_dims: int


class PlanarTaskSpace(TaskSpace):
    """Motion in the world x-y plane: x = (x, y, phi) with phi the rotation about z."""

    name = "planar"
    rows = (0, 1, 5)
    wrench_labels = ("F_x", "F_y", "T_z")
    pose_labels = ("x", "y", "phi")
    position_dims = 2

    # Both read each 4x4 placement matrix once, into Python floats: for the 2 to 3 numbers
    # a planar pose needs, that is cheaper than numpy on the 3x3 rotations.

    def pose(self, placement: pin.SE3) -> np.ndarray:
        (r00, _, _, x), (r10, _, _, y) = placement.homogeneous.tolist()[:2]
        return np.array([x, y, math.atan2(r10, r00)])

    def displaced(self, contact: pin.SE3, deflection: np.ndarray) -> np.ndarray:
        return self.pose(contact) + deflection

    def orientation_error(self, pose: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Signed angle between rows of poses [rad]."""
        return pose[:, 2] - desired[:, 2]


class SpatialTaskSpace(TaskSpace):
    """Motion in space: x = (position, roll-pitch-yaw), twists [v; omega] in world axes.

    The pose coordinates serve the reference and the plots only; deflections and IK
    errors use the SO(3) log: e = [p_a - p_c; log3(R_a R_c^T)].
    """

    name = "spatial"
    rows = (0, 1, 2, 3, 4, 5)
    wrench_labels = ("F_x", "F_y", "F_z", "T_x", "T_y", "T_z")
    pose_labels = ("x", "y", "z", "roll", "pitch", "yaw")
    position_dims = 3
    nonlinear_rate = True

    def pose(self, placement: pin.SE3) -> np.ndarray:
        return np.concatenate([placement.translation, pin.rpy.matrixToRpy(placement.rotation)])

    def displaced(self, contact: pin.SE3, deflection: np.ndarray) -> pin.SE3:
        deflection = np.asarray(deflection, dtype=float)
        return pin.SE3(
            pin.exp3(deflection[3:]).dot(contact.rotation), contact.translation + deflection[:3]
        )

    def check_stiffness(self, diagonal: np.ndarray) -> None:
        """The rotational stiffness must be the same about every axis (k_r I).

        Only then is K_pp log3(R_a R_c^T) the gradient of an energy (k_r |theta|^2 / 2), so
        that the spring neither creates nor destroys energy.
        """
        from .errors import GainError

        rotational = diagonal[3:]
        if not np.allclose(rotational, rotational[0], rtol=1e-12, atol=0.0):
            raise GainError(
                f"spatial K_pp needs one rotational stiffness about every axis (k_r I), got"
                f" {rotational.tolist()} for T_x, T_y, T_z"
            )

    def orientation_error(self, pose: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Angle of the rotation between rows of poses, |log3(R R_d^T)| [rad]."""
        return np.array(
            [
                np.linalg.norm(
                    pin.log3(pin.rpy.rpyToMatrix(*row[3:]).dot(pin.rpy.rpyToMatrix(*aim[3:]).T))
                )
                for row, aim in zip(pose, desired, strict=True)
            ]
        )


TASK_SPACES: dict[str, type[TaskSpace]] = {"planar": PlanarTaskSpace, "spatial": SpatialTaskSpace}


def task_space(name: str) -> TaskSpace:
    """The task space called ``name`` (``planar`` or ``spatial``)."""
    from .errors import ModelError

    try:
        return TASK_SPACES[name]()
    except KeyError:
        raise ModelError(
            f"unknown task space '{name}'; known: {', '.join(sorted(TASK_SPACES))}"
        ) from None
