r"""Compiled kernels of the cascade (numba, cached on disk): the dual active-set search.

The pure-Python modules stay the reference (:mod:`.search`); this module compiles the
hottest loop of a tick, the bounded dual active-set search of a level without inequality
rows of its own (Goldfarb and Idnani, Math. Programming 27, 1983; :mod:`.search` describes
the least-distance form it works on). The Python search spends ~20-30 us of numpy and LAPACK
call overhead per step; a level whose binding set moves far (levels in conflict with each
other and with the joint limits) takes up to ~130 steps, i.e. several ticks' worth of time.
Compiled, a step costs about a microsecond at these sizes, so the worst tick stays within a
small multiple of the median (issue 16, item 3).

Same algorithm, step for step: the same working set, the same partial steps, the same
choice of the most violated row (first index on ties, as ``numpy.argmax``), the same
Cholesky factor of ``N^T N`` grown by one row when a row joins and refactored when one
leaves; only the summation order of the dot products differs (loops instead of BLAS), so a
set found can differ from the reference's only where a decision is a tie to round-off.
The search only *proposes* a set: the cascade solves the level in closed form on it (the
same code for both paths) and checks its KKT conditions, so a proposal the pure search also
makes gives the same bits of ``x``.

numba is optional: :data:`AVAILABLE` says whether it is installed; the kernels are
compiled on first use (``cache=True``: later processes load them from ``__pycache__``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from .active_set import ActiveSet
from .fast import InForce
from .search import _DEPENDENT, _least_distance

FloatArray = NDArray[np.float64]

_F = TypeVar("_F", bound=Callable[..., Any])

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; kept optional here
    numba = None  # type: ignore[assignment]

AVAILABLE = numba is not None
"""Whether numba is installed (the compiled path can be switched on)."""


CACHED = True
"""Whether the kernels are cached on disk (False when no cache directory is writable: numba
then compiles them in every process; ``NUMBA_CACHE_DIR`` chooses another directory)."""
_warm = False


def _jit(function: _F) -> _F:
    """``numba.njit(cache=True)``: compiled on first call, cached on disk (identity if no numba).

    The cache sits in ``__pycache__`` beside this file, or numba's user-wide cache directory
    when the package directory is read-only.
    """
    global CACHED
    if numba is None:  # pragma: no cover
        return function
    try:
        return numba.njit(cache=True, nogil=True)(function)  # type: ignore[return-value]
    except RuntimeError:  # pragma: no cover - no writable cache location
        CACHED = False
        return numba.njit(nogil=True)(function)  # type: ignore[return-value]


def warm_up() -> float:
    """Compile (or load from the on-disk cache) every kernel once per process.

    :class:`~wbqp.hierarchy.HierarchySolver` calls it when it is built with the compiled
    path, so that no solve pays for it. Returns the seconds it took (0 when already done).
    """
    global _warm
    if _warm:
        return 0.0
    _warm = True
    start = time.perf_counter()
    U = np.eye(2)
    bounds = np.array([1.0, -np.inf])
    up = np.array([np.inf, np.inf])
    work = np.zeros(2, dtype=np.int64)
    sides = np.zeros(2, dtype=np.int64)
    _search_kernel(U, np.zeros(2), bounds, up, bounds, up, work, sides, 0, 10)
    return time.perf_counter() - start


def find_active_set(
    rows: InForce,
    cx0: FloatArray,
    M: FloatArray | None,
    rhs: FloatArray,
    Z: FloatArray,
    warm: ActiveSet | None,
    max_steps: int,
) -> ActiveSet | None:
    """Compiled :func:`.search.find_active_set` (same arguments, same result semantics)."""
    r = Z.shape[1]
    k = rows.C.shape[0]
    if not k or not r:
        return None
    problem = _least_distance(rows, cx0, M, rhs, Z)
    if problem is None:
        return None
    U, c = problem
    hold_lo = rows.LU[:, 0] - cx0
    hold_up = rows.LU[:, 1] - cx0
    check_lo = rows.lower - cx0
    check_up = rows.upper - cx0
    work = np.zeros(k, dtype=np.int64)
    sides = np.zeros(k, dtype=np.int64)
    count = 0
    if warm is not None and warm.size:
        n_lo = warm.lower.size
        count = warm.size
        work[:n_lo] = warm.lower
        work[n_lo:count] = warm.upper
        sides[n_lo:count] = 1
    found = _search_kernel(
        np.ascontiguousarray(U.T),  # (k, r): one layout, one compilation
        np.ascontiguousarray(c),
        hold_lo,
        hold_up,
        check_lo,
        check_up,
        work,
        sides,
        count,
        max_steps,
    )
    if found < 0:
        return None
    held = work[:found]
    at = sides[:found]
    return ActiveSet(np.sort(held[at == 0]).astype(np.intp), np.sort(held[at == 1]).astype(np.intp))


# ---------------------------------------------------------------------- the kernel
# Written for numba's nopython mode (plain loops over float64 arrays); the helpers are
# compiled first (a compiled function calls only compiled ones).


@_jit
def _remove_entry(
    work: NDArray[np.int64], sides: NDArray[np.int64], mu: FloatArray, count: int, index: int
) -> None:
    """Delete entry ``index`` of the first ``count`` of ``work``, ``sides`` and ``mu``."""
    for i in range(index, count - 1):
        work[i] = work[i + 1]
        sides[i] = sides[i + 1]
        mu[i] = mu[i + 1]


@_jit
def _search_kernel(
    Ut: FloatArray,
    c: FloatArray,
    hold_lo: FloatArray,
    hold_up: FloatArray,
    check_lo: FloatArray,
    check_up: FloatArray,
    work: NDArray[np.int64],
    sides: NDArray[np.int64],
    count: int,
    max_steps: int,
) -> int:
    """The search of :mod:`.search` on ``Ut = U^T`` (k, r) and ``c``; the set size or -1.

    ``work[:count]``, ``sides[:count]``: the warm rows and their sides (0: lower bound, 1:
    upper bound) on entry; on exit, the working set found (the first ``size`` entries).
    """
    k, r = Ut.shape
    free = np.ones(k, dtype=np.bool_)
    for i in range(count):
        free[work[i]] = False
    N = np.zeros((r, k))  # signed columns of the working rows (first `count`)
    gram = np.zeros((k, k))  # lower Cholesky factor of N^T N (first `count` rows)
    mu = np.zeros(k)
    v = c.copy()
    tmp = np.zeros(k)
    half = np.zeros(k)
    dual = np.zeros(k)
    a = np.zeros(r)
    z = np.zeros(r)
    steps = 0

    # ---- restore dual feasibility: hold the warm rows, drop rows until mu >= 0
    restored = False
    while steps < max_steps:
        steps += 1
        if count == 0:
            for j in range(r):
                v[j] = c[j]
            restored = True
            break
        dependent = _columns(Ut, work, sides, count, N, gram)
        if dependent >= 0:  # drop a dependent warm row
            free[work[dependent]] = True
            _remove_entry(work, sides, mu, count, dependent)
            count -= 1
            continue
        # mu = (N^T N)^{-1} (b - N^T c)
        for i in range(count):
            row = work[i]
            b = hold_lo[row] if sides[i] == 0 else -hold_up[row]
            s = 0.0
            for j in range(r):
                s += c[j] * N[j, i]
            tmp[i] = b - s
        if not _solve(gram, count, tmp, half, mu):
            for i in range(count):  # cannot happen after a factorisation: start cold
                free[work[i]] = True
            count = 0
            continue
        worst = 0
        for i in range(1, count):
            if mu[i] < mu[worst]:
                worst = i
        if mu[worst] >= 0.0:
            for j in range(r):
                s = c[j]
                for i in range(count):
                    s += N[j, i] * mu[i]
                v[j] = s
            restored = True
            break
        free[work[worst]] = True
        _remove_entry(work, sides, mu, count, worst)
        count -= 1
    if not restored:
        return -1
    regular = True  # the factor of N^T N is that of the working rows

    # ---- add the most violated row until none is
    while True:
        row = -1
        side = 0
        best = 0.0
        best_below = 0.0
        best_above = 0.0
        for i in range(k):
            below = 0.0
            above = 0.0
            if free[i]:
                uv = 0.0
                for j in range(r):
                    uv += Ut[i, j] * v[j]
                below = check_lo[i] - uv
                above = uv - check_up[i]
            if math.isnan(below) or math.isnan(above):
                return count  # numpy.argmax picks the first NaN, which is not > 0: done
            w = max(below, above)
            if i == 0 or w > best:
                best = w
                row = i
                best_below = below
                best_above = above
        if not best > 0.0:
            return count
        side = 0 if best_below >= best_above else 1
        # add(row, side)
        sign = 1.0 if side == 0 else -1.0
        aa = 0.0
        for j in range(r):
            a[j] = Ut[row, j] * sign
            aa += a[j] * a[j]
        b = hold_lo[row] if side == 0 else -hold_up[row]
        t_new = 0.0
        joined = False
        while steps < max_steps:
            steps += 1
            av = 0.0
            for j in range(r):
                av += a[j] * v[j]
            gap = b - av
            if gap <= 0.0:
                joined = True  # met by partial steps: not added
                break
            if count:
                if not regular:
                    return -1  # dependent working rows (the reference's solve fails)
                for i in range(count):
                    s = 0.0
                    for j in range(r):
                        s += N[j, i] * a[j]
                    tmp[i] = s
                if not _solve(gram, count, tmp, half, dual):
                    return -1
                for j in range(r):
                    s = a[j]
                    for i in range(count):
                        s -= N[j, i] * dual[i]
                    z[j] = s
            else:
                for j in range(r):
                    z[j] = a[j]
            zz = 0.0
            for j in range(r):
                zz += z[j] * z[j]
            full = gap / zz if zz > _DEPENDENT * aa else math.inf
            partial = math.inf
            blocking = -1
            for i in range(count):
                if dual[i] > 0.0:
                    ratio = mu[i] / dual[i]
                    if blocking < 0 or ratio < partial:
                        partial = ratio
                        blocking = i
            step = min(full, partial)
            if step == math.inf:
                return -1  # infeasible direction (cannot happen for a feasible level)
            if full < math.inf:
                for j in range(r):
                    v[j] = v[j] + step * z[j]
            for i in range(count):
                mu[i] = mu[i] - step * dual[i]
            t_new += step
            if step == full:
                # the row joins: N grows by a column, the factor by a row [half, sqrt(zz)]
                for j in range(r):
                    N[j, count] = a[j]
                for i in range(count):
                    gram[count, i] = half[i]
                gram[count, count] = math.sqrt(zz)
                work[count] = row
                sides[count] = side
                mu[count] = t_new
                free[row] = False
                count += 1
                regular = True
                joined = True
                break
            free[work[blocking]] = True
            _remove_entry(work, sides, mu, count, blocking)
            count -= 1
            regular = _columns(Ut, work, sides, count, N, gram) < 0
        if not joined:
            return -1


@_jit
def _columns(
    Ut: FloatArray,
    work: NDArray[np.int64],
    sides: NDArray[np.int64],
    count: int,
    N: FloatArray,
    gram: FloatArray,
) -> int:
    """``N`` (signed columns) and the lower Cholesky factor of ``N^T N``.

    Returns -1, or the index of the first working row that depends on those before it (its
    pivot is not positive, as ``dpotrf``'s ``info - 1``).
    """
    r = Ut.shape[1]
    for i in range(count):
        sign = 1.0 - 2.0 * sides[i]
        col = work[i]
        for j in range(r):
            N[j, i] = Ut[col, j] * sign
    for i in range(count):
        for m in range(i + 1):
            s = 0.0
            for j in range(r):
                s += N[j, i] * N[j, m]
            gram[i, m] = s
    for i in range(count):
        d = gram[i, i]
        for m in range(i):
            d -= gram[i, m] * gram[i, m]
        if not d > 0.0:
            return i
        d = math.sqrt(d)
        gram[i, i] = d
        for p in range(i + 1, count):
            s = gram[p, i]
            for m in range(i):
                s -= gram[p, m] * gram[i, m]
            gram[p, i] = s / d
    return -1


@_jit
def _solve(gram: FloatArray, count: int, b: FloatArray, half: FloatArray, out: FloatArray) -> bool:
    """``out = (N^T N)^{-1} b`` through the factor; ``half = L^{-1} b`` (False: singular)."""
    for i in range(count):
        if gram[i, i] == 0.0:
            return False
    for i in range(count):
        s = b[i]
        for m in range(i):
            s -= gram[i, m] * half[m]
        half[i] = s / gram[i, i]
    for i in range(count - 1, -1, -1):
        s = half[i]
        for m in range(i + 1, count):
            s -= gram[m, i] * out[m]
        out[i] = s / gram[i, i]
    return True
