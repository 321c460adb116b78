"""The compiled ``K`` and ``D`` of :class:`~wbqp.plants.implicit.StiffForceJacobians` (numba).

The same formulas as the class's numpy path (its reference, and the path without numba or
with ``WBQP_COMPILED=0``), written as loops over float64 arrays: the pads along their
normals, the elastic (stick-slip) or viscous friction, the torque law's derivatives and
the joint damping. Results agree with the numpy path to round-off (the summation order
differs), not bit for bit; each path is reproducible on its own.
"""

from __future__ import annotations

import math

import numpy as np

from .._numba_cache import jit, jit_inner

__all__ = ["stiff_jacobians"]

HAS_DTAU_DQ = 1
"""Flag of :func:`stiff_jacobians`: ``dtau_dq`` is given."""
HAS_DTAU_DV = 2
"""Flag: ``dtau_dv`` is given."""
HAS_DTAU_DFORCE = 4
"""Flag: ``dtau_dforce`` is given."""
ELASTIC = 8
"""Flag: the friction is elastic (stick-slip); else viscous."""


@jit_inner
def _object_columns(A, r, nv, object_dofs):  # pragma: no cover - compiled
    """``StiffForceJacobians._object_columns``: minus the material velocity at ``o + r``."""
    for k in range(A.shape[0]):
        if object_dofs == 3:
            A[k, 0, nv] = -1.0
            A[k, 1, nv + 1] = -1.0
            A[k, 0, nv + 2] = r[k, 1]
            A[k, 1, nv + 2] = -r[k, 0]
        elif object_dofs == 6:
            A[k, 0, nv] = -1.0
            A[k, 1, nv + 1] = -1.0
            A[k, 2, nv + 2] = -1.0
            A[k, 0, nv + 3] = 0.0
            A[k, 0, nv + 4] = -r[k, 2]
            A[k, 0, nv + 5] = r[k, 1]
            A[k, 1, nv + 3] = r[k, 2]
            A[k, 1, nv + 4] = 0.0
            A[k, 1, nv + 5] = -r[k, 0]
            A[k, 2, nv + 3] = -r[k, 1]
            A[k, 2, nv + 4] = r[k, 0]
            A[k, 2, nv + 5] = 0.0


@jit_inner
def _at_surface(A, jacobians, offsets, normals, gaps, nv, object_dofs):  # pragma: no cover
    """``StiffForceJacobians._at_surface``: ``A`` of the surface points ``p - gap n``."""
    out = A.copy()
    T = A.shape[0]
    shifted = np.empty((T, 3))
    for k in range(T):
        a0, a1, a2 = -gaps[k] * normals[k, 0], -gaps[k] * normals[k, 1], -gaps[k] * normals[k, 2]
        for j in range(nv):
            w0, w1, w2 = jacobians[k, 3, j], jacobians[k, 4, j], jacobians[k, 5, j]
            out[k, 0, j] -= a1 * w2 - a2 * w1
            out[k, 1, j] -= a2 * w0 - a0 * w2
            out[k, 2, j] -= a0 * w1 - a1 * w0
        shifted[k, 0] = offsets[k, 0] + a0
        shifted[k, 1] = offsets[k, 1] + a1
        shifted[k, 2] = offsets[k, 2] + a2
    _object_columns(out, shifted, nv, object_dofs)
    return out


@jit_inner
def _transposed_products(A, vectors):  # pragma: no cover - compiled
    """``A_k^T v_k`` of every tip (T, n)."""
    T, n = A.shape[0], A.shape[2]
    out = np.zeros((T, n))
    for k in range(T):
        for j in range(n):
            out[k, j] = A[k, 0, j] * vectors[k, 0] + A[k, 1, j] * vectors[k, 1]
            out[k, j] += A[k, 2, j] * vectors[k, 2]
    return out


@jit_inner
def _add_outer(M, scale, left, right, weights):  # pragma: no cover - compiled
    """``M += scale * sum_k (weights_k left_k) right_k^T`` over the tips (in place).

    Tip by tip (a zero weight adds nothing), the rows contiguous.
    """
    T, n = left.shape[0], left.shape[1]
    for k in range(T):
        if weights[k] == 0.0:
            continue
        for i in range(n):
            factor = scale * (left[k, i] * weights[k])
            if factor != 0.0:
                for j in range(n):
                    M[i, j] += factor * right[k, j]


@jit_inner
def _friction_terms(mu, normal_force, velocity, normal, v_eps):  # pragma: no cover
    """``StiffForceJacobians._friction_terms``: ``(a, b, c, t0, t1, t2)``."""
    scale = mu * normal_force
    if scale <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    vx, vy, vz = velocity[0], velocity[1], velocity[2]
    nx, ny, nz = normal[0], normal[1], normal[2]
    rate = vx * nx + vy * ny + vz * nz
    tx, ty, tz = vx - rate * nx, vy - rate * ny, vz - rate * nz
    s = math.sqrt(tx * tx + ty * ty + tz * tz)
    if s < 1e-9 * v_eps:
        return scale / v_eps, 0.0, 0.0, 0.0, 0.0, 0.0
    ratio = math.tanh(s / v_eps)
    across = scale * ratio / s
    x = s / v_eps
    slope = scale / (v_eps * math.cosh(x) ** 2) if x < 350.0 else 0.0  # sech^2 underflows
    return across, slope - across, mu * ratio, tx / s, ty / s, tz / s


