r"""Compiled kernels of the tick's row assembly (numba, cached on disk); issue 16.

The pure-Python formulas stay the reference (and the path of every case a kernel does not
cover); a kernel is the same formula, written as plain loops over float64 arrays, so results
agree with the reference to round-off (the summation order differs), not bit for bit. Each
path is reproducible on its own (no threads, no reductions of unspecified order).

Switch: :data:`ENABLED` (default: numba is installed and the environment variable
``WBQP_COMPILED`` is not ``0``, as for the hierarchy's kernels); :func:`set_enabled` changes
it for the process (the tests compare both paths). Kernels are compiled on first call and
loaded from ``__pycache__`` by later processes (a few seconds once per install).

Kernels:

* :func:`manipulability_batch`: ``w`` and ``dw/dq`` of every fingertip chain (eq. 24 and
  :meth:`~wbqp.model.robot.Robot.manipulability_gradient`'s O(n) contraction), the kernel of
  ``Robot._manipulability_batch`` for robots without coupled joints and at most three rows;
  :func:`manipulability_batch_coupled` the same over the model's joints for a robot with
  coupled or locked joints (Alex).
* :func:`coupled_columns`: the chain rule ``J S`` of a robot with coupled or locked joints
  (``ActuationMap.actuated_columns``, every frame Jacobian of Alex), the same floats.
* :func:`given_charts`: the charts of the spheres, spheroids and cylinders that the contact
  kernel is given (``Surface.wrap`` and ``_chart_lists``), the same floats.
* :func:`box_screen`: ``HandClearance``'s sphere and box screens of its pairs.
* :func:`contact_rows`: the closure map and its differential (eqs. 4-10) of every active
  contact at once from the surface geometry, the rows of ``J~`` and ``G^T`` they fill, and
  the object-frame sums of the frictionless-equilibrium residuals (eqs. 22-23): the kernel of
  ``Grasp._evaluate`` (``Contact._kinematics`` is its reference).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from .._numba_cache import cache_is_warm as dispatcher_is_warm
from .._numba_cache import compiled_by_default, jit, jit_inner

__all__ = ["AVAILABLE", "COMPILE_NOTE", "ENABLED", "cache_is_warm", "compiled_here", "set_enabled"]
"""The switch and the cache; the kernels themselves are called by the model, the tasks and
the stack (their docstrings state what each computes)."""

_F = TypeVar("_F", bound=Callable[..., Any])

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; kept optional here
    numba = None  # type: ignore[assignment]

AVAILABLE = numba is not None
"""Whether numba is installed."""

ENABLED = AVAILABLE and compiled_by_default()
"""Whether the row assembly uses the kernels (see :func:`set_enabled`)."""


def set_enabled(flag: bool | None) -> bool:
    """Switch the compiled row assembly on (True), off (False) or to its default (None).

    Returns the previous setting. True without numba leaves it off (the pure path).
    """
    global ENABLED
    previous = ENABLED
    if flag is None:
        ENABLED = AVAILABLE and compiled_by_default()
    else:
        ENABLED = bool(flag) and AVAILABLE
    return previous


COMPILE_NOTE = (
    "wbqp: compiling the row assembly's numba kernels, once per install (about 10 s; later "
    "processes load them from the cache; WBQP_COMPILED=0 runs the pure-Python path instead)"
)
"""Printed to stderr before a compile that the on-disk cache will not spare."""


def cache_is_warm() -> bool:
    """Whether the on-disk cache holds the contact kernel compiled from its current source."""
    return dispatcher_is_warm(contact_rows)


def compiled_here() -> bool:
    """Whether this process has compiled or loaded the contact kernel already."""
    return bool(getattr(contact_rows, "signatures", ()))


_jit = jit
_jit_inner = jit_inner


# ====================================================================== manipulability
@_jit_inner
def _gram_inverse(A, m, inv):  # pragma: no cover - compiled
    """``det A`` of the symmetric ``m x m`` (``m <= 3``) Gram ``A``; ``inv`` its inverse.

    ``inv`` is written only where ``det != 0`` (cofactors over the determinant).
    """
    det = 0.0
    if m == 1:
        det = A[0, 0]
        if det != 0.0:
            inv[0, 0] = 1.0 / det
    elif m == 2:
        a, b, c_, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
        det = a * d - b * c_
        if det != 0.0:
            inv[0, 0], inv[0, 1], inv[1, 0], inv[1, 1] = d / det, -b / det, -c_ / det, a / det
    else:
        a, b, c_ = A[0, 0], A[0, 1], A[0, 2]
        d, e, f_ = A[1, 0], A[1, 1], A[1, 2]
        g, h, i = A[2, 0], A[2, 1], A[2, 2]
        det = a * (e * i - f_ * h) + b * (f_ * g - d * i) + c_ * (d * h - e * g)
        if det != 0.0:
            inv[0, 0], inv[0, 1], inv[0, 2] = (
                (e * i - f_ * h) / det,
                (c_ * h - b * i) / det,
                (b * f_ - c_ * e) / det,
            )
            inv[1, 0], inv[1, 1], inv[1, 2] = (
                (f_ * g - d * i) / det,
                (a * i - c_ * g) / det,
                (c_ * d - a * f_) / det,
            )
            inv[2, 0], inv[2, 1], inv[2, 2] = (
                (d * h - e * g) / det,
                (b * g - a * h) / det,
                (a * e - b * d) / det,
            )
    return det


@_jit_inner
def _manipulability_of_gram(A, m, inv, min_w):  # pragma: no cover - compiled
    """``w = sqrt(max(det A, 0))`` and whether its gradient exists (``inv`` then A^-1).

    The gradient exists where ``w >= min_w`` and ``A`` is invertible (``_gram_inverse``).
    """
    det = _gram_inverse(A, m, inv)
    w = math.sqrt(max(det, 0.0))
    return w, w >= min_w and det != 0.0


@_jit_inner
def _chain_terms(cols, lifted, s0, n):  # pragma: no cover - compiled
    """The O(n) contraction of :meth:`~wbqp.model.robot.Robot.manipulability_gradient`.

    ``dw/dq_k = w [Jp_k . sum_{j<k} E_j x w_j + w_k . (sum_{j>=k} Jp_j x E_j
    + sum_{j>k} w_j x F_j)]`` over the chain's columns ``cols[:, s0 : s0 + n]``
    (``[Jp; omega]``, root to tip) and ``lifted`` (6, n) ``= [E; F]``; returns the bracket
    (n,) (without the factor ``w``).
    """
    terms = np.zeros(n)
    p0 = p1 = p2 = 0.0  # prefix sum_{j<k} E_j x omega_j
    for k in range(n):
        col = s0 + k
        terms[k] = cols[0, col] * p0 + cols[1, col] * p1 + cols[2, col] * p2
        e0, e1, e2 = lifted[0, k], lifted[1, k], lifted[2, k]
        o0, o1, o2 = cols[3, col], cols[4, col], cols[5, col]
        p0 += e1 * o2 - e2 * o1
        p1 += e2 * o0 - e0 * o2
        p2 += e0 * o1 - e1 * o0
    q0 = q1 = q2 = 0.0  # suffix sum_{j>k} omega_j x F_j
    t0 = t1 = t2 = 0.0  # suffix sum_{j>=k} Jp_j x E_j
    for k in range(n - 1, -1, -1):
        col = s0 + k
        j0, j1, j2 = cols[0, col], cols[1, col], cols[2, col]
        e0, e1, e2 = lifted[0, k], lifted[1, k], lifted[2, k]
        t0 += j1 * e2 - j2 * e1
        t1 += j2 * e0 - j0 * e2
        t2 += j0 * e1 - j1 * e0
        o0, o1, o2 = cols[3, col], cols[4, col], cols[5, col]
        terms[k] += o0 * (t0 + q0) + o1 * (t1 + q1) + o2 * (t2 + q2)
        g0, g1, g2 = lifted[3, k], lifted[4, k], lifted[5, k]
        q0 += o1 * g2 - o2 * g1
        q1 += o2 * g0 - o0 * g2
        q2 += o0 * g1 - o1 * g0
    return terms


@_jit
def manipulability_batch(frames, starts, chain, rows, nv, min_w):  # pragma: no cover - compiled
    """``(w, gradients, valid)`` of several chains (their frames' Jacobians stacked).

    Args:
        frames: (6F, nv) the frames' ``LOCAL_WORLD_ALIGNED`` Jacobians ``[Jp; omega]``,
            frame after frame (``Jp_j = v_j + omega_j x p``).
        starts: (F + 1,) first entry of each frame's chain in ``chain`` (``starts[F] = N``).
        chain: (N,) the chains' velocity indices, chain after chain, each from root to tip.
        rows: (m,) kept twist rows, ``m <= 3``.
        nv: Columns of the gradients.
        min_w: Smallest ``w`` whose gradient is returned.

    Returns:
        ``w`` (F,), the gradients (F, nv) (zero rows where invalid) and ``valid`` (F,) (1:
        ``w >= min_w`` and ``det A != 0``).
    """
    F = starts.size - 1
    N = chain.size
    cols = np.empty((6, N))  # [Jp; omega] of every chain's columns, side by side
    for f in range(F):
        for c in range(starts[f], starts[f + 1]):
            for r in range(6):
                cols[r, c] = frames[6 * f + r, chain[c]]
    m = rows.size
    ws = np.zeros(F)
    grads = np.zeros((F, nv))
    valid = np.zeros(F, dtype=np.int64)
    A = np.zeros((3, 3))
    inv = np.zeros((3, 3))
    for f in range(F):
        s0, s1 = starts[f], starts[f + 1]
        for r in range(m):
            for s in range(r, m):
                acc = 0.0
                for c in range(s0, s1):
                    acc += cols[rows[r], c] * cols[rows[s], c]
                A[r, s] = acc
                A[s, r] = acc
        w, has_gradient = _manipulability_of_gram(A, m, inv, min_w)
        ws[f] = w
        if not has_gradient:
            continue
        valid[f] = 1
        n = s1 - s0
        # lifted P = A^-1 J: E (linear rows) and F (angular rows) per column
        lifted = np.zeros((6, n))
        for c in range(n):
            for r in range(m):
                acc = 0.0
                for s in range(m):
                    acc += inv[r, s] * cols[rows[s], s0 + c]
                lifted[rows[r], c] = acc
        terms = _chain_terms(cols, lifted, s0, n)
        for k in range(n):
            grads[f, chain[s0 + k]] = w * terms[k]
    return ws, grads, valid


@_jit
def manipulability_batch_coupled(
    twists, origins, starts, model_chain, driver, ratio, rows, nv, min_w
):  # pragma: no cover - compiled
    """:func:`manipulability_batch` of a robot with coupled or locked joints.

    The chains run over the model's joints; each model column ``c`` moves with one
    controller coordinate, ``driver[c]``, at ``ratio[c]`` (1 for the driver itself; a
    locked joint has ``driver[c] = -1``): the chain rule ``J_a = J S`` with at most one
    entry per row of ``S``, as ``Robot._manipulability_batch`` maps them with the dense
    ``S``. ``w`` comes from ``J_a``, the contraction runs over the model columns
    (``P = A^-1 J_a S^T``) and the gradient is mapped back (``dw/dq_a = dw/dq_m S``).

    Args:
        twists: (6, model nv) Pinocchio's world joint twists ``data.J``.
        origins: (F, 3) the frames' origins (world).
        starts: (F + 1,) first entry of each frame's chain in ``model_chain``.
        model_chain: (N_m,) the chains' model velocity indices, each from root to tip.
        driver: (N_m,) the controller velocity index of each model column (-1: none).
        ratio: (N_m,) the coupling ratio of each model column.
        rows: (m,) kept twist rows, ``m <= 3``.
        nv: Columns of the gradients (the controller's velocities).
        min_w: Smallest ``w`` whose gradient is returned.

    Returns:
        As :func:`manipulability_batch`.
    """
    F = starts.size - 1
    N = model_chain.size
    cols = np.empty((6, N))  # [v + omega x p; omega] of every model column
    for f in range(F):
        x, y, z = origins[f, 0], origins[f, 1], origins[f, 2]
        for c in range(starts[f], starts[f + 1]):
            j = model_chain[c]
            o0, o1, o2 = twists[3, j], twists[4, j], twists[5, j]
            cols[0, c] = twists[0, j] + (o1 * z - o2 * y)
            cols[1, c] = twists[1, j] + (o2 * x - o0 * z)
            cols[2, c] = twists[2, j] + (o0 * y - o1 * x)
            cols[3, c], cols[4, c], cols[5, c] = o0, o1, o2
    m = rows.size
    ws = np.zeros(F)
    grads = np.zeros((F, nv))
    valid = np.zeros(F, dtype=np.int64)
    A = np.zeros((3, 3))
    inv = np.zeros((3, 3))
    J_a = np.zeros((3, nv))  # the chain's J S, on its drivers' columns
    for f in range(F):
        s0, s1 = starts[f], starts[f + 1]
        for c in range(s0, s1):
            if driver[c] >= 0:
                for r in range(m):
                    J_a[r, driver[c]] = 0.0
        for c in range(s0, s1):
            if driver[c] >= 0:
                for r in range(m):
                    J_a[r, driver[c]] += cols[rows[r], c] * ratio[c]
        for r in range(m):
            for s in range(r, m):
                acc = 0.0
                for c in range(s0, s1):  # each driver once: at its first model column
                    a = driver[c]
                    if a >= 0 and _first_of_driver(driver, s0, c):
                        acc += J_a[r, a] * J_a[s, a]
                A[r, s] = acc
                A[s, r] = acc
        w, has_gradient = _manipulability_of_gram(A, m, inv, min_w)
        ws[f] = w
        if not has_gradient:
            continue
        valid[f] = 1
        n = s1 - s0
        lifted = np.zeros((6, n))  # P = A^-1 J_a S^T on the model columns
        for c in range(n):
            a = driver[s0 + c]
            if a < 0:
                continue
            for r in range(m):
                acc = 0.0
                for s in range(m):
                    acc += inv[r, s] * J_a[s, a]
                lifted[rows[r], c] = acc * ratio[s0 + c]
        terms = _chain_terms(cols, lifted, s0, n)
        for k in range(n):
            a = driver[s0 + k]
            if a >= 0:
                grads[f, a] += w * terms[k] * ratio[s0 + k]
    return ws, grads, valid


@_jit_inner
def _first_of_driver(driver, s0, c):  # pragma: no cover - compiled
    """Whether no model column of the chain before ``c`` has ``c``'s driver."""
    for k in range(s0, c):
        if driver[k] == driver[c]:
            return False
    return True


# ====================================================================== contact kinematics
CHART_GIVEN = 0
"""Surface kind of :func:`contact_rows`: the chart and its derivatives are given (18 floats)."""
ROUNDED_RECTANGLE = 1
"""Surface kind of :func:`contact_rows`: a :class:`~wbqp.model.surfaces.RoundedRectangle`."""
ROW_WIDTH = 75
"""Floats per contact in the output of :func:`contact_rows` (see there)."""
ROW_FIELDS = {
    "rotation_object": slice(0, 9),  # R_o, row-major
    "position_object": slice(9, 12),  # o_o
    "contact_point": slice(12, 15),  # o_c
    "contact_normal": slice(15, 18),  # R_o n
    "point_object_frame": slice(18, 21),  # c
    "normal_object_frame": slice(21, 24),  # n
    "c_u": slice(24, 27),
    "c_v": slice(27, 30),
    "dn_u": slice(30, 33),
    "dn_v": slice(33, 36),
    "lever": slice(36, 39),  # o_F - o_o
    "eta_jacobian": slice(39, 69),  # J_eta, row-major (6, 5)
    "omega": slice(69, 75),  # the surface's Omega, row-major (3, 2), object frame
}
"""Where each quantity sits in a row of :func:`contact_rows` (its ``Returns``)."""


@_jit
def contact_rows(
    RF, oF, JF, base, has_base, eta_all, dl_all, active, rest, kind, chart, rr, segments, free,
    free_start, columns, n,
):  # pragma: no cover - compiled  # fmt: skip
    """The closure map and its differential (eqs. 4-10) of ``K`` contacts.

    ``Contact._kinematics`` and ``Surface._geometry`` written as loops, contact by contact.

    Args:
        RF: (K, 3, 3) fingertip (pad) rotations ``R_F``.
        oF: (K, 3) fingertip (pad) positions ``o_F``.
        base: (K, 3, 3) Euler bases ``R_base`` (``R_F R_base`` replaces ``R_F``) ...
        has_base: (K,) ... used where this is not 0.
        JF: (6K, nv) the fingertip (pad) Jacobians ``J_F``, stacked.
        eta_all: (N, 5) contact variables of every contact of the grasp.
        dl_all: (N,) pad compressions of every contact.
        active: (K,) the active contacts (rows of ``eta_all`` and ``dl_all``).
        rest: (K,) pad rest lengths.
        kind: (K,) :data:`CHART_GIVEN` or :data:`ROUNDED_RECTANGLE`.
        chart: (K, 18) ``c, c_u, c_v, c_uu, c_uv, c_vv`` at the wrapped ``xi`` (kind 0).
        rr: (K, 5) ``perimeter, v_lower, v_upper, first segment, end segment`` (kind 1).
        segments: (T, 6) ``start_u, origin x, origin y, direction x or start angle,
            direction y or radius, is_arc`` of every rounded rectangle's boundary pieces.
        free: the free variables of every contact, contact after contact (int64).
        free_start: (K + 1,) where each contact's entries of ``free`` start.
        columns: (K,) first ``q~`` column of each contact's free variables.
        n: Columns of ``q~``.

    Returns:
        ``(out, J, G_T, status)``: ``out`` (K, :data:`ROW_WIDTH`) with
        ``R_o`` (9, row-major), ``o_o``, ``o_c``, ``R_o n``, ``c``, ``n``, ``c_u``, ``c_v``,
        ``dn/du``, ``dn/dv``, ``o_F - o_o`` (3 each), ``J_eta`` (30, row-major) and the surface's
        ``Omega`` (6, row-major: (3, 2), object frame); ``J~ = [J_F  J_eta]`` (6K, n) (eq.
        11, the free ``J_eta`` columns); ``G^T`` (6K, 6); ``status`` 0, or ``k + 1`` when
        contact ``k``'s ``v`` is outside its domain, ``-(k + 1)`` when its chart is singular,
        ``K + 1`` when an ``eta`` or a compression of an active contact is not finite
        (nothing else is then meaningful: the caller takes the reference path, which raises).
    """
    K = active.size
    nv = JF.shape[1]
    out = np.zeros((K, ROW_WIDTH))
    J = np.zeros((6 * K, n))
    G_T = np.zeros((6 * K, 6))
    eta = np.empty((K, 5))
    dl = np.empty(K)
    for k in range(K):
        for j in range(5):
            eta[k, j] = eta_all[active[k], j]
            if not math.isfinite(eta[k, j]):
                return out, J, G_T, K + 1
        dl[k] = dl_all[active[k]]
        if not math.isfinite(dl[k]):
            return out, J, G_T, K + 1
    c = np.zeros(18)
    Rf = np.zeros((3, 3))
    for k in range(K):
        # ---- the chart at the wrapped xi
        if kind[k] == 1:
            u, v = eta[k, 0], eta[k, 1]
            period = rr[k, 0]
            u = np.fmod(u, period)  # math.fmod (exact), which numba lacks
            if u < 0.0:
                u += period
            if not (rr[k, 1] - 1e-12 <= v <= rr[k, 2] + 1e-12):
                return out, J, G_T, k + 1
            first, end = int(rr[k, 3]), int(rr[k, 4])
            index = first
            for s in range(first, end):  # bisect_right - 1, at least the first piece
                if segments[s, 0] <= u:
                    index = s
            seg = segments[index]
            sl = u - seg[0]
            for j in range(18):
                c[j] = 0.0
            if seg[5] == 0.0:
                c[0], c[1] = seg[1] + sl * seg[3], seg[2] + sl * seg[4]
                c[3], c[4] = seg[3], seg[4]
            else:
                r = seg[4]
                angle = seg[3] + sl / r
                cs, sn = math.cos(angle), math.sin(angle)
                c[0], c[1] = seg[1] + r * cs, seg[2] + r * sn
                c[3], c[4] = -sn, cs
                c[9], c[10] = -cs / r, -sn / r
            c[2] = v
            c[8] = 1.0
        else:
            for j in range(18):
                c[j] = chart[k, j]
        # ---- the first-order geometry (Surface._geometry)
        cu0, cu1, cu2 = c[3], c[4], c[5]
        cv0, cv1, cv2 = c[6], c[7], c[8]
        len_u = math.sqrt(cu0 * cu0 + cu1 * cu1 + cu2 * cu2)
        len_v = math.sqrt(cv0 * cv0 + cv1 * cv1 + cv2 * cv2)
        if len_u < 1e-12 or len_v < 1e-12:
            return out, J, G_T, -(k + 1)
        x0, x1, x2 = cu0 / len_u, cu1 / len_u, cu2 / len_u
        y0, y1, y2 = cv0 / len_v, cv1 / len_v, cv2 / len_v
        m0, m1, m2 = cu1 * cv2 - cu2 * cv1, cu2 * cv0 - cu0 * cv2, cu0 * cv1 - cu1 * cv0
        len_m = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        n0, n1, n2 = m0 / len_m, m1 / len_m, m2 / len_m
        uu0, uu1, uu2 = c[9], c[10], c[11]
        uv0, uv1, uv2 = c[12], c[13], c[14]
        vv0, vv1, vv2 = c[15], c[16], c[17]
        # dm_u = c_uu x c_v + c_u x c_uv, dm_v = c_uv x c_v + c_u x c_vv
        a0 = (uu1 * cv2 - uu2 * cv1) + (cu1 * uv2 - cu2 * uv1)
        a1 = (uu2 * cv0 - uu0 * cv2) + (cu2 * uv0 - cu0 * uv2)
        a2 = (uu0 * cv1 - uu1 * cv0) + (cu0 * uv1 - cu1 * uv0)
        b0 = (uv1 * cv2 - uv2 * cv1) + (cu1 * vv2 - cu2 * vv1)
        b1 = (uv2 * cv0 - uv0 * cv2) + (cu2 * vv0 - cu0 * vv2)
        b2 = (uv0 * cv1 - uv1 * cv0) + (cu0 * vv1 - cu1 * vv0)
        # derivatives of the unit vectors: (w' - e (e . w')) / |w|
        s = x0 * uu0 + x1 * uu1 + x2 * uu2
        dxu0, dxu1, dxu2 = (uu0 - x0 * s) / len_u, (uu1 - x1 * s) / len_u, (uu2 - x2 * s) / len_u
        s = x0 * uv0 + x1 * uv1 + x2 * uv2
        dxv0, dxv1, dxv2 = (uv0 - x0 * s) / len_u, (uv1 - x1 * s) / len_u, (uv2 - x2 * s) / len_u
        s = y0 * uv0 + y1 * uv1 + y2 * uv2
        dyu0, dyu1, dyu2 = (uv0 - y0 * s) / len_v, (uv1 - y1 * s) / len_v, (uv2 - y2 * s) / len_v
        s = y0 * vv0 + y1 * vv1 + y2 * vv2
        dyv0, dyv1, dyv2 = (vv0 - y0 * s) / len_v, (vv1 - y1 * s) / len_v, (vv2 - y2 * s) / len_v
        s = n0 * a0 + n1 * a1 + n2 * a2
        dnu0, dnu1, dnu2 = (a0 - n0 * s) / len_m, (a1 - n1 * s) / len_m, (a2 - n2 * s) / len_m
        s = n0 * b0 + n1 * b1 + n2 * b2
        dnv0, dnv1, dnv2 = (b0 - n0 * s) / len_m, (b1 - n1 * s) / len_m, (b2 - n2 * s) / len_m
        # Omega (3, 2): columns (dR_2 . R_1, dR_0 . R_2, dR_1 . R_0), R_i = (x_i, y_i, n_i)
        om00 = dxu2 * x1 + dyu2 * y1 + dnu2 * n1
        om10 = dxu0 * x2 + dyu0 * y2 + dnu0 * n2
        om20 = dxu1 * x0 + dyu1 * y0 + dnu1 * n0
        om01 = dxv2 * x1 + dyv2 * y1 + dnv2 * n1
        om11 = dxv0 * x2 + dyv0 * y2 + dnv0 * n2
        om21 = dxv1 * x0 + dyv1 * y0 + dnv1 * n0
        # ---- the closure map and its differential (Contact._kinematics)
        if has_base[k] != 0:
            for i in range(3):
                for j in range(3):
                    Rf[i, j] = (
                        RF[k, i, 0] * base[k, 0, j]
                        + RF[k, i, 1] * base[k, 1, j]
                        + RF[k, i, 2] * base[k, 2, j]
                    )
        else:
            for i in range(3):
                for j in range(3):
                    Rf[i, j] = RF[k, i, j]
        t1, t2, t3 = eta[k, 2], eta[k, 3], eta[k, 4]
        c1, s1, c2, s2 = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2)
        c3, s3 = math.cos(t3), math.sin(t3)
        e00, e01, e02 = c2 * c3, -c2 * s3, s2
        e10, e11, e12 = s1 * s2 * c3 + c1 * s3, c1 * c3 - s1 * s2 * s3, -s1 * c2
        e20, e21, e22 = s1 * s3 - c1 * s2 * c3, c1 * s2 * s3 + s1 * c3, c1 * c2
        h12, h22 = -s1 * c2, c1 * c2
        row = out[k]
        for i in range(3):
            f0, f1, f2 = Rf[i, 0], Rf[i, 1], Rf[i, 2]
            g0 = f0 * e00 + f1 * e10 + f2 * e20
            g1 = f0 * e01 + f1 * e11 + f2 * e21
            g2 = f0 * e02 + f1 * e12 + f2 * e22
            row[3 * i] = g0 * x0 + g1 * y0 + g2 * n0
            row[3 * i + 1] = g0 * x1 + g1 * y1 + g2 * n1
            row[3 * i + 2] = g0 * x2 + g1 * y2 + g2 * n2
        arm = rest[k] - dl[k]
        p0, p1, p2 = c[0], c[1], c[2]
        l0, l1, l2 = p0 + arm * n0, p1 + arm * n1, p2 + arm * n2
        au0, au1, au2 = cu0 + arm * dnu0, cu1 + arm * dnu1, cu2 + arm * dnu2
        av0, av1, av2 = cv0 + arm * dnv0, cv1 + arm * dnv1, cv2 + arm * dnv2
        for i in range(3):
            q0, q1, q2 = row[3 * i], row[3 * i + 1], row[3 * i + 2]
            oo = oF[k, i] - (q0 * l0 + q1 * l1 + q2 * l2)
            row[9 + i] = oo
            row[12 + i] = oo + (q0 * p0 + q1 * p1 + q2 * p2)
            row[15 + i] = q0 * n0 + q1 * n1 + q2 * n2
            row[36 + i] = oF[k, i] - oo
            # J_eta rows i (linear) and 3 + i (angular)
            lin = 39 + 5 * i
            row[lin] = -(q0 * au0 + q1 * au1 + q2 * au2)
            row[lin + 1] = -(q0 * av0 + q1 * av1 + q2 * av2)
            ang = 39 + 5 * (3 + i)
            row[ang] = -(q0 * om00 + q1 * om10 + q2 * om20)
            row[ang + 1] = -(q0 * om01 + q1 * om11 + q2 * om21)
            f0, f1, f2 = Rf[i, 0], Rf[i, 1], Rf[i, 2]
            row[ang + 2] = f0
            row[ang + 3] = f1 * c1 + f2 * s1
            row[ang + 4] = f0 * s2 + f1 * h12 + f2 * h22
        row[18], row[19], row[20] = p0, p1, p2
        row[21], row[22], row[23] = n0, n1, n2
        row[24], row[25], row[26] = cu0, cu1, cu2
        row[27], row[28], row[29] = cv0, cv1, cv2
        row[30], row[31], row[32] = dnu0, dnu1, dnu2
        row[33], row[34], row[35] = dnv0, dnv1, dnv2
        row[69], row[70], row[71] = om00, om01, om10
        row[72], row[73], row[74] = om11, om20, om21
        # J~ rows of the contact: [J_F  J_eta (free columns)]; G_i^T = [[I, -S(o_F - o_o)], [0, I]]
        start, stop = free_start[k], free_start[k + 1]
        for a in range(6):
            for j in range(nv):
                J[6 * k + a, j] = JF[6 * k + a, j]
            for j in range(start, stop):
                J[6 * k + a, columns[k] + j - start] = row[39 + 5 * a + free[j]]
            G_T[6 * k + a, a] = 1.0
        r0, r1, r2 = row[36], row[37], row[38]
        G_T[6 * k, 4], G_T[6 * k, 5] = r2, -r1
        G_T[6 * k + 1, 3], G_T[6 * k + 1, 5] = -r2, r0
        G_T[6 * k + 2, 3], G_T[6 * k + 2, 4] = r1, -r0
    return out, J, G_T, 0


# ====================================================================== rows read from the contacts
@_jit
def pose_rows(out, R_d, o_d, velocity, gain):  # pragma: no cover - compiled
    """Pose errors ``e~_o`` and the object-pose targets ``G^T (v~_od + K_o e~_o)`` (eq. 12).

    Args:
        out: (K, :data:`ROW_WIDTH`) rows of :func:`contact_rows`.
        R_d: (3, 3) desired object orientation.
        o_d: (3,) desired object position.
        velocity: (6,) desired object twist ``[v; omega]``.
        gain: ``K_o``.

    Returns:
        ``(errors, targets)``, (6K,) each: per contact ``[o_d - o_o; log(R_d R_o^T)]`` (the
        rotation vector, angle in ``[0, pi]``, as ``rotations.log3``) and its target.
    """
    K = out.shape[0]
    errors = np.zeros(6 * K)
    targets = np.zeros(6 * K)
    M = np.zeros((3, 3))
    for k in range(K):
        row = out[k]
        for i in range(3):
            errors[6 * k + i] = o_d[i] - row[9 + i]
            for j in range(3):  # M = R_d R_o^T
                M[i, j] = (
                    R_d[i, 0] * row[3 * j] + R_d[i, 1] * row[3 * j + 1] + R_d[i, 2] * row[3 * j + 2]
                )
        cos_angle = min(max((M[0, 0] + M[1, 1] + M[2, 2] - 1.0) / 2.0, -1.0), 1.0)
        angle = math.acos(cos_angle)
        v0, v1, v2 = M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]
        if angle < 1e-6:
            w0, w1, w2 = 0.5 * v0, 0.5 * v1, 0.5 * v2
        elif math.pi - angle < 1e-6:  # near pi: the axis from the symmetric part
            b = 0
            for i in range(1, 3):
                if (M[i, i] + 1.0) / 2.0 > (M[b, b] + 1.0) / 2.0:
                    b = i
            scale = math.sqrt(max((M[b, b] + 1.0) / 2.0, 1e-300))
            axis0 = (M[0, b] + (1.0 if b == 0 else 0.0)) / 2.0 / scale
            axis1 = (M[1, b] + (1.0 if b == 1 else 0.0)) / 2.0 / scale
            axis2 = (M[2, b] + (1.0 if b == 2 else 0.0)) / 2.0 / scale
            w0, w1, w2 = angle * axis0, angle * axis1, angle * axis2
        else:
            scale = angle / (2.0 * math.sin(angle))
            w0, w1, w2 = scale * v0, scale * v1, scale * v2
        errors[6 * k + 3], errors[6 * k + 4], errors[6 * k + 5] = w0, w1, w2
        # G_i^T a = [a_lin - S(o_F - o_o) a_ang; a_ang], a = v~_od + K_o e
        a0 = velocity[0] + gain * errors[6 * k]
        a1 = velocity[1] + gain * errors[6 * k + 1]
        a2 = velocity[2] + gain * errors[6 * k + 2]
        a3 = velocity[3] + gain * w0
        a4 = velocity[4] + gain * w1
        a5 = velocity[5] + gain * w2
        r0, r1, r2 = row[36], row[37], row[38]
        targets[6 * k] = a0 + (r2 * a4 - r1 * a5)
        targets[6 * k + 1] = a1 + (r0 * a5 - r2 * a3)
        targets[6 * k + 2] = a2 + (r1 * a3 - r0 * a4)
        targets[6 * k + 3], targets[6 * k + 4], targets[6 * k + 5] = a3, a4, a5
    return errors, targets


