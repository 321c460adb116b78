"""Linearly implicit physics steps for the PyBullet plant: the stiff forces, stabilised.

PyBullet integrates a torque-controlled multibody with semi-implicit Euler,
``M (v+ - v) = h (tau - c(q, v))``, ``q+ = q + h v+``, and the torques it is given are held
over the step. The forces this plant applies itself are stiff: the pads (``k = 5e4`` N/m on
fingertips of a few grams), their regularised friction (``mu f_n / v_eps`` N s/m), stage 2's
force feedback (``k_F`` times the pad) and its finger damping (``k_d``; the mass matrix's
smallest eigenvalue is 4e-5 kg m^2). Taken explicitly they need steps of 0.25 ms or less.

A linearly implicit (backward) Euler step evaluates those forces at the end of the step,
``F(q + h v+, v+) ~ F + K h v+ + D (v+ - v)`` with ``K = dF/dq``, ``D = dF/dv``:

``(M - h D - h^2 K) dv = h (tau - c + h K v)``, ``dv = v+ - v``,

which is stable for any step on a passive spring-damper. Giving PyBullet the torques
``tau + h K (v + dv) + D dv`` makes its explicit step this implicit one (the same URDF gives
PyBullet and Pinocchio the same ``M`` and ``c``; ``c`` includes the URDF's joint damping,
which PyBullet applies itself): :func:`implicit_torques`.

:class:`StiffForceJacobians` builds ``K`` and ``D`` of the plant's forces over the robot's
and the object chain's velocities: pads along the contact normal (``-k n n^T``,
``-d n n^T`` on the relative motion of fingertip and object), the friction (its viscous
part, and its magnitude following the normal force) and the URDF's joint damping; and, from
the torque law's own derivatives
(:meth:`~wbqp.control.stage2.Stage2Controller.derivatives`), stage 2's ``k_P`` fingertip
stiffness, finger damping, the arm's computed-torque gains and its ``k_F`` feedback of the
sensed force, chained through the pads (``dtau/df_m df_m/dq``). Omitted, as they are not
stiff: the turning of the contact normal with the motion (terms ``f_n dn/dq``), gravity's
dependence on the configuration, and the force integral's step (``k_I h``, a sixth of
``k_F``).
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from typing import Any, NamedTuple, Protocol

import numpy as np

from .._lapack import solve
from .._numba_cache import compiled_by_default
from .._validate import FloatArray, as_vector
from ..errors import InvalidInput

__all__ = ["ElasticFriction", "PadParameters", "StiffForceJacobians", "implicit_torques"]


class ElasticFriction(NamedTuple):
    """The stick-slip state of the pads' elastic friction at one instant (per tip).

    The friction of a sticking pad is ``-k_t delta - d_t v_t`` (``delta`` the tangential
    stretch from its anchor, ``v_t`` the tangential relative velocity); that of a slipping
    pad ``mu f_n g`` along the unit direction ``g`` of that trial force
    (:meth:`wbqp.plants.bullet.BulletPlant`, ``friction_model="elastic"``).

    Attributes:
        stiffness: ``k_t`` (N/m).
        damping: ``d_t`` (N s/m).
        stick: Which pads stick (N,) bool.
        slip: Which pads slip (N,) bool.
        slip_scale: ``mu f_n / |trial|`` of each slipping pad (N,), 0 elsewhere.
        slip_direction: ``g`` of each slipping pad (N, 3), 0 elsewhere.
    """

    stiffness: float
    damping: float
    stick: np.ndarray
    slip: np.ndarray
    slip_scale: FloatArray
    slip_direction: FloatArray


class PadParameters(Protocol):
    """What the Jacobians read of the pad model (:class:`~wbqp.plants.bullet.PadModel`)."""

    @property
    def stiffness(self) -> float:
        """``k`` (N/m)."""

    @property
    def damping(self) -> float:
        """``d`` (N s/m)."""

    @property
    def friction(self) -> Sequence[float]:
        """Coulomb coefficients, one per fingertip."""

    @property
    def friction_velocity(self) -> float:
        """``v_eps`` of the friction's ``tanh`` (m/s)."""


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
    dv = solve(system, h * (forces - bias + hK @ velocity))
    return forces + hK @ (velocity + dv) + damping @ dv


