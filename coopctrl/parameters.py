"""Inertial parameters by readable name, and the regressors W_b and W_f of eq 11 and 19.

A parameter is named ``role.body.kind`` (``leader.link3.mass``, ``follower.link3.Izz``) or,
for the carried object, ``object.kind`` (``object.mass``, ``object.Izz``). Kinds:

- ``mass``: the body's mass, its centre of mass and central inertia held fixed;
- ``Ixx Ixy Iyy Ixz Iyz Izz``: the inertia tensor about the centre of mass, in body axes;
- ``mx my mz``: first moments m c. If any of them is chosen for a body, that body is
  described by Pinocchio's standard dynamic parameters instead: mass with the first
  moments held fixed, and the inertia tensor about the body frame's origin.

In either description the torque is linear in the chosen parameters, so for the selected
parameters p the inverse dynamics are ``tau(q, v, a) = W(q, v, a) p + (rest)``. Each body's
part is ``Y_j A B``: Pinocchio's joint torque regressor Y_j of the joint j that carries the
body (``computeJointTorqueRegressor``, one call for every joint), the constant 10 x 10 map
A from the body's dynamic parameters in its own frame to those it adds to joint j (linear,
from the body's fixed placement on the joint), and a constant 10 x k matrix B from the
chosen description.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import DimensionError, InertiaError, ParameterError
from .model import Arm, TwoArmSystem, check_body_inertia

#: Kinds of parameter, in Pinocchio's dynamic-parameter order where it applies.
KINDS = ("mass", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
_INERTIA_INDEX = {"Ixx": 4, "Ixy": 5, "Iyy": 6, "Ixz": 7, "Iyz": 8, "Izz": 9}
_FIRST_MOMENTS = ("mx", "my", "mz")


@dataclass(frozen=True)
class BodyBlock:
    """The adapted parameters of one body, for laws that need them body by body.

    ``indices`` are the body's positions in the parameter vector; ``B`` (10 x k) maps a
    change of those parameters to the change of the body's dynamic parameters
    pi = (m, m c, I about the body frame's origin, Pinocchio's order) in its own frame,
    and ``standard`` says which description the body uses (module docstring).
    """

    role: str
    body: str
    kinds: tuple[str, ...]
    indices: np.ndarray
    B: np.ndarray
    standard: bool


@dataclass(frozen=True)
class Parameter:
    """One inertial parameter: which arm model, which body, which kind."""

    name: str
    role: str
    body: str
    kind: str


def parse_parameter(name: str, system: TwoArmSystem) -> Parameter:
    """Split ``role.body.kind`` (or ``object.kind``) and check that the body exists."""
    parts = name.split(".")
    if len(parts) == 2 and parts[0] == "object":
        role, body, kind = (
            "leader",
            system.leader.model.frames[system.object_frame_id].name,
            parts[1],
        )
    elif len(parts) == 3 and parts[0] in ("leader", "follower"):
        role, body, kind = parts
    else:
        raise ParameterError(
            f"parameter '{name}' must read 'object.KIND', 'leader.BODY.KIND' or"
            f" 'follower.BODY.KIND' with KIND one of {', '.join(KINDS)}"
        )
    if kind not in KINDS:
        raise ParameterError(f"parameter '{name}': kind '{kind}' is not one of {', '.join(KINDS)}")
    bodies = system.arm(role).bodies
    if body not in bodies:
        raise ParameterError(
            f"parameter '{name}': {role} has no body '{body}'; bodies: {', '.join(bodies)}"
        )
    return Parameter(name, role, body, kind)


def _uses_first_moments(parameters: Iterable[Parameter], body: str) -> bool:
    return any(p.body == body and p.kind in _FIRST_MOMENTS for p in parameters)


def _column(kind: str, inertia: pin.Inertia, standard: bool) -> np.ndarray:
    """d(dynamic parameters)/d(parameter) for one kind, at the body's current inertia."""
    column = np.zeros(10)
    if kind == "mass":
        column[0] = 1.0
        if not standard:
            c = inertia.lever
            column[1:4] = c
            # I_origin = I_c + m S(c), S(c) = (c.c) 1 - c c^T, in Pinocchio's order.
            column[4:10] = [
                c[1] ** 2 + c[2] ** 2,
                -c[0] * c[1],
                c[0] ** 2 + c[2] ** 2,
                -c[0] * c[2],
                -c[1] * c[2],
                c[0] ** 2 + c[1] ** 2,
            ]
    elif kind in _FIRST_MOMENTS:
        column[1 + _FIRST_MOMENTS.index(kind)] = 1.0
    else:
        column[_INERTIA_INDEX[kind]] = 1.0
    return column