@_jit
def residual_sums(out, n, columns, free, free_start):  # pragma: no cover - compiled
    """``f``, ``J_f``, ``m`` and ``J_m`` of ``Grasp.residual_vectors`` at ``L = 1`` (eqs. 22-23).

    Args:
        out: (K, :data:`ROW_WIDTH`) rows of :func:`contact_rows`.
        n: Columns of ``q~``.
        columns: (K,) first ``q~`` column of each contact's free variables.
        free: The free variables of every contact, contact after contact.
        free_start: (K + 1,) where each contact's entries of ``free`` start.

    Returns:
        ``(f, J_f, m, J_m)``: (3,), (3, n), (3,), (3, n), object frame.
    """
    K = out.shape[0]
    f = np.zeros(3)
    m = np.zeros(3)
    J_f = np.zeros((3, n))
    J_m = np.zeros((3, n))
    for k in range(K):
        row = out[k]
        c0, c1, c2 = row[18], row[19], row[20]
        n0, n1, n2 = row[21], row[22], row[23]
        f[0] += n0
        f[1] += n1
        f[2] += n2
        m[0] += c1 * n2 - c2 * n1
        m[1] += c2 * n0 - c0 * n2
        m[2] += c0 * n1 - c1 * n0
        for j in range(free_start[k], free_start[k + 1]):
            axis = free[j]
            if axis >= 2:
                continue
            col = columns[k] + j - free_start[k]
            d0, d1, d2 = row[30 + 3 * axis], row[31 + 3 * axis], row[32 + 3 * axis]  # dn/dxi
            e0, e1, e2 = row[24 + 3 * axis], row[25 + 3 * axis], row[26 + 3 * axis]  # dc/dxi
            J_f[0, col], J_f[1, col], J_f[2, col] = d0, d1, d2
            # c x dn - n x dc
            J_m[0, col] = (c1 * d2 - c2 * d1) - (n1 * e2 - n2 * e1)
            J_m[1, col] = (c2 * d0 - c0 * d2) - (n2 * e0 - n0 * e2)
            J_m[2, col] = (c0 * d1 - c1 * d0) - (n0 * e1 - n1 * e0)
    return f, J_f, m, J_m