class StiffForceJacobians:
    """``K = dF/dq`` and ``D = dF/dv`` of the plant's stiff forces (see the module).

    Coordinates: the robot's ``nv`` velocities, then the object's: the planar chain's
    (x, y, yaw), or a free body's ``[v; omega]`` (world frame), or none when it is fixed.
    ``F`` is the motor torques, the pads' generalized forces and the joint damping
    ``-d qdot`` the simulator applies (the pad model of :mod:`wbqp.plants.bullet`;
    docs/math.md, "The PyBullet plant").

    Args:
        nv: The robot's velocity dimension.
        object_dofs: 3 for the planar object chain, 6 for a free body, 0 for a fixed object.
        joint_damping: The robot's joint damping (nv,) (N m s/rad) that the simulator
            applies itself (the URDF's ``<dynamics damping>``); default none.
        compiled: Whether ``K`` and ``D`` come from the numba kernel
            (:func:`~wbqp.plants.implicit_kernel.stiff_jacobians`, the same formulas to
            round-off) or from numpy (the reference); None: numba unless
            ``WBQP_COMPILED=0``.
    """

    def __init__(
        self,
        nv: int,
        object_dofs: int,
        joint_damping: FloatArray | None = None,
        compiled: bool | None = None,
    ):
        self.compiled = compiled_by_default() if compiled is None else bool(compiled)
        if self.compiled and importlib.util.find_spec("numba") is None:
            raise InvalidInput("StiffForceJacobians(compiled=True) needs numba (pip install numba)")
        self._kernel: Any = None
        if self.compiled:
            from . import implicit_kernel

            self._kernel = implicit_kernel
        self.nv = int(nv)
        if int(object_dofs) not in (0, 3, 6):
            raise InvalidInput(f"object_dofs must be 0, 3 or 6, got {object_dofs!r}")
        self.object_dofs = int(object_dofs)
        self.size = self.nv + self.object_dofs
        self.joint_damping = (
            np.zeros(self.nv)
            if joint_damping is None
            else as_vector("joint_damping", joint_damping, self.nv).copy()
        )

    def __call__(
        self,
        jacobians: FloatArray,
        pads: PadParameters,
        normals: Sequence[Sequence[float]],
        normal_forces: Sequence[float],
        relative_velocities: Sequence[Sequence[float]],
        offsets: Sequence[Sequence[float]],
        gaps: Sequence[float],
        dtau_dq: FloatArray | None = None,
        dtau_dv: FloatArray | None = None,
        dtau_dforce: FloatArray | None = None,
        elastic: ElasticFriction | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """``(K, D)``, each (n, n), at one state.

        Args:
            jacobians: Fingertip twist Jacobians (N, 6, nv) (linear rows used).
            pads: The pad model: stiffness, damping, friction coefficients (N,), ``v_eps``.
            normals: Outward unit contact normals (N, 3).
            normal_forces: Pad normal forces ``f_n`` (N,); a pad with ``f_n <= 0`` is off.
            relative_velocities: Fingertip velocity minus the object's material velocity at
                the pad centre (N, 3).
            offsets: Pad centre minus the object origin (N, 3).
            gaps: Pad centre to the surface (N,): the friction acts at the surface point.
            dtau_dq: The torque law's ``dtau/dq`` at fixed sensed forces (nv, nv), or None.
            dtau_dv: Its ``dtau/dv`` (nv, nv), or None.
            dtau_dforce: Its ``dtau/df_m`` on the sensed normal forces (nv, N), or None;
                chained through the pads (the sensed force is the pad's).
            elastic: The stick-slip state of an elastic friction (its Jacobians replace the
                viscous friction's), or None.
        """
        if self.compiled:
            return self._compiled(
                jacobians, pads, normals, normal_forces, relative_velocities, offsets, gaps,
                dtau_dq, dtau_dv, dtau_dforce, elastic,
            )  # fmt: skip
        nv, n = self.nv, self.size
        n_tips = len(normals)
        J = jacobians[:, :3, :]  # (N, 3, nv)
        A = np.zeros((n_tips, 3, n))  # d(relative motion)/d(coordinates), per tip
        A[:, :, :nv] = J
        if self.object_dofs:
            self._object_columns(A, np.asarray(offsets, dtype=float))
        on = np.asarray(normal_forces, dtype=float) > 0.0
        u = np.einsum("kij,ki->kj", A, np.asarray(normals, dtype=float))  # A_k^T n_k
        # the pad on both bodies, the torque law's feedback of the sensed force on the robot
        left = u * on[:, None]
        if dtau_dforce is not None:
            left[:, :nv] += dtau_dforce.T * on[:, None]
        normal_part = left.T @ u
        K = normal_part * -pads.stiffness
        D = normal_part * -pads.damping
        if elastic is not None:
            terms: list[tuple[float, float, float, tuple[float, float, float]]] = []
            if elastic.stick.any() or elastic.slip.any():
                self._elastic_terms(K, D, A, u, elastic, pads, jacobians, offsets, normals, gaps)
        else:
            terms = [
                self._friction_terms(mu, f_n, r, n_k, pads.friction_velocity)
                for mu, f_n, r, n_k in zip(
                    pads.friction, normal_forces, relative_velocities, normals
                )
            ]
        if any(a > 0.0 for a, _, _, _ in terms):
            # the viscous part: D -= sum_k A_k^T (a_k P_k + b_k t_k t_k^T) A_k, with
            # P_k A_k = A_k - n_k u_k^T; the magnitude mu f_n tanh(s / v_eps) follows f_n:
            # K, D += (k, d) sum_k c_k (A_k^T t_k) u_k^T
            across = np.array([a for a, _, _, _ in terms])
            along = np.array([b for _, b, _, _ in terms])
            magnitude = np.array([c for _, _, c, _ in terms])
            direction = np.array([d for _, _, _, d in terms])
            t = np.einsum("kij,ki->kj", A, direction)
            # the friction is measured at the pad centre (A) and acts at the surface point,
            # gap along -n from it, on both bodies (applied)
            applied = self._at_surface(A, jacobians, offsets, normals, gaps)
            t_applied = np.einsum("kij,ki->kj", applied, direction)
            u_applied = np.einsum("kij,ki->kj", applied, np.asarray(normals, dtype=float))
            weighted = np.concatenate(
                [
                    applied.reshape(3 * n_tips, n) * np.repeat(across, 3)[:, None],
                    u_applied * -across[:, None],
                    t_applied * along[:, None],
                ]
            )
            D -= weighted.T @ np.concatenate([A.reshape(3 * n_tips, n), u, t])
            follows = (t_applied * magnitude[:, None]).T @ u
            K += pads.stiffness * follows
            D += pads.damping * follows
        if dtau_dq is not None:
            K[:nv, :nv] += dtau_dq
        if dtau_dv is not None:
            D[:nv, :nv] += dtau_dv
        D[range(nv), range(nv)] -= self.joint_damping
        return K, D

    def _compiled(
        self,
        jacobians: FloatArray,
        pads: PadParameters,
        normals: Sequence[Sequence[float]],
        normal_forces: Sequence[float],
        relative_velocities: Sequence[Sequence[float]],
        offsets: Sequence[Sequence[float]],
        gaps: Sequence[float],
        dtau_dq: FloatArray | None,
        dtau_dv: FloatArray | None,
        dtau_dforce: FloatArray | None,
        elastic: ElasticFriction | None,
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`__call__` through the kernel (its arguments as float64 arrays)."""
        kernel = self._kernel

        def floats(values: object, shape: tuple[int, ...]) -> FloatArray:
            return np.ascontiguousarray(values, dtype=float).reshape(shape)

        n_tips = len(normals)
        none = np.zeros((0, 0))
        flags = 0
        if dtau_dq is not None:
            flags |= kernel.HAS_DTAU_DQ
        if dtau_dv is not None:
            flags |= kernel.HAS_DTAU_DV
        if dtau_dforce is not None:
            flags |= kernel.HAS_DTAU_DFORCE
        if elastic is not None:
            flags |= kernel.ELASTIC
            state = (
                float(elastic.stiffness),
                float(elastic.damping),
                np.asarray(elastic.stick, dtype=bool),
                np.asarray(elastic.slip, dtype=bool),
                floats(elastic.slip_scale, (n_tips,)),
                floats(elastic.slip_direction, (n_tips, 3)),
            )
        else:
            no = np.zeros(n_tips, dtype=bool)
            state = (0.0, 0.0, no, no, np.zeros(n_tips), np.zeros((n_tips, 3)))
        return kernel.stiff_jacobians(
            floats(jacobians, (n_tips, 6, self.nv)),
            floats(normals, (n_tips, 3)),
            floats(normal_forces, (n_tips,)),
            floats(relative_velocities, (n_tips, 3)),
            floats(offsets, (n_tips, 3)),
            floats(gaps, (n_tips,)),
            float(pads.stiffness),
            float(pads.damping),
            floats(pads.friction, (n_tips,)),
            float(pads.friction_velocity),
            none if dtau_dq is None else floats(dtau_dq, (self.nv, self.nv)),
            none if dtau_dv is None else floats(dtau_dv, (self.nv, self.nv)),
            none if dtau_dforce is None else floats(dtau_dforce, (self.nv, n_tips)),
            *state,
            self.joint_damping,
            self.object_dofs,
            flags,
        )

    def _elastic_terms(
        self,
        K: FloatArray,
        D: FloatArray,
        A: FloatArray,
        u: FloatArray,
        elastic: ElasticFriction,
        pads: PadParameters,
        jacobians: FloatArray,
        offsets: Sequence[Sequence[float]],
        normals: Sequence[Sequence[float]],
        gaps: Sequence[float],
    ) -> None:
        """Add the elastic friction's ``K``, ``D`` (in place).

        Measured at the pad centre (``A``), applied at the surface point (``A_s``), with
        ``P A = A - n u^T``: a sticking pad ``-(k_t, d_t) A_s^T P A``; a slipping one
        ``s (k_t, d_t) (A_s^T g g^T A - A_s^T P A)`` (``s = mu f_n / |trial|``: the force
        turns with the trial force but keeps its size) and ``-mu (k, d) A_s^T g u^T`` (its
        size follows the normal force).
        """
        n_tips, n = A.shape[0], A.shape[2]
        normal = np.asarray(normals, dtype=float)
        applied = self._at_surface(A, jacobians, offsets, normals, gaps)
        u_applied = np.einsum("kij,ki->kj", applied, normal)
        weight = np.where(elastic.stick, 1.0, elastic.slip_scale)
        # sum_k w_k A_s^T P A = sum_k w_k (A_s^T A - u_s u^T)
        left = np.concatenate(
            [applied.reshape(3 * n_tips, n) * np.repeat(weight, 3)[:, None],
             u_applied * -weight[:, None]]
        )  # fmt: skip
        tangent = left.T @ np.concatenate([A.reshape(3 * n_tips, n), u])
        if elastic.slip.any():
            g = elastic.slip_direction
            g_applied = np.einsum("kij,ki->kj", applied, g)
            g_measured = np.einsum("kij,ki->kj", A, g)
            tangent -= (g_applied * elastic.slip_scale[:, None]).T @ g_measured
            mu = np.asarray(pads.friction, dtype=float) * elastic.slip
            follows = (g_applied * mu[:, None]).T @ u
            K -= pads.stiffness * follows
            D -= pads.damping * follows
        K -= elastic.stiffness * tangent
        D -= elastic.damping * tangent

    def _at_surface(
        self,
        A: FloatArray,
        jacobians: FloatArray,
        offsets: Sequence[Sequence[float]],
        normals: Sequence[Sequence[float]],
        gaps: Sequence[float],
    ) -> FloatArray:
        """:math:`A` for the surface points (pad centre + ``a``, ``a = -gap n``), (N, 3, n).

        The fingertip's point: ``J_p - [a]x J_w``; the object's: its planar chain's
        columns at the shifted offset.
        """
        nv = self.nv
        a = -np.asarray(gaps, dtype=float)[:, None] * np.asarray(normals, dtype=float)
        J_w = jacobians[:, 3:, :]
        out = A.copy()
        # [a]x J_w, row by row: (a x w) for each column's angular velocity w
        out[:, 0, :nv] -= a[:, 1, None] * J_w[:, 2] - a[:, 2, None] * J_w[:, 1]
        out[:, 1, :nv] -= a[:, 2, None] * J_w[:, 0] - a[:, 0, None] * J_w[:, 2]
        out[:, 2, :nv] -= a[:, 0, None] * J_w[:, 1] - a[:, 1, None] * J_w[:, 0]
        if self.object_dofs:
            self._object_columns(out, np.asarray(offsets, dtype=float) + a)
        return out

    def _object_columns(self, A: FloatArray, r: FloatArray) -> None:
        """Fill the object's columns of ``A``: minus the material velocity at ``o + r``.

        Planar chain (x, y, yaw): ``-(vx - wz r_y, vy + wz r_x)``. Free body
        (``[v; omega]``, world frame, :class:`~wbqp.plants.bullet_object.FreeObject`):
        ``-(v + omega x r) = -v + [r]x omega``.
        """
        nv = self.nv
        if self.object_dofs == 3:
            A[:, 0, nv] = A[:, 1, nv + 1] = -1.0
            A[:, 0, nv + 2] = r[:, 1]
            A[:, 1, nv + 2] = -r[:, 0]
            return
        A[:, 0, nv] = A[:, 1, nv + 1] = A[:, 2, nv + 2] = -1.0
        A[:, 0, nv + 3] = 0.0
        A[:, 0, nv + 4] = -r[:, 2]
        A[:, 0, nv + 5] = r[:, 1]
        A[:, 1, nv + 3] = r[:, 2]
        A[:, 1, nv + 4] = 0.0
        A[:, 1, nv + 5] = -r[:, 0]
        A[:, 2, nv + 3] = -r[:, 1]
        A[:, 2, nv + 4] = r[:, 0]
        A[:, 2, nv + 5] = 0.0

    @staticmethod
    def _friction_terms(
        mu: float,
        normal_force: float,
        velocity: Sequence[float],
        normal: Sequence[float],
        v_eps: float,
    ) -> tuple[float, float, float, tuple[float, float, float]]:
        """``a, b, c, t`` of the friction ``f_t = -mu f_n tanh(s / v_eps) v_t / s``.

        ``-d f_t / d v_rel = a P + b t t^T`` at fixed ``f_n`` (``P = I - n n^T``,
        ``v_t = P v_rel``, ``s = |v_t|``, ``t`` the unit slip direction) and
        ``d f_t / d f_n = -c t`` with ``c = mu tanh(s / v_eps)``; all zero without friction
        or normal force.
        """
        scale = mu * normal_force
        if scale <= 0.0:
            return 0.0, 0.0, 0.0, (0.0, 0.0, 0.0)
        (vx, vy, vz), (nx, ny, nz) = velocity, normal
        rate = vx * nx + vy * ny + vz * nz
        tx, ty, tz = vx - rate * nx, vy - rate * ny, vz - rate * nz
        s = math.sqrt(tx * tx + ty * ty + tz * tz)
        if s < 1e-9 * v_eps:
            return scale / v_eps, 0.0, 0.0, (0.0, 0.0, 0.0)
        ratio = math.tanh(s / v_eps)
        across = scale * ratio / s
        x = s / v_eps
        slope = scale / (v_eps * math.cosh(x) ** 2) if x < 350.0 else 0.0  # sech^2 underflows
        return across, slope - across, mu * ratio, (tx / s, ty / s, tz / s)