def parameter_value(kind: str, inertia: pin.Inertia, standard: bool) -> float:
    """Value of a parameter of ``kind`` for a body of the given inertia."""
    if kind == "mass":
        return float(inertia.mass)
    if kind in _FIRST_MOMENTS:
        return float(inertia.mass * inertia.lever[_FIRST_MOMENTS.index(kind)])
    index = _INERTIA_INDEX[kind]
    if standard:
        return float(inertia.toDynamicParameters()[index])
    return float(_vech(inertia.inertia)[index - 4])


def _vech(tensor: np.ndarray) -> np.ndarray:
    """The six entries of a symmetric 3x3 tensor in Pinocchio's order xx, xy, yy, xz, yz, zz."""
    return tensor[[0, 0, 1, 0, 1, 2], [0, 1, 1, 2, 2, 2]]


def _unvech(entries: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_vech`."""
    xx, xy, yy, xz, yz, zz = entries
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


class ParameterSet:
    """The unknown parameters P_b (leader + object) and P_f (follower) of one study.

    ``names`` fixes the order of the parameter vector. The description (B matrices) is
    taken from ``system`` at construction: use the controller's nominal system.
    """

    def __init__(self, system: TwoArmSystem, names: Sequence[str]) -> None:
        if len(set(names)) != len(names):
            raise ParameterError(f"parameter names repeat: {list(names)}")
        self.names = tuple(names)
        self.parameters = tuple(parse_parameter(name, system) for name in self.names)
        self.role_indices = {
            role: np.array([i for i, p in enumerate(self.parameters) if p.role == role], dtype=int)
            for role in ("leader", "follower")
        }
        self._standard = {
            (p.role, p.body): _uses_first_moments(
                [o for o in self.parameters if o.role == p.role], p.body
            )
            for p in self.parameters
        }
        # Per role: list of (the joint's columns of the joint torque regressor, 10 x k
        # matrix A B, column indices in the role's block).
        self._blocks: dict[str, list[tuple[slice, np.ndarray, np.ndarray]]] = {}
        #: The adapted parameters body by body (:class:`BodyBlock`), leader's first.
        self.bodies: list[BodyBlock] = []
        for role in ("leader", "follower"):
            arm = system.arm(role)
            blocks = []
            selected = [p for p in self.parameters if p.role == role]
            for body in dict.fromkeys(p.body for p in selected):
                columns = [j for j, p in enumerate(selected) if p.body == body]
                standard = self._standard[(role, body)]
                B = np.column_stack(
                    [_column(selected[j].kind, arm.bodies[body].inertia, standard) for j in columns]
                )
                joint = arm.bodies[body].joint_id
                placement = arm.model.frames[arm.bodies[body].frame_id].placement
                regressor_columns = slice(10 * (joint - 1), 10 * joint)
                blocks.append(
                    (regressor_columns, placement_map(placement).dot(B), np.array(columns))
                )
                self.bodies.append(
                    BodyBlock(
                        role,
                        body,
                        tuple(selected[j].kind for j in columns),
                        self.role_indices[role][columns],
                        B,
                        standard,
                    )
                )
            self._blocks[role] = blocks
        # Roles whose parameters all sit on one body, in order: W is that body's block.
        self._one_block = {
            role: len(blocks) == 1 and blocks[0][2].tolist() == list(range(self.size(role)))
            for role, blocks in self._blocks.items()
        }

    def __len__(self) -> int:
        return len(self.names)

    def regressor_blocks(self, role: str) -> list[tuple[int, np.ndarray, list[int]]]:
        """The blocks of ``role``'s regressor: (Pinocchio joint id, the 10 x k map A B,
        columns of the role's parameters), one per adapted body; W of ``role`` is the joint
        torque regressor's 10 columns of each joint times its A B (eq 24)."""
        return [
            (columns.start // 10 + 1, AB, [int(c) for c in indices])
            for columns, AB, indices in self._blocks[role]
        ]

    def size(self, role: str) -> int:
        """Number of parameters of ``role`` (r for the leader, s for the follower)."""
        return len(self.role_indices[role])

    def values(self, system: TwoArmSystem) -> np.ndarray:
        """The parameter vector of ``system`` (true values for a plant, nominal for a model)."""
        return np.array(
            [
                parameter_value(
                    p.kind,
                    system.arm(p.role).bodies[p.body].inertia,
                    self._standard[(p.role, p.body)],
                )
                for p in self.parameters
            ]
        )

    def apply(self, system: TwoArmSystem, values: np.ndarray) -> None:
        """Set this set's parameters of ``system`` to the vector ``values``."""
        vector = np.asarray(values, dtype=float).reshape(-1)
        if vector.shape != (len(self.names),):
            raise DimensionError(
                f"expected {len(self.names)} values for {list(self.names)}, got {vector.shape[0]}"
            )
        set_parameters(system, dict(zip(self.names, vector, strict=True)))

    def regressor(
        self, role: str, arm: Arm, q: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> np.ndarray:
        """W with tau = W p + rest, for the parameters of ``role`` at state (q, v, a).

        W_b of eq 11 is ``regressor('leader', ..., a=qdd_db)``; W_f of eq 19 is
        ``regressor('follower', ..., a=alpha)``, an inverse-dynamics regressor (README,
        "Conventions").
        """
        blocks = self._blocks[role]
        if not blocks:
            return np.zeros((arm.nv, 0))
        Y = pin.computeJointTorqueRegressor(arm.model, arm.data, q, v, a)
        if self._one_block[role]:
            joint_columns, AB, _ = blocks[0]
            return Y[:, joint_columns].dot(AB)
        W = np.zeros((arm.nv, self.size(role)))
        for joint_columns, AB, columns in blocks:
            W[:, columns] = Y[:, joint_columns].dot(AB)
        return W

    def momentum_regressors(
        self, role: str, arm: Arm, q: np.ndarray, v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Y_p, Y_c with H(q) qd = Y_p p + (rest) and C(q, qd)^T qd = Y_c p + (rest).

        The generalised momentum of the arm is p_i = S_i^T sum_j h_j over the bodies j that
        joint i carries, with S_i joint i's motion subspace and h_j body j's spatial
        momentum, both in world axes; its rate is tau - g + C^T qd with the i-th entry of
        C^T qd equal to Sdot_i^T sum_j h_j (Sdot_i = v_i x S_i, Pinocchio's C, for which
        Hdot = C + C^T). h_j is linear in the body's dynamic parameters (Pinocchio's
        ``bodyRegressor`` at zero velocity and acceleration v_j gives I_j v_j), so both
        regressors are exact: J_j^T X_j^* Y_h(v_j) A B and Jdot_j^T X_j^* Y_h(v_j) A B, with
        J_j, Jdot_j the WORLD Jacobian of joint j and its rate (columns S_i, Sdot_i of the
        joints that carry it) and A B the map of :meth:`regressor`.
        """
        size = self.size(role)
        Y_p, Y_c = np.zeros((arm.nv, size)), np.zeros((arm.nv, size))
        blocks = self._blocks[role]
        if not blocks:
            return Y_p, Y_c
        model, data = arm.model, arm.data
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        zero = pin.Motion.Zero()
        for joint_columns, AB, columns in blocks:
            joint = joint_columns.start // 10 + 1
            momentum = (
                data.oMi[joint].toDualActionMatrix().dot(pin.bodyRegressor(zero, data.v[joint]))
            ).dot(AB)
            J = pin.getJointJacobian(model, data, joint, pin.ReferenceFrame.WORLD)
            J_dot = pin.getJointJacobianTimeVariation(model, data, joint, pin.ReferenceFrame.WORLD)
            Y_p[:, columns] += J.T.dot(momentum)
            Y_c[:, columns] += J_dot.T.dot(momentum)
        return Y_p, Y_c


def placement_map(placement: pin.SE3) -> np.ndarray:
    """A: the dynamic parameters that a body at ``placement`` in its joint's frame adds to
    the joint's, from the body's own (in its frame), as ``A @ pi_body``.

    The map is linear in pi_body (the m, m c and I about the origin of Pinocchio's
    parameter vector transform linearly under a fixed placement), so its columns are the
    images of a unit mass at the origin and of that mass plus each unit parameter.
    """
    unit = np.zeros(10)
    unit[0] = 1.0

    def placed(parameters: np.ndarray) -> np.ndarray:
        inertia = pin.Inertia.FromDynamicParameters(parameters)
        return placement.act(inertia).toDynamicParameters()

    A = np.empty((10, 10))
    A[:, 0] = placed(unit)
    for index in range(1, 10):
        shifted = unit.copy()
        shifted[index] = 1.0
        A[:, index] = placed(shifted) - A[:, 0]
    return A


def set_parameters(system: TwoArmSystem, values: dict[str, float]) -> None:
    """Set inertial parameters of ``system`` by name (see the module docstring).

    A body whose first moments are among ``values`` is set in Pinocchio's standard
    description; otherwise mass and central inertia are set with the centre of mass fixed.
    """
    parsed = [(parse_parameter(name, system), float(value)) for name, value in values.items()]
    for parameter, value in parsed:
        if not np.isfinite(value) or (parameter.kind == "mass" and value <= 0.0):
            raise ParameterError(
                f"parameter '{parameter.name}' = {value!r}; expected a finite value"
                + (" > 0" if parameter.kind == "mass" else "")
            )
    original = {
        (p.role, p.body): system.arm(p.role).bodies[p.body].inertia.copy() for p, _ in parsed
    }
    try:
        for parameter, value in parsed:
            arm = system.arm(parameter.role)
            standard = _uses_first_moments(
                [p for p, _ in parsed if p.role == parameter.role], parameter.body
            )
            try:
                inertia = _with(parameter.kind, arm.bodies[parameter.body].inertia, value, standard)
            except RuntimeError as error:  # Pinocchio refuses a non-positive inertia tensor
                raise ParameterError(
                    f"parameter '{parameter.name}' = {value!r} makes the inertia of"
                    f" '{parameter.body}' non-physical ({error}); expected a positive definite"
                    " inertia tensor (principal moments > 0)"
                ) from None
            arm.set_inertia(parameter.body, inertia)
        _check_physical(system, parsed)
    except ParameterError:
        for (role, body), inertia in original.items():
            system.arm(role).set_inertia(body, inertia)
        raise


def _check_physical(system: TwoArmSystem, parsed: list[tuple[Parameter, float]]) -> None:
    """Each body the values changed is a physical rigid body once they are all set.

    In the planar task the bodies turn about z only, so their moments about x and y never
    enter the dynamics: there a body is physical with a mass and an Izz > 0 (which the
    values' own checks ensure), whatever the URDF's Ixx and Iyy.
    """
    if system.task.name == "planar":
        return
    for role, body in dict.fromkeys((p.role, p.body) for p, _ in parsed):
        arm = system.arm(role)
        try:
            check_body_inertia(arm.bodies[body].inertia, body, arm.name)
        except InertiaError as error:
            names = ", ".join(
                f"'{p.name}' = {value!r}" for p, value in parsed if (p.role, p.body) == (role, body)
            )
            raise ParameterError(
                f"parameters {names} make '{body}' non-physical: {error}",
                key=next(p.name for p, _ in parsed if (p.role, p.body) == (role, body)),
                value=error.value,
            ) from None


def _with(kind: str, inertia: pin.Inertia, value: float, standard: bool) -> pin.Inertia:
    """``inertia`` with one parameter set to ``value`` in the given description."""
    if standard:
        params = inertia.toDynamicParameters()
        index = (
            0
            if kind == "mass"
            else (
                1 + _FIRST_MOMENTS.index(kind) if kind in _FIRST_MOMENTS else _INERTIA_INDEX[kind]
            )
        )
        params[index] = value
        return pin.Inertia.FromDynamicParameters(params)
    if kind == "mass":
        return pin.Inertia(value, inertia.lever, inertia.inertia)
    if kind in _FIRST_MOMENTS:
        raise ParameterError(f"first moment '{kind}' needs the standard description")
    entries = _vech(inertia.inertia)
    entries[_INERTIA_INDEX[kind] - 4] = value
    return pin.Inertia(inertia.mass, inertia.lever, _unvech(entries))