# ====================================================================== the stacked rows
@_jit
def rows_are_valid(A, lower, upper):  # pragma: no cover - compiled
    """Whether stacked rows pass :class:`~wbqp.hierarchy.Level`'s checks (one pass).

    Every entry of ``A`` finite, no NaN bound, ``lower < +inf``, ``upper > -inf`` and
    ``lower <= upper`` (``TaskStack``'s ``_stack_rows``; its pure path checks the same with
    numpy reductions).
    """
    m, n = A.shape
    for i in range(m):
        lo, up = lower[i], upper[i]
        if not (lo <= up and lo < math.inf and up > -math.inf):  # False on NaN
            return False
        for j in range(n):
            if not math.isfinite(A[i, j]):
                return False
    return True


# ====================================================================== coupled joints
@_jit
def coupled_columns(J, kept, coupled, driver, ratios):  # pragma: no cover - compiled
    """``(J S)^T`` of :meth:`~wbqp.model.coupling.ActuationMap.actuated_columns` (the same floats).

    Row ``a`` of the result is model column ``kept[a]``, then for each coupling ``c`` in
    order ``out[driver[c]] += J[:, coupled[c]] * ratios[c]``: the products and sums the numpy
    path makes, entry by entry. Its transpose is laid out as the numpy path's ``J[:, kept]``
    (Fortran order), so that later products see the same memory order too.
    """
    rows = J.shape[0]
    out = np.empty((kept.shape[0], rows))
    for r in range(rows):
        for a in range(kept.shape[0]):
            out[a, r] = J[r, kept[a]]
        for c in range(coupled.shape[0]):
            out[driver[c], r] += J[r, coupled[c]] * ratios[c]
    return out


