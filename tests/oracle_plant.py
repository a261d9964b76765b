"""The plant in Python: the oracle the core's plant (``core/plant.cpp``) is checked against.

The readable statement of the plant's per-step equations, as coopctrl's plant computed
them before the core took them over. With F_a the wrench the follower's tool applies to
the object (README "Conventions"),

    F_a = K_pp e(x_a, x_c)                                                (eq 16)
    H_b* qdd_b + n_b* = tau_b + D_b + J_c^T F_a                           (eq 6)
    H_a qdd_a + C_a   = tau_a + D_a - J_a^T F_a                           (eq 1)

both arms as one Pinocchio model, integrated with classic RK4. :class:`OraclePlant` works
on a :class:`~coopctrl.plant.SimulatedPlant`'s public state, truth and disturbance, so the
oracle loop (tests/oracle.py) can drive it in place of the core and hand the plant back
where it ended. test_oracle_plant.py holds the core to it piece by piece.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from coopctrl.errors import DivergenceError
from coopctrl.plant import Measurement, SimulatedPlant

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def deflection(task, tool: pin.SE3, contact: pin.SE3) -> np.ndarray:
    """Sensor deflection e = x_a - x_c of the follower's tool from the contact (eq 16): in
    the plane (x, y) and the angle of R_c^T R_a; in space [p_a - p_c; log3(R_a R_c^T)]."""
    if task.nonlinear_rate:
        return np.concatenate(
            [
                tool.translation - contact.translation,
                pin.log3(tool.rotation.dot(contact.rotation.T)),
            ]
        )
    # The angle of R_c^T R_t from its first column: (cos, sin) = (R_c^T R_t)[0:2, 0].
    (t00, _, _, t0), (t10, _, _, t1), (t20, _, _, _), _ = tool.homogeneous.tolist()
    (c00, c01, _, c0), (c10, c11, _, c1), (c20, c21, _, _), _ = contact.homogeneous.tolist()
    cosine = c00 * t00 + c10 * t10 + c20 * t20
    sine = c01 * t00 + c11 * t10 + c21 * t20
    return np.array([t0 - c0, t1 - c1, math.atan2(sine, cosine)])


def deflection_rate(tool, contact, relative: np.ndarray, contact_twist: np.ndarray):
    """de/dt in space, exactly, from the relative twist J_a qd_a - J_c qd_b and the
    contact's twist: theta = log3(R_e), R_e = R_a R_c^T has the world angular velocity
    omega_e = omega_a - R_e omega_c, and d(log3 R)/dt = Jlog3(R) R^T omega_e (in the plane
    de/dt is the relative twist itself).

    Since theta is an eigenvector of R_e and of Jlog3(R_e)^T, theta . de/dt = theta .
    (omega_a - omega_c): the rotational spring's power matches J^T F exactly.
    """
    R_e = tool.rotation.dot(contact.rotation.T)
    omega_c = contact_twist[3:]
    omega_e = relative[3:] + omega_c - R_e.dot(omega_c)
    rate = relative.copy()
    rate[3:] = pin.Jlog3(R_e).dot(R_e.T.dot(omega_e))
    return rate


class OraclePlant:
    """A :class:`~coopctrl.plant.PlantInterface` that steps ``plant``'s state in Python.

    Its state and time stay ``plant``'s (each step ends with ``plant.adopt`` and
    ``plant.apply_due_changes``); the disturbance is ``plant.external_torque``.
    """

    def __init__(self, plant: SimulatedPlant) -> None:
        self.plant = plant
        self.data = self.both.model.createData()
        self.kept = None  # (key, kinematics) of the last joint positions asked for

    @property
    def both(self):
        """The plant's combined model of both arms, current with its truth (one object)."""
        return self.plant.combined_model()

    @property
    def time(self) -> float:
        return self.plant.time

    def kinematics(self, q: np.ndarray):
        """F_a (eq 16), the task rows of J_a - J_c on [q_b, q_a] and the two placements
        (tool, contact) at joint positions ``q`` = [q_b, q_a].

        Those of the last ``q`` (and stiffness) are kept, so that a step's first stage and
        the next measurement cost no pass, as in the Python loop the benchmarks time.
        """
        key = q.tobytes() + self.plant.stiffness.tobytes()
        if self.kept is None or self.kept[0] != key:
            self.kept = key, self.kinematics_pass(q)
        return self.kept[1]

    def kinematics_pass(self, q: np.ndarray):
        """:meth:`kinematics` computed: one Jacobian pass, two placements and Jacobians."""
        model, data, both = self.both.model, self.data, self.both
        task = self.plant.system.task
        pin.computeJointJacobians(model, data, q)
        tool = pin.updateFramePlacement(model, data, both.tool_frame_id).copy()
        contact = pin.updateFramePlacement(model, data, both.contact_frame_id).copy()
        relative = (
            pin.getFrameJacobian(model, data, both.tool_frame_id, _LWA)
            - pin.getFrameJacobian(model, data, both.contact_frame_id, _LWA)
        ).take(task.row_index, 0)
        return self.plant.stiffness * deflection(task, tool, contact), relative, (tool, contact)

    def sensor(self, state: np.ndarray):
        """F_a, dF_a/dt = K_pp de/dt, J_c and J_a at ``state``. In the plane
        de/dt = J_a qd_a - J_c qd_b; in space the task's exact rate of the SO(3) log."""
        nq, nb = self.both.model.nq, self.both.leader_nv
        wrench, relative, placements = self.kinematics(state[:nq])
        v = state[nq:]
        contact_twist = relative[:, :nb].dot(v[:nb])  # -J_c qd_b
        rate = relative[:, nb:].dot(v[nb:]) + contact_twist
        task = self.plant.system.task
        if task.nonlinear_rate:
            rate = deflection_rate(*placements, rate, -contact_twist)
        return wrench, self.plant.stiffness * rate, -relative[:, :nb], relative[:, nb:].copy()

    def acceleration(self, q: np.ndarray, v: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """qdd of both arms (eq 1, 6, 16) under the joint torques ``torque`` plus the
        sensor's generalised forces -(J_a - J_c)^T F_a on [q_b, q_a]."""
        wrench, relative, _ = self.kinematics(q)
        return pin.aba(self.both.model, self.data, q, v, torque - relative.T.dot(wrench))

    def held(self, tau: np.ndarray, t: float) -> np.ndarray:
        """The joint torques at ``t``: the controller's ``tau`` plus the disturbance."""
        disturbance = self.plant.external_torque(t)
        return tau if disturbance is None else tau + disturbance

    def derivative(self, t, state, tau_leader, tau_follower) -> np.ndarray:
        """d(state)/dt = [v, qdd] (eq 1, 6, 16) for held torques and D(t)."""
        nq = self.both.model.nq
        tau = self.held(np.concatenate([tau_leader, tau_follower]), t)
        return np.concatenate((state[nq:], self.acceleration(state[:nq], state[nq:], tau)))

    def rk4(self, state: np.ndarray, t: float, tau: np.ndarray, h: float) -> np.ndarray:
        """One classic RK4 step of length ``h`` from ``state`` at ``t``: D at t, t + h/2
        (stages 2 and 3) and t + h."""
        n = self.both.model.nq

        def stage(x: np.ndarray, held: np.ndarray) -> np.ndarray:
            return np.concatenate((x[n:], self.acceleration(x[:n], x[n:], held)))

        held, held_mid = self.held(tau, t), self.held(tau, t + h / 2)
        k1 = stage(state, held)
        k2 = stage(state + (h / 2) * k1, held_mid)
        k3 = stage(state + (h / 2) * k2, held_mid)
        k4 = stage(state + h * k3, self.held(tau, t + h))
        # The weighted sum as one product, the bits the regression recordings hold.
        weights = np.array([h / 6, h / 3, h / 3, h / 6])
        return state + weights.dot(np.array([k1, k2, k3, k4]))

    def measure(self) -> Measurement:
        """The plant's joint states, F_a and dF_a/dt at its time."""
        p = self.plant
        wrench, rate, _, _ = self.sensor(p.state)
        return Measurement(
            p.time, p.q_leader.copy(), p.v_leader.copy(), p.q_follower.copy(),
            p.v_follower.copy(), wrench, rate,
        )  # fmt: skip

    def step(self, tau_leader, tau_follower, duration: float) -> None:
        """``substeps`` RK4 steps under held torques, the divergence checks, then the
        parameter changes due (as SimulatedPlant.step)."""
        p = self.plant
        tau = np.concatenate([tau_leader, tau_follower]).astype(float)
        if not np.all(np.isfinite(tau)):
            raise DivergenceError(
                f"t = {p.time:.4f} s: controller returned non-finite torques"
                f" (leader {tau_leader}, follower {tau_follower})"
            )
        h = duration / p.substeps
        state, t = p.state, p.time
        for _ in range(p.substeps):
            state = self.rk4(state, t, tau, h)
            t += h
        self.check(state, t)
        p.apply_due_changes()

    def check(self, state: np.ndarray, t: float) -> None:
        """Take ``state`` at ``t`` into the plant unless it diverged (NaN, a joint speed
        above max_speed); then the deflection limit, on the state taken."""
        p = self.plant
        if not np.all(np.isfinite(state)):
            raise DivergenceError(f"t = {t:.4f} s: the plant state became NaN or infinite")
        speed = float(np.max(np.abs(state[self.both.model.nq :])))
        if speed > p.max_speed:
            raise DivergenceError(
                f"t = {t:.4f} s: a joint speed reached {speed:.3g} rad/s"
                f" (limit {p.max_speed:g}); the closed loop diverged"
            )
        p.adopt(state, t)
        wrench = self.sensor(state)[0]
        deflection = float(np.max(np.abs(wrench / p.stiffness)))
        if deflection > p.max_deflection:
            raise DivergenceError(
                f"t = {t:.4f} s: the sensor deflection reached {deflection:.3g}"
                f" (limit {p.max_deflection:g}); the arms lost contact or crushed the object"
            )
