"""Linearly implicit physics steps for the PyBullet plant: the stiff forces, stabilised.

PyBullet integrates a torque-controlled multibody with semi-implicit Euler,
``M (v+ - v) = h (tau - c(q, v))``, ``q+ = q + h v+``, and the torques it is given are held
over the step. The forces this plant applies itself are stiff: the pads (``k = 5e4`` N/m on
fingertips of a few grams), their regularised friction (``mu f_n / v_eps`` N s/m), stage 2's
force feedback (``k_F`` times the pad) and its finger damping (``k_d`` on joints of
``1e-6`` kg m^2). Taken explicitly they need steps of 0.25 ms or less.

A linearly implicit (backward) Euler step evaluates those forces at the end of the step,
``F(q + h v+, v+) ~ F + K h v+ + D (v+ - v)`` with ``K = dF/dq``, ``D = dF/dv``:

``(M - h D - h^2 K) dv = h (tau - c + h K v)``, ``dv = v+ - v``,

which is stable for any step on a passive spring-damper. Giving PyBullet the torques
``tau + h K (v + dv) + D dv`` makes its explicit step this implicit one (the same URDF gives
PyBullet and Pinocchio the same ``M`` and ``c``): :func:`implicit_torques`.

:class:`StiffForceJacobians` builds ``K`` and ``D`` of the plant's forces over the robot's
and the object chain's velocities: pads along the contact normal (``-k n n^T``,
``-d n n^T`` on the relative motion of fingertip and object), the friction's viscous part,
stage 2's ``k_F`` feedback of the sensed force, its ``k_P`` fingertip stiffness, finger
damping and the arm's computed-torque gains. Omitted, as they are not stiff: the turning
of the contact normal with the motion (terms ``f_n dn/dq``), gravity's and the friction
magnitude's dependence on the configuration, and the force integral's step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .._validate import FloatArray
from ..control.force import ParallelForceController

__all__ = ["StiffForceJacobians", "implicit_torques"]


def implicit_torques(
    h: float,
    mass: FloatArray,
    bias: FloatArray,
    forces: FloatArray,
    stiffness: FloatArray,
    damping: FloatArray,
    velocity: FloatArray,
) -> FloatArray:
    """The generalized forces whose explicit Euler step is the linearly implicit one.

    Solves ``(M - h D - h^2 K) dv = h (F - c + h K v)`` and returns
    ``F + h K (v + dv) + D dv``: with it, ``v + h M^-1 (F' - c)`` equals the ``v+`` of
    backward Euler on the linearised forces ``F + K h v+ + D (v+ - v)``.

    Args:
        h: Step (s).
        mass: Mass matrix ``M`` (n, n).
        bias: ``c(q, v)``, Coriolis, centrifugal and gravity forces (n,).
        forces: The explicit generalized forces ``F`` at the step's start (n,).
        stiffness: ``K = dF/dq`` (n, n).
        damping: ``D = dF/dv`` (n, n).
        velocity: ``v`` (n,).

    Returns:
        The corrected generalized forces (n,).
    """
    hK = h * stiffness
    system = mass - h * (damping + hK)
    dv = np.linalg.solve(system, h * (forces - bias + hK @ velocity))
    return forces + hK @ (velocity + dv) + damping @ dv


class StiffForceJacobians:
    """``K = dF/dq`` and ``D = dF/dv`` of the plant's stiff forces (see the module).

    Coordinates: the robot's ``nv`` velocities, then the object chain's (x, y, yaw) if the
    object is free. ``F`` is stage 2's torques plus the pads' generalized forces.

    Args:
        controller: Stage 2 (its gains, finger and arm columns).
        stiffness: Pad stiffness ``k`` (N/m).
        damping: Pad damping ``d`` (N s/m).
        friction_velocity: ``v_eps`` of the friction's ``tanh`` (m/s).
        object_dofs: 3 for the planar object chain, 0 for a fixed object.
    """

    def __init__(
        self,
        controller: ParallelForceController,
        stiffness: float,
        damping: float,
        friction_velocity: float,
        object_dofs: int,
    ):
        self.controller = controller
        self.pad_stiffness = float(stiffness)
        self.pad_damping = float(damping)
        self.friction_velocity = float(friction_velocity)
        nv = controller.robot.nv
        self.object_dofs = int(object_dofs)
        self.size = nv + self.object_dofs
        self._finger_masks = controller._finger_mask  # (N, nv): tip k's finger joints
        self._finger_rows = controller._finger_rows  # (3N, nv): the same per row x, y, z
        self._arm_columns = np.zeros(nv)
        self._arm_columns[controller.arm_joints] = 1.0
        self._arm_pairs = np.outer(self._arm_columns, self._arm_columns)  # arm-arm entries
        self._gains: object = None  # the gains the next two were made from
        self._push_masks = self._finger_damping = np.zeros(0)

    def _follow_gains(self) -> None:
        """The gain-dependent matrices, rebuilt when the controller's gains are replaced."""
        gains = self.controller.gains
        if gains is self._gains:
            return
        masks = self._finger_masks
        self._push_masks = masks + self._arm_columns if gains.arm_force_feedforward else masks
        self._finger_damping = np.diag(gains.damping * self.controller._finger_columns)
        self._gains = gains

    def __call__(
        self,
        mass: FloatArray,
        jacobians: FloatArray,
        normals: Sequence[Sequence[float]],
        normal_forces: Sequence[float],
        friction: Sequence[float],
        relative_velocities: Sequence[Sequence[float]],
        offsets: Sequence[Sequence[float]],
        force_controlled: np.ndarray,
    ) -> tuple[FloatArray, FloatArray]:
        """``(K, D)``, each (n, n), at one state.

        Args:
            mass: The robot's joint-space mass matrix (nv, nv), for the arm's gains.
            jacobians: Fingertip twist Jacobians (N, 6, nv) (linear rows used).
            normals: Outward unit contact normals (N, 3).
            normal_forces: Pad normal forces ``f_n`` (N,); a pad with ``f_n <= 0`` is off.
            friction: Coulomb coefficients (N,).
            relative_velocities: Fingertip velocity minus the object's material velocity at
                the pad centre (N, 3).
            offsets: Pad centre minus the object origin (N, 3).
            force_controlled: Tips whose stage-2 law feeds back the sensed force (N,) bool.
        """
        self._follow_gains()
        gains, nv, n = self.controller.gains, self.controller.robot.nv, self.size
        n_tips = len(normals)
        J = jacobians[:, :3, :]  # (N, 3, nv)
        A = np.zeros((n_tips, 3, n))  # d(relative motion)/d(coordinates), per tip
        A[:, :, :nv] = J
        if self.object_dofs:
            offset = np.asarray(offsets, dtype=float)
            A[:, 0, nv] = A[:, 1, nv + 1] = -1.0
            A[:, 0, nv + 2] = offset[:, 1]
            A[:, 1, nv + 2] = -offset[:, 0]
        on = np.asarray(normal_forces, dtype=float) > 0.0
        u = np.einsum("kij,ki->kj", A, np.asarray(normals, dtype=float))  # A_k^T n_k
        # the pad on both bodies, stage 2's feedback of the sensed force on the robot only
        left = u * on[:, None]
        feedback = gains.force * (on & force_controlled)
        left[:, :nv] += (feedback[:, None] * self._push_masks) * u[:, :nv]
        normal_part = left.T @ u
        K = normal_part * -self.pad_stiffness
        D = normal_part * -self.pad_damping
        terms = [
            self._friction_terms(mu * f_n, r, n_k)
            for mu, f_n, r, n_k in zip(friction, normal_forces, relative_velocities, normals)
        ]
        if any(a > 0.0 for a, _, _ in terms):
            # D -= sum_k A_k^T (a_k P_k + b_k t_k t_k^T) A_k, P_k A_k = A_k - n_k u_k^T
            across = np.array([a for a, _, _ in terms])
            along = np.array([b for _, b, _ in terms])
            t = np.einsum("kij,ki->kj", A, np.array([d for _, _, d in terms]))
            rows = A.reshape(3 * n_tips, n)
            weighted = np.concatenate(
                [rows * np.repeat(across, 3)[:, None], u * -across[:, None], t * along[:, None]]
            )
            D -= weighted.T @ np.concatenate([rows, u, t])
        J_rows = J.reshape(3 * n_tips, nv)
        arm_mass = mass * self._arm_pairs
        K[:nv, :nv] -= gains.position * ((J_rows * self._finger_rows).T @ J_rows) + (
            gains.arm_stiffness * arm_mass
        )
        D[:nv, :nv] -= self._finger_damping + gains.arm_damping * arm_mass
        return K, D

    def _friction_terms(
        self, scale: float, velocity: Sequence[float], normal: Sequence[float]
    ) -> tuple[float, float, tuple[float, float, float]]:
        """``a, b, t`` with ``-d f_t / d v_rel = a P + b t t^T`` at fixed ``f_n``.

        For ``f_t = -scale tanh(s / v_eps) v_t / s``: ``P = I - n n^T``, ``v_t = P v_rel``,
        ``s = |v_t|``, ``t`` the unit slip direction; ``a = b = 0`` without friction.
        """
        if scale <= 0.0:
            return 0.0, 0.0, (0.0, 0.0, 0.0)
        (vx, vy, vz), (nx, ny, nz), v_eps = velocity, normal, self.friction_velocity
        rate = vx * nx + vy * ny + vz * nz
        tx, ty, tz = vx - rate * nx, vy - rate * ny, vz - rate * nz
        s = math.sqrt(tx * tx + ty * ty + tz * tz)
        if s < 1e-9 * v_eps:
            return scale / v_eps, 0.0, (0.0, 0.0, 0.0)
        across = scale * math.tanh(s / v_eps) / s
        slope = scale / (v_eps * math.cosh(s / v_eps) ** 2)
        return across, slope - across, (tx / s, ty / s, tz / s)