# ====================================================================== distance screens
@_jit
def box_screen(
    placements, slot, local_centres, local_axes, half, radius, a_index, b_index, reach
):  # pragma: no cover - compiled
    """The pairs ``p`` whose bounding spheres and boxes come within ``reach`` (ascending).

    ``HandClearance``'s two screens in one pass (its numpy path is the reference): geometry
    ``g`` sits on joint placement ``placements[slot[g]]`` (4 x 4, world), its box centre
    ``local_centres[g]``, axes ``local_axes[g]`` (columns) in that joint's frame, half
    extents ``half[g]`` and bounding radius ``radius[g]``; pair ``p`` is geometries
    ``a_index[p]``, ``b_index[p]``. A pair is kept unless its spheres' gap or its boxes'
    largest gap along one of their six face normals exceeds ``reach``.
    """
    G = slot.shape[0]
    centres = np.empty((G, 3))
    axes = np.empty((G, 3, 3))
    for g in range(G):
        P = placements[slot[g]]
        for i in range(3):
            s = P[i, 3]
            for j in range(3):
                s += P[i, j] * local_centres[g, j]
            centres[g, i] = s
            for k in range(3):
                v = 0.0
                for j in range(3):
                    v += P[i, j] * local_axes[g, j, k]
                axes[g, i, k] = v
    kept = np.empty(a_index.shape[0], dtype=np.int64)
    count = 0
    t = np.empty(3)
    C = np.empty((3, 3))
    for p in range(a_index.shape[0]):
        a = a_index[p]
        b = b_index[p]
        for i in range(3):
            t[i] = centres[b, i] - centres[a, i]
        if math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]) - radius[a] - radius[b] > reach:
            continue
        for i in range(3):
            for k in range(3):
                C[i, k] = abs(
                    axes[a, 0, i] * axes[b, 0, k]
                    + axes[a, 1, i] * axes[b, 1, k]
                    + axes[a, 2, i] * axes[b, 2, k]
                )
        far = False
        for i in range(3):  # the face normals of a, then of b
            along = abs(axes[a, 0, i] * t[0] + axes[a, 1, i] * t[1] + axes[a, 2, i] * t[2])
            width = half[a, i] + C[i, 0] * half[b, 0] + C[i, 1] * half[b, 1] + C[i, 2] * half[b, 2]
            if along - width > reach:
                far = True
            along = abs(axes[b, 0, i] * t[0] + axes[b, 1, i] * t[1] + axes[b, 2, i] * t[2])
            width = half[b, i] + C[0, i] * half[a, 0] + C[1, i] * half[a, 1] + C[2, i] * half[a, 2]
            if along - width > reach:
                far = True
        if not far:
            kept[count] = p
            count += 1
    return kept[:count]


