"""Task spaces: how a tool pose, the sensor deflection and their Jacobians are read.

The paper's arms are planar, so its task space is (x, y, phi) with 3x3 Jacobians. A task
space picks the rows of Pinocchio's frame Jacobian (LOCAL_WORLD_ALIGNED: linear velocity
of the frame origin and angular velocity, both in world axes) that the task uses.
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

    @abstractmethod
    def deflection(self, tool: pin.SE3, contact: pin.SE3) -> np.ndarray:
        """Sensor deflection e = x_a - x_c between the follower's tool and the contact point.

        Its time derivative is ``J_a qd_a - J_c qd_b`` with the Jacobians of :meth:`jacobian`.
        """


class PlanarTaskSpace(TaskSpace):
    """Motion in the world x-y plane: x = (x, y, phi) with phi the rotation about z."""

    name = "planar"
    rows = (0, 1, 5)
    wrench_labels = ("F_x", "F_y", "T_z")
    pose_labels = ("x", "y", "phi")

    # Both read each 4x4 placement matrix once, into Python floats: for the 2 to 3 numbers
    # a planar pose needs, that is cheaper than numpy on the 3x3 rotations.

    def pose(self, placement: pin.SE3) -> np.ndarray:
        (r00, _, _, x), (r10, _, _, y) = placement.homogeneous.tolist()[:2]
        return np.array([x, y, math.atan2(r10, r00)])

    def deflection(self, tool: pin.SE3, contact: pin.SE3) -> np.ndarray:
        # The angle of R_c^T R_t from its first column: (cos, sin) = (R_c^T R_t)[0:2, 0].
        (t00, _, _, t0), (t10, _, _, t1), (t20, _, _, _), _ = tool.homogeneous.tolist()
        (c00, c01, _, c0), (c10, c11, _, c1), (c20, c21, _, _), _ = contact.homogeneous.tolist()
        cosine = c00 * t00 + c10 * t10 + c20 * t20
        sine = c01 * t00 + c11 * t10 + c21 * t20
        return np.array([t0 - c0, t1 - c1, math.atan2(sine, cosine)])


TASK_SPACES: dict[str, type[TaskSpace]] = {"planar": PlanarTaskSpace}


def task_space(name: str) -> TaskSpace:
    """The task space called ``name`` (``planar``)."""
    from .errors import ModelError

    try:
        return TASK_SPACES[name]()
    except KeyError:
        raise ModelError(
            f"unknown task space '{name}'; known: {', '.join(sorted(TASK_SPACES))}"
        ) from None
