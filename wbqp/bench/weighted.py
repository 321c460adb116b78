r"""The weighted single QP: priorities faked by weights, as pink/mink users write them.

One QP over ``z = [x; s]`` (``s``: one slack per inequality row of the levels):

.. math::

    \min_z \sum_k w_k \left(|A_{k,E} x - b_{k,E}|^2 + |s_k|^2\right) + \lambda |x|^2
    \quad \text{s.t.}\quad l \le C x \le u,\quad
    \mathrm{lower}_{k,I} \le A_{k,I} x - s_k \le \mathrm{upper}_{k,I},

with ``w_k = top * ratio^-k`` (default ``1e4, 1e2, 1, 1e-2, ...``) and a damping
``lambda = 1e-3 w_p`` (below the last level). ``|s_k|^2`` is the squared violation of the
inequality rows, so the cost is ``sum_k w_k |v_k(x)|^2``: the levels trade against each
other where they conflict (the strict hierarchy never lets them).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import SolverFailure
from ..hierarchy import Level, Solution
from .adapter import as_levels, make_solution

FloatArray = NDArray[np.float64]
BACKENDS = ("proxqp", "daqp")
INFINITY = 1e20
"""Bounds are clipped to +-this (both solvers read it as infinite)."""


def level_weights(count: int, top: float = 1e4, ratio: float = 1e2) -> FloatArray:
    """``top * ratio^-k`` for ``k = 0 .. count-1``."""
    return top * ratio ** -np.arange(count, dtype=np.float64)


def weighted_qp(
    levels: Sequence[Level],
    constraints: Sequence[Level],
    weights: FloatArray,
    damping: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The QP ``min 1/2 z^T H z + g^T z  s.t.  l <= C z <= u`` above (cost halved).

    Returns:
        ``(H, g, C, l, u)`` over ``z = [x; s]``.
    """
    n = levels[0].n
    slack_rows = [lv.inequality_rows for lv in levels]
    ns = sum(len(r) for r in slack_rows)
    N = n + ns
    H = np.zeros((N, N))
    g = np.zeros(N)
    H[:n, :n] += damping * np.eye(n)
    C_rows: list[FloatArray] = [np.hstack([c.A, np.zeros((c.m, ns))]) for c in constraints]
    lower: list[FloatArray] = [c.lower for c in constraints]
    upper: list[FloatArray] = [c.upper for c in constraints]
    offset = n
    for lv, w, rows in zip(levels, weights, slack_rows):
        eq = lv.equality_rows
        if len(eq):
            A_E, b_E = lv.A[eq], lv.lower[eq]
            H[:n, :n] += w * (A_E.T @ A_E)
            g[:n] -= w * (A_E.T @ b_E)
        if len(rows):
            k = len(rows)
            H[offset : offset + k, offset : offset + k] += w * np.eye(k)
            block = np.zeros((k, ns))
            block[:, offset - n : offset - n + k] = -np.eye(k)
            C_rows.append(np.hstack([lv.A[rows], block]))
            lower.append(lv.lower[rows])
            upper.append(lv.upper[rows])
            offset += k
    C = np.vstack(C_rows) if C_rows else np.zeros((0, N))
    lo = np.clip(np.concatenate(lower), -INFINITY, INFINITY) if lower else np.zeros(0)
    up = np.clip(np.concatenate(upper), -INFINITY, INFINITY) if upper else np.zeros(0)
    return H, g, C, lo, up


class WeightedQP:
    """One weighted QP per call, as a hierarchy solver (``solve(levels, constraints)``).

    Args:
        backend: ``"proxqp"`` (ProxSuite dense with its default tolerances, as pink/mink
            users get it through qpsolvers; warm-started while the sizes stay, retried cold
            on failure) or ``"daqp"`` (dense active set, cold, exact).
        top_weight: Weight of the first level.
        weight_ratio: Ratio of consecutive levels' weights.

    Raises:
        ValueError: on an unknown backend.
    """

    def __init__(self, backend: str = "proxqp", top_weight: float = 1e4, weight_ratio: float = 1e2):
        if backend not in BACKENDS:
            raise ValueError(f"unknown weighted-QP backend {backend!r} (known: {BACKENDS})")
        self.backend = backend
        self.name = f"weighted-{backend}"
        self.top_weight = float(top_weight)
        self.weight_ratio = float(weight_ratio)
        self._qp: Any = None
        self._dims: tuple[int, int] = (-1, -1)

    def reset(self) -> None:
        """Forget the warm-start state."""
        self._qp = None
        self._dims = (-1, -1)

    def solve(
        self, levels: Sequence[Level], constraints: Level | Sequence[Level] | None = None
    ) -> Solution:
        """Solve the weighted QP of ``levels`` under the hard ``constraints`` (timed whole).

        Raises:
            SolverFailure: when the QP solver fails (also after a cold retry).
        """
        hard = as_levels(constraints)
        start = time.perf_counter()
        weights = level_weights(len(levels), self.top_weight, self.weight_ratio)
        H, g, C, lo, up = weighted_qp(levels, hard, weights, 1e-3 * float(weights[-1]))
        z = self._proxqp(H, g, C, lo, up) if self.backend == "proxqp" else _daqp(H, g, C, lo, up)
        x = z[: levels[0].n]
        elapsed = time.perf_counter() - start
        return make_solution(x, levels, hard, elapsed, self.name)

    def _proxqp(
        self, H: FloatArray, g: FloatArray, C: FloatArray, lo: FloatArray, up: FloatArray
    ) -> FloatArray:
        from proxsuite import proxqp

        dims = (H.shape[0], C.shape[0])
        for attempt in range(2):
            if self._qp is None or dims != self._dims or attempt:
                qp = proxqp.dense.QP(dims[0], 0, dims[1])  # default tolerances, as users run it
                qp.init(H, g, None, None, C, lo, up)
                self._qp, self._dims = qp, dims
            else:
                qp = self._qp
                qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
                qp.update(H, g, None, None, C, lo, up)
            qp.solve()
            z = np.array(qp.results.x, dtype=np.float64)
            if qp.results.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED and np.all(
                np.isfinite(z)
            ):
                return z
            self._qp = None
        raise SolverFailure("the weighted QP failed with ProxSuite (warm, then cold)")


def _daqp(
    H: FloatArray, g: FloatArray, C: FloatArray, lo: FloatArray, up: FloatArray
) -> FloatArray:
    import daqp

    sense = np.zeros(C.shape[0], dtype=np.int32)
    z, _, flag, _ = daqp.solve(H, g, np.ascontiguousarray(C), up, lo, sense)
    z = np.array(z, dtype=np.float64)
    if flag <= 0 or not np.all(np.isfinite(z)):
        raise SolverFailure(f"the weighted QP failed with DAQP (exitflag {flag})")
    return z