# ====================================================================== given charts
SPHEROID_CHART = 1
"""``given_charts``: a sphere or spheroid, ``(a cos v cos u, a cos v sin u, c sin v)``."""
CYLINDER_CHART = 2
"""``given_charts``: a cylinder, ``(r cos u, r sin u, v)``."""


@_jit
def given_charts(eta, index, row, kind, params, axes, chart):  # pragma: no cover - compiled
    """The charts ``Grasp`` gives the contact kernel for spheroids and cylinders (in place).

    Row ``row[r]`` of ``chart`` (18 floats: ``c, c_u, c_v, c_uu, c_uv, c_vv``) is the chart
    of contact ``index[r]`` at its ``eta[index[r], :2]``, wrapped as ``Surface.wrap`` wraps
    it: ``axes[r]`` is ``(lower, upper, period, periodic)`` of ``u`` then ``v``. The formulas are
    the surfaces' ``_chart_lists``, the same floats. Returns 0, 1 if a coordinate is not
    finite, or 2 if one is outside its interval (the caller's Python path then decides).
    """
    for r in range(index.shape[0]):
        i = index[r]
        values = np.empty(2)
        for k in range(2):
            x = eta[i, k]
            if not math.isfinite(x):
                return 1
            lower = axes[r, 4 * k]
            upper = axes[r, 4 * k + 1]
            if axes[r, 4 * k + 3] != 0.0:
                period = axes[r, 4 * k + 2]
                x = lower + np.fmod(x - lower, period)  # C fmod, as math.fmod
                if x < lower:
                    x += period
            elif not lower - 1e-12 <= x <= upper + 1e-12:
                return 2
            values[k] = x
        cu = math.cos(values[0])
        su = math.sin(values[0])
        out = chart[row[r]]
        if kind[r] == SPHEROID_CHART:
            a = params[r, 0]
            c = params[r, 1]
            cv = math.cos(values[1])
            sv = math.sin(values[1])
            rows = (
                (a * cv * cu, a * cv * su, c * sv),
                (-a * cv * su, a * cv * cu, 0.0),
                (-a * sv * cu, -a * sv * su, c * cv),
                (-a * cv * cu, -a * cv * su, 0.0),
                (a * sv * su, -a * sv * cu, 0.0),
                (-a * cv * cu, -a * cv * su, -c * sv),
            )
        else:
            radius = params[r, 0]
            rows = (
                (radius * cu, radius * su, values[1]),
                (-radius * su, radius * cu, 0.0),
                (0.0, 0.0, 1.0),
                (-radius * cu, -radius * su, 0.0),
                (0.0, 0.0, 0.0),
                (0.0, 0.0, 0.0),
            )
        for q in range(6):
            for j in range(3):
                out[3 * q + j] = rows[q][j]
    return 0