@jit
def stiff_jacobians(
    jacobians,
    normals,
    normal_forces,
    velocities,
    offsets,
    gaps,
    stiffness,
    damping,
    friction,
    friction_velocity,
    dtau_dq,
    dtau_dv,
    dtau_dforce,
    elastic_stiffness,
    elastic_damping,
    stick,
    slip,
    slip_scale,
    slip_direction,
    joint_damping,
    object_dofs,
    flags,
):  # pragma: no cover - compiled
    """``(K, D)`` (n, n), ``n = nv + object_dofs``: ``StiffForceJacobians.__call__``.

    The arguments are the call's, as float64 arrays (``stick``, ``slip`` bool), the pad
    parameters unpacked; an absent derivative is an empty array with its flag clear
    (:data:`HAS_DTAU_DQ`, :data:`HAS_DTAU_DV`, :data:`HAS_DTAU_DFORCE`), and the friction
    is elastic with :data:`ELASTIC` set (its state in ``elastic_*``, ``stick``, ``slip``,
    ``slip_scale``, ``slip_direction``), viscous without.
    """
    T, nv = normals.shape[0], jacobians.shape[2]
    n = nv + object_dofs
    A = np.zeros((T, 3, n))
    for k in range(T):
        for r in range(3):
            for j in range(nv):
                A[k, r, j] = jacobians[k, r, j]
    _object_columns(A, offsets, nv, object_dofs)
    on = np.zeros(T)
    for k in range(T):
        if normal_forces[k] > 0.0:
            on[k] = 1.0
    u = _transposed_products(A, normals)
    left = np.empty((T, n))
    for k in range(T):
        for j in range(n):
            left[k, j] = u[k, j] * on[k]
        if flags & HAS_DTAU_DFORCE:
            for j in range(nv):
                left[k, j] += dtau_dforce[j, k] * on[k]
    K = np.zeros((n, n))
    D = np.zeros((n, n))
    _add_outer(K, -stiffness, left, u, on)  # the pads that push (left is 0 on the others)
    _add_outer(D, -damping, left, u, on)
    if flags & ELASTIC:
        if stick.any() or slip.any():
            applied = _at_surface(A, jacobians, offsets, normals, gaps, nv, object_dofs)
            u_applied = _transposed_products(applied, normals)
            weight = np.empty(T)
            for k in range(T):
                weight[k] = 1.0 if stick[k] else slip_scale[k]
            tangent = np.zeros((n, n))  # sum_k w_k (A_s^T A - u_s u^T)
            for r in range(3):
                _add_outer(tangent, 1.0, applied[:, r, :], A[:, r, :], weight)
            _add_outer(tangent, -1.0, u_applied, u, weight)
            if slip.any():
                g_applied = _transposed_products(applied, slip_direction)
                g_measured = _transposed_products(A, slip_direction)
                _add_outer(tangent, -1.0, g_applied, g_measured, slip_scale)
                mu = np.empty(T)
                for k in range(T):
                    mu[k] = friction[k] if slip[k] else 0.0
                _add_outer(K, -stiffness, g_applied, u, mu)
                _add_outer(D, -damping, g_applied, u, mu)
            for i in range(n):
                for j in range(n):
                    K[i, j] -= elastic_stiffness * tangent[i, j]
                    D[i, j] -= elastic_damping * tangent[i, j]
    else:
        across, along, magnitude = np.zeros(T), np.zeros(T), np.zeros(T)
        direction = np.zeros((T, 3))
        sliding = False
        for k in range(T):
            a, b, c, t0, t1, t2 = _friction_terms(
                friction[k], normal_forces[k], velocities[k], normals[k], friction_velocity
            )
            across[k], along[k], magnitude[k] = a, b, c
            direction[k, 0], direction[k, 1], direction[k, 2] = t0, t1, t2
            sliding = sliding or a > 0.0
        if sliding:
            t = _transposed_products(A, direction)
            applied = _at_surface(A, jacobians, offsets, normals, gaps, nv, object_dofs)
            t_applied = _transposed_products(applied, direction)
            u_applied = _transposed_products(applied, normals)
            # D -= sum_k a_k (A_s^T A - u_s u^T) + b_k t_s t^T
            for r in range(3):
                _add_outer(D, -1.0, applied[:, r, :], A[:, r, :], across)
            _add_outer(D, 1.0, u_applied, u, across)
            _add_outer(D, -1.0, t_applied, t, along)
            _add_outer(K, stiffness, t_applied, u, magnitude)
            _add_outer(D, damping, t_applied, u, magnitude)
    if flags & HAS_DTAU_DQ:
        for i in range(nv):
            for j in range(nv):
                K[i, j] += dtau_dq[i, j]
    if flags & HAS_DTAU_DV:
        for i in range(nv):
            for j in range(nv):
                D[i, j] += dtau_dv[i, j]
    for i in range(nv):
        D[i, i] -= joint_damping[i]
    return K, D
