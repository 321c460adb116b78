r"""The numba kernels of the compiled path, in one module (one on-disk cache).

Everything compiled lives here, so that numba's cache, which is invalidated per source file,
never mixes kernels of two versions: a kernel that calls a kernel of another file would keep
its cached code when only that file changed.

Two groups, both written for numba's nopython mode (plain loops over float64 arrays, no
optional arguments: empty arrays and flags instead):

* the bounded dual active-set search (Goldfarb and Idnani; :mod:`.search` is its
  reference), :func:`search_kernel`;
* the whole cascade of a tick (:func:`cascade_kernel`): every level's null-space update,
  its factorisations (Householder QR with column pivoting and its rank decision, the SVD
  when the rank is ambiguous), the closed forms of :mod:`.fast` on the stored, corrected or
  searched active set with their KKT checks, the rows in force, the binding rows fixed as
  equalities, the final ``min |x|^2`` step and the violations. It is the same algorithm as
  the pure-Python path (:mod:`.cascade`, :mod:`.fast`, :mod:`.linalg`: the same sets tried
  in the same order, the same tolerances, the same rank and degeneracy tests); the
  factorisations are its own loops (not LAPACK's), so results agree with the pure path to
  round-off, not bit for bit. A level the closed forms cannot solve stops the kernel before
  that level (the caller then goes on in Python, with the QP).

Matrices are row-major; a basis ``Z`` (``n x r``) is kept as ``Zt = Z^T`` (``r x n``: its
columns are contiguous rows), and a QR factorisation of ``X = W^T`` is done in place on the
rows of ``W`` (the columns of ``X``): ``W[j, :j+1]`` holds column ``j`` of ``R``,
``W[j, j+1:]`` the tail of its Householder vector (LAPACK's ``dgeqrf`` layout, transposed).
An active set is one int64 array: ``[n_lower, n_upper, n_below, n_above, lower..., upper...,
below..., above...]`` (each part sorted), the layout of :class:`.active_set.ActiveSet`.
"""

from __future__ import annotations

import math

import numpy as np

from .._numba_cache import jit, jit_inner

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; kept optional here
    numba = None  # type: ignore[assignment]

_jit = jit
_jit_inner = jit_inner


# Constants of the pure path (compile-time constants here; tests/hierarchy/test_compiled.py
# checks that they equal the pure path's).
PRIMAL_TOLERANCE = 1e-10  # active_set.PRIMAL_TOLERANCE
DUAL_TOLERANCE = 1e-9  # active_set.DUAL_TOLERANCE
DEGENERATE = 1e-8  # fast._DEGENERATE
CLEAR = 1e3  # fast._CLEAR
SAFE = 1e6  # fast._SAFE
K_REGULAR = 1e-2  # fast._K_REGULAR
AMBIGUITY = 1e3  # linalg._AMBIGUITY
CONSTANT_ROW = 1e-8  # cascade.CONSTANT_ROW
BINDING_TOLERANCE = 1e-6  # cascade.BINDING_TOLERANCE
HARD_TOLERANCE = 1e-12  # cascade.HARD_TOLERANCE
EXACT_FLOOR = 1e-12  # cascade.EXACT_FLOOR
CONE_SUPPORT = 1e-6  # cascade.CONE_SUPPORT
CONE_SCREEN = 4.0  # cascade.CONE_SCREEN
_EPS = 2.220446049250313e-16  # cascade._EPS
EXACT_RANK = 1e-14  # cascade.EXACT_RANK
EXACT_LIMIT = 1e-7  # cascade.EXACT_LIMIT
SEARCH_REGULARIZATION = 1e-9  # search.REGULARIZATION
DEPENDENT = 1e-12  # search._DEPENDENT
_CONSTANT_ROW_2 = CONSTANT_ROW**2

# Status of cascade_kernel (info[0]).
DONE = 0
"""Every level solved; ``x`` and the violations are written."""
STOPPED = 1
"""Stopped before level ``info[1]`` (its closed forms failed: the QP decides, in Python)."""
NOT_STARTED = 2
"""Nothing done (hard equality rows: the Python path eliminates them)."""


# ====================================================================== the search
@_jit_inner
def _remove_entry(work, sides, mu, count, index):
    """Delete entry ``index`` of the first ``count`` of ``work``, ``sides`` and ``mu``."""
    for i in range(index, count - 1):
        work[i] = work[i + 1]
        sides[i] = sides[i + 1]
        mu[i] = mu[i + 1]


@_jit
def search_kernel(Ut, c, hold_lo, hold_up, check_lo, check_up, work, sides, count, max_steps):
    """The search of :mod:`.search` on ``Ut = U^T`` (k, r) and ``c``; the set size or -1.

    ``work[:count]``, ``sides[:count]``: the warm rows and their sides (0: lower bound, 1:
    upper bound) on entry; on exit, the working set found (the first ``size`` entries).
    Same steps as the reference: the same working set, the same partial steps, the same
    choice of the most violated row (first index on ties, as ``numpy.argmax``), the same
    Cholesky factor of ``N^T N`` grown by one row when a row joins and refactored when one
    leaves; only the summation order of the dot products differs (loops, not BLAS).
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
        if not _solve_gram(gram, count, tmp, half, mu):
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
                if not _solve_gram(gram, count, tmp, half, dual):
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
            full = gap / zz if zz > DEPENDENT * aa else math.inf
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


@_jit_inner
def _columns(Ut, work, sides, count, N, gram):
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
    return _cholesky(gram, count, 0.0)


@_jit_inner
def _cholesky(G, m, shift):
    """The lower Cholesky factor of ``G[:m, :m] - shift I``, in place (its lower triangle).

    Returns -1, or the index of the first pivot that is not positive (as ``dpotrf``'s
    ``info - 1``; the factor is complete only before it).
    """
    for j in range(m):
        d = G[j, j] - shift
        for p in range(j):
            d -= G[j, p] * G[j, p]
        if not d > 0.0:
            return j
        d = math.sqrt(d)
        G[j, j] = d
        for i in range(j + 1, m):
            v = G[i, j]
            for p in range(j):
                v -= G[i, p] * G[j, p]
            G[i, j] = v / d
    return -1


@_jit_inner
def _solve_gram(gram, count, b, half, out):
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


# ====================================================================== dense helpers
@_jit_inner
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@_jit_inner
def _dot4(v, b0, b1, b2, b3):
    """:func:`_dot` of ``v`` with four vectors at once: four independent sums in column order.

    Each is the floats of ``_dot(v, b_k)`` (products commute in IEEE arithmetic); the
    processor overlaps the four, where one sum waits for its previous addition.
    """
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    for t in range(v.shape[0]):
        w = v[t]
        s0 += w * b0[t]
        s1 += w * b1[t]
        s2 += w * b2[t]
        s3 += w * b3[t]
    return s0, s1, s2, s3


@_jit_inner
def _single_entry(a):
    """The index of the one nonzero entry of ``a``, -1 if it has none, -2 if it has more.

    A row with at most one nonzero entry ``a_k`` (a box row, a posture row) has
    ``_dot(a, b) == a_k b_k + 0.0`` bit for bit for a finite ``b``: the sum starts at +0.0,
    every other product is a signed zero, and adding one to a nonzero float leaves it as
    it is (the ``+ 0.0`` turns a product -0.0 into the sum's +0.0).
    """
    found = -1
    for t in range(a.shape[0]):
        if a[t] != 0.0:
            if found >= 0:
                return -2
            found = t
    return found


@_jit_inner
def _rows_times_basis(A, Zt):
    """``A Z`` (``m x r``) with ``Zt = Z^T`` (``r x n``).

    Each entry is :func:`_dot` of its row and basis vector (the same floats: one sum in
    column order), four of them side by side: four independent sums that the processor
    runs in parallel, where one sum waits for its previous addition. A row with at most one
    nonzero entry (a box or posture row) is that entry's products (:func:`_single_entry`).
    """
    m = A.shape[0]
    r = Zt.shape[0]
    out = np.empty((m, r))
    for i in range(m):
        a = A[i]
        only = _single_entry(a)
        if only >= -1:  # at most one nonzero entry: each sum is that product (plus 0.0)
            for j in range(r):
                out[i, j] = (a[only] * Zt[j, only] if only >= 0 else 0.0) + 0.0
            continue
        j = 0
        while j + 4 <= r:
            s0, s1, s2, s3 = _dot4(a, Zt[j], Zt[j + 1], Zt[j + 2], Zt[j + 3])
            out[i, j] = s0
            out[i, j + 1] = s1
            out[i, j + 2] = s2
            out[i, j + 3] = s3
            j += 4
        while j < r:
            out[i, j] = _dot(a, Zt[j])
            j += 1
    return out


@_jit_inner
def _combine(x0, Zt, y):
    """``x0 + Z y``."""
    x = x0.copy()
    for j in range(Zt.shape[0]):
        c = y[j]
        row = Zt[j]
        for i in range(x.shape[0]):
            x[i] += c * row[i]
    return x


@_jit_inner
def _matvec(A, x):
    """``A x``: :func:`_dot` of every row (the same floats), four rows side by side."""
    m = A.shape[0]
    out = np.empty(m)
    i = 0
    while i + 4 <= m:
        s0, s1, s2, s3 = _dot4(x, A[i], A[i + 1], A[i + 2], A[i + 3])
        out[i] = s0
        out[i + 1] = s1
        out[i + 2] = s2
        out[i + 3] = s3
        i += 4
    while i < m:
        out[i] = _dot(A[i], x)
        i += 1
    return out


@_jit_inner
def _householder(W, j, start, length):
    """LAPACK's ``dlarfg`` on ``W[j, start:length]``: beta in place, the tail becomes ``v``."""
    alpha = W[j, start]
    xn = 0.0
    for i in range(start + 1, length):
        xn += W[j, i] * W[j, i]
    if xn == 0.0:
        return 0.0
    beta = -math.copysign(math.hypot(alpha, math.sqrt(xn)), alpha)
    tau = (beta - alpha) / beta
    scale = 1.0 / (alpha - beta)
    for i in range(start + 1, length):
        W[j, i] *= scale
    W[j, start] = beta
    return tau


@_jit_inner
def _qr(W, m, length, tau, perm, pivot):
    """Householder QR of ``X = W[:m, :length]^T`` in place (column pivoting if ``pivot``).

    Column ``j`` of ``X`` is row ``j`` of ``W``. With pivoting, step ``j`` takes the
    remaining column of largest norm (first on ties, as LAPACK's ``idamax``) and ``perm[j]``
    is the original index of column ``j``. Returns the number of reflectors ``min(m, length)``.
    """
    t = min(m, length)
    for j in range(m):
        perm[j] = j
    for j in range(t):
        if pivot:
            best = -1.0
            arg = j
            for c in range(j, m):
                s = 0.0
                for i in range(j, length):
                    s += W[c, i] * W[c, i]
                if s > best:
                    best = s
                    arg = c
            if arg != j:
                for i in range(length):
                    tmp = W[j, i]
                    W[j, i] = W[arg, i]
                    W[arg, i] = tmp
                swap = perm[j]
                perm[j] = perm[arg]
                perm[arg] = swap
        tj = _householder(W, j, j, length)
        tau[j] = tj
        if tj != 0.0:
            for c in range(j + 1, m):
                d = W[c, j]
                for i in range(j + 1, length):
                    d += W[j, i] * W[c, i]
                d *= tj
                W[c, j] -= d
                for i in range(j + 1, length):
                    W[c, i] -= d * W[j, i]
    return t


@_jit_inner
def _apply_q(W, tau, t, v):
    """``v <- Q v`` (``Q = H_0 ... H_{t-1}``)."""
    length = v.shape[0]
    for j in range(t - 1, -1, -1):
        tj = tau[j]
        if tj == 0.0:
            continue
        d = v[j]
        for i in range(j + 1, length):
            d += W[j, i] * v[i]
        d *= tj
        v[j] -= d
        for i in range(j + 1, length):
            v[i] -= d * W[j, i]


@_jit_inner
def _apply_qt(W, tau, t, v):
    """``v <- Q^T v``."""
    length = v.shape[0]
    for j in range(t):
        tj = tau[j]
        if tj == 0.0:
            continue
        d = v[j]
        for i in range(j + 1, length):
            d += W[j, i] * v[i]
        d *= tj
        v[j] -= d
        for i in range(j + 1, length):
            v[i] -= d * W[j, i]


@_jit_inner
def _apply_qt_rows(W, tau, t, Y):
    """``Y <- Q^T Y`` in place (``Y``: ``length x n``; ``Q`` acts on the row index).

    With ``Y = Z^T`` this is ``(Z Q)^T``: the basis rotated by ``Q``.
    """
    length, n = Y.shape
    d = np.empty(n)
    for j in range(t):
        tj = tau[j]
        if tj == 0.0:
            continue
        for c in range(n):
            d[c] = Y[j, c]
        for i in range(j + 1, length):
            w = W[j, i]
            if w != 0.0:
                for c in range(n):
                    d[c] += w * Y[i, c]
        for c in range(n):
            d[c] *= tj
            Y[j, c] -= d[c]
        for i in range(j + 1, length):
            w = W[j, i]
            if w != 0.0:
                for c in range(n):
                    Y[i, c] -= w * d[c]


@_jit_inner
def _explicit_q(W, tau, t, length):
    """``Q^T`` (``length x length``) of the reflectors: row ``c`` is column ``c`` of ``Q``."""
    Qt = np.zeros((length, length))
    for c in range(length):
        Qt[c, c] = 1.0
    _apply_qt_rows(W, tau, t, Qt)  # Q^T I: row c of Q^T is column c of Q
    return Qt


@_jit_inner
def _forward_rt(W, b, p):
    """Solve ``R^T a = b`` for the leading ``p x p`` triangle of ``R`` (``R[l, i] = W[i, l]``)."""
    a = np.empty(p)
    for i in range(p):
        s = b[i]
        for m in range(i):
            s -= W[i, m] * a[m]
        a[i] = s / W[i, i]
    return a


@_jit_inner
def _backward_r(W, b, p):
    """Solve ``R a = b`` for the leading ``p x p`` triangle of ``R``."""
    a = np.empty(p)
    for i in range(p - 1, -1, -1):
        s = b[i]
        for m in range(i + 1, p):
            s -= W[m, i] * a[m]
        a[i] = s / W[i, i]
    return a


@_jit_inner
def _diag_range(W, t):
    """Smallest and largest ``|diag(R)|``."""
    lo = math.inf
    hi = 0.0
    for j in range(t):
        d = abs(W[j, j])
        lo = min(lo, d)
        hi = max(hi, d)
    return lo, hi


# ====================================================================== the row space
# RowSpace of linalg.py: M (m x r) = L Q_1^T. A tuple
#   (kind, rank, min_pivot, W, tau, t, perm, Qt, U1, s)
# kind 0: pivoted QR of M^T in W (rows of M); kind 1: explicit Q (SVD, or m == 0 or r == 0).


@_jit_inner
def _row_space(M, tol):
    """The factorisation of ``M`` with the rank decision of :class:`.linalg.RowSpace`."""
    m, r = M.shape
    empty2 = np.zeros((0, 0))
    if m == 0 or r == 0:
        Qt = np.zeros((r, r))
        for i in range(r):
            Qt[i, i] = 1.0
        return (1, 0, -1.0, empty2, np.zeros(0), 0, np.zeros(0, np.int64), Qt, empty2, np.zeros(0))
    W = M.copy()
    tau = np.zeros(min(m, r))
    perm = np.zeros(m, dtype=np.int64)
    t = _qr(W, m, r, tau, perm, m >= 0)  # (a run-time True: see cascade_kernel)
    p = 0
    kept = -1.0
    ambiguous = False
    for j in range(t):
        d = abs(W[j, j])
        if d > tol:
            if d < tol * AMBIGUITY:
                ambiguous = True
                break
            p += 1
            if kept < 0.0 or d < kept:
                kept = d
        elif d > tol / AMBIGUITY:
            ambiguous = True
            break
    if not ambiguous:
        return (0, p, kept, W, tau, t, perm, empty2, empty2, np.zeros(0))
    U, s, Vt = np.linalg.svd(M)
    p = 0
    for i in range(s.shape[0]):
        if s[i] > tol:
            p += 1
    U1 = np.ascontiguousarray(U[:, :p])
    return (1, p, -1.0, empty2, np.zeros(0), 0, np.zeros(0, np.int64), Vt.copy(), U1, s.copy())


@_jit_inner
def _rs_solve_l(rs, rhs):
    """``argmin_a |L a - rhs|`` (``M = L Q_1^T``, ``L`` of full column rank)."""
    kind, p, _, W, _, _, perm, _, U1, s = rs
    if kind == 1:
        a = np.empty(p)
        for c in range(p):
            acc = 0.0
            for i in range(U1.shape[0]):
                acc += U1[i, c] * rhs[i]
            a[c] = acc / s[c]
        return a
    m = W.shape[0]
    b = np.empty(m)
    for i in range(m):
        b[i] = rhs[perm[i]]
    if p == m:  # M of full row rank: L = P R^T, R triangular
        return _forward_rt(W, b, p)
    # L = P R[:p]^T (m x p): least squares through the QR of L (its columns: rows of R).
    L = np.zeros((p, m))
    for i in range(p):
        for c in range(i, m):
            L[i, c] = W[c, i]
    tau2 = np.zeros(p)
    perm2 = np.zeros(p, dtype=np.int64)
    t2 = _qr(L, p, m, tau2, perm2, m < 0)
    _apply_qt(L, tau2, t2, b)
    return _backward_r(L, b, p)


@_jit_inner
def _rs_apply_q(rs, a, r):
    """``Q [a; 0]`` (``r`` entries)."""
    kind, p, _, W, tau, t, _, Qt, _, _ = rs
    y = np.zeros(r)
    if kind == 1:
        for c in range(p):
            ac = a[c]
            row = Qt[c]
            for i in range(r):
                y[i] += ac * row[i]
        return y
    for c in range(p):
        y[c] = a[c]
    _apply_q(W, tau, t, y)
    return y


@_jit_inner
def _rs_lstsq(rs, rhs, r):
    """Minimum-norm ``argmin_y |M y - rhs|`` (within the numerical rank)."""
    if rs[1] == 0:
        return np.zeros(r)
    return _rs_apply_q(rs, _rs_solve_l(rs, rhs), r)


@_jit_inner
def _rs_rotate(rs, Zt):
    """``(Z Q)^T`` for ``Zt = Z^T`` (a new array)."""
    kind, _, _, W, tau, t, _, Qt, _, _ = rs
    if kind == 1:
        r, n = Zt.shape
        out = np.zeros((r, n))
        for j in range(r):
            for i in range(r):
                q = Qt[j, i]
                if q != 0.0:
                    for c in range(n):
                        out[j, c] += q * Zt[i, c]
        return out
    out = Zt.copy()
    _apply_qt_rows(W, tau, t, out)
    return out


@_jit_inner
def _rs_qt_vec(rs, v):
    """``Q^T v`` (a new array)."""
    kind, _, _, W, tau, t, _, Qt, _, _ = rs
    if kind == 1:
        return _matvec(Qt, v)
    out = v.copy()
    _apply_qt(W, tau, t, out)
    return out


# ====================================================================== small solves
@_jit_inner
def _min_norm(G, h, floor):
    """:func:`.fast._min_norm`: minimum-norm ``G b = h`` (``s <= c``); ok flag and ``b``."""
    s, c = G.shape
    if s == 1:
        g = G[0]
        gg = _dot(g, g)
        norm = math.sqrt(gg)
        if norm <= max(floor, DEGENERATE * max(1.0, norm)):
            return False, np.zeros(c)
        out = np.empty(c)
        f = h[0] / gg
        for i in range(c):
            out[i] = g[i] * f
        return True, out
    W = G.copy()
    tau = np.zeros(min(s, c))
    perm = np.zeros(s, dtype=np.int64)
    t = _qr(W, s, c, tau, perm, c < 0)
    lo, hi = _diag_range(W, t)
    if lo <= max(floor, DEGENERATE * max(1.0, hi)):
        return False, np.zeros(c)
    v = _forward_rt(W, h, s)
    out = np.zeros(c)
    for i in range(s):
        out[i] = v[i]
    _apply_q(W, tau, t, out)
    return True, out


@_jit_inner
def _lstsq(BN, rhs, sv_tol, deficient):
    """:func:`.fast._lstsq`: minimum-norm ``argmin_w |BN w - rhs|``."""
    m, n = BN.shape
    if not deficient and m > 0 and n > 0:
        if m >= n:  # QR of BN: its columns are the rows of BN^T
            W = np.ascontiguousarray(BN.T)
            tau = np.zeros(n)
            perm = np.zeros(n, dtype=np.int64)
            t = _qr(W, n, m, tau, perm, n < 0)
            lo, hi = _diag_range(W, t)
            if lo > max(sv_tol * CLEAR, 1e-8 * hi):
                b = rhs.copy()
                _apply_qt(W, tau, t, b)
                return _backward_r(W, b, n)
        else:  # LQ of BN: QR of BN^T, whose columns are the rows of BN
            W = BN.copy()
            tau = np.zeros(m)
            perm = np.zeros(m, dtype=np.int64)
            t = _qr(W, m, n, tau, perm, m < 0)
            lo, hi = _diag_range(W, t)
            if lo > max(sv_tol * CLEAR, 1e-8 * hi):
                v = _forward_rt(W, rhs, m)
                out = np.zeros(n)
                for i in range(m):
                    out[i] = v[i]
                _apply_q(W, tau, t, out)
                return out
    return _rs_lstsq(_row_space(BN, sv_tol), rhs, n)


@_jit_inner
def _lstsq_factored(rs, Nt, rhs, sv_tol):
    """:func:`.fast._lstsq_factored` (``Nt = N^T``): ok flag and ``w``."""
    kind, p, pivot = rs[0], rs[1], rs[2]
    c = Nt.shape[0]
    if kind != 0 or p == 0 or p > c or pivot < SAFE * sv_tol:
        return False, np.zeros(c)
    K = np.empty((p, c))  # K = Q_1^T N: its rows... as W of an LQ: rows of K
    for j in range(c):
        u = _rs_qt_vec(rs, Nt[j])
        for i in range(p):
            K[i, j] = u[i]
    a = _rs_solve_l(rs, rhs)
    tau = np.zeros(p)
    perm = np.zeros(p, dtype=np.int64)
    t = _qr(K, p, c, tau, perm, c < 0)  # LQ of K
    prod = 1.0
    for j in range(t):
        prod *= abs(K[j, j])
    if prod < K_REGULAR:
        return False, np.zeros(c)
    v = _forward_rt(K, a, p)
    w = np.zeros(c)
    for i in range(p):
        w[i] = v[i]
    _apply_q(K, tau, t, w)
    return True, w


@_jit_inner
def _lu(A):
    """LU with partial pivoting of the square ``A`` (a copy; LAPACK's ``dgetrf``)."""
    n = A.shape[0]
    LU = A.copy()
    piv = np.zeros(n, dtype=np.int64)
    for j in range(n):
        arg = j
        best = abs(LU[j, j])
        for i in range(j + 1, n):
            if abs(LU[i, j]) > best:
                best = abs(LU[i, j])
                arg = i
        piv[j] = arg
        if arg != j:
            for c in range(n):
                tmp = LU[j, c]
                LU[j, c] = LU[arg, c]
                LU[arg, c] = tmp
        d = LU[j, j]
        if d != 0.0:
            for i in range(j + 1, n):
                LU[i, j] /= d
                f = LU[i, j]
                if f != 0.0:
                    for c in range(j + 1, n):
                        LU[i, c] -= f * LU[j, c]
    return LU, piv


@_jit_inner
def _lu_solve(LU, piv, b):
    """``A x = b`` through :func:`_lu`."""
    n = LU.shape[0]
    x = b.copy()
    for j in range(n):
        p = piv[j]
        if p != j:
            tmp = x[j]
            x[j] = x[p]
            x[p] = tmp
    for i in range(n):
        s = x[i]
        for m in range(i):
            s -= LU[i, m] * x[m]
        x[i] = s
    for i in range(n - 1, -1, -1):
        s = x[i]
        for m in range(i + 1, n):
            s -= LU[i, m] * x[m]
        x[i] = s / LU[i, i]
    return x


@_jit_inner
def _lu_solve_t(LU, piv, b):
    """``A^T x = b`` through :func:`_lu`."""
    n = LU.shape[0]
    x = b.copy()
    for i in range(n):  # U^T
        s = x[i]
        for m in range(i):
            s -= LU[m, i] * x[m]
        x[i] = s / LU[i, i]
    for i in range(n - 1, -1, -1):  # L^T (unit)
        s = x[i]
        for m in range(i + 1, n):
            s -= LU[m, i] * x[m]
        x[i] = s
    for j in range(n - 1, -1, -1):
        p = piv[j]
        if p != j:
            tmp = x[j]
            x[j] = x[p]
            x[p] = tmp
    return x


# ====================================================================== active sets
@_jit_inner
def _set_total(g):
    return g[0] + g[1] + g[2] + g[3]


@_jit_inner
def _same_set(a, b):
    for i in range(4):
        if a[i] != b[i]:
            return False
    for i in range(4, 4 + _set_total(a)):
        if a[i] != b[i]:
            return False
    return True


@_jit_inner
def _merge(g, part, extra, count, out, pos):
    """Sorted union (``numpy.union1d``) of a part of ``g`` and ``extra[:count]``.

    ``part``: 0 lower, 1 upper, 2 below, 3 above; ``extra`` sorted. Written at ``out[pos:]``;
    returns its size.
    """
    start = 4
    for i in range(part):
        start += g[i]
    a = g[start : start + g[part]]
    i = 0
    j = 0
    size = 0
    last = -1
    na = a.shape[0]
    while i < na or j < count:
        if j >= count or (i < na and a[i] <= extra[j]):
            v = a[i]
            i += 1
        else:
            v = extra[j]
            j += 1
        if size == 0 or v != last:
            out[pos + size] = v
            size += 1
            last = v
    return size


@_jit_inner
def _grown(g, adds, counts, cap):
    """The set with ``adds[part][:counts[part]]`` joined to each part (sorted unions)."""
    out = np.zeros(cap, dtype=np.int64)
    pos = 4
    for part in range(4):
        size = _merge(g, part, adds[part], counts[part], out, pos)
        out[part] = size
        pos += size
    return out


@_jit_inner
def _shrunk(g, keep, cap):
    """The set without its entries where ``keep`` (per entry of ``g[4:]``) is False."""
    out = np.zeros(cap, dtype=np.int64)
    pos = 4
    src = 4
    for part in range(4):
        size = 0
        for _ in range(g[part]):
            if keep[src - 4]:
                out[pos] = g[src]
                pos += 1
                size += 1
            src += 1
        out[part] = size
    return out


@_jit_inner
def _set_from_search(work, sides, size, cap):
    """The set of a search's working rows (lower then upper, each sorted)."""
    out = np.zeros(cap, dtype=np.int64)
    pos = 4
    for part in range(2):
        begin = pos
        for q in range(size):
            if sides[q] == part:
                # insertion into the sorted run out[begin:pos]
                v = work[q]
                i = pos
                while i > begin and out[i - 1] > v:
                    out[i] = out[i - 1]
                    i -= 1
                out[i] = v
                pos += 1
        out[part] = pos - begin
    return out


# ====================================================================== one level
# The rows in force: C (k x n), LU (k x 2, widened bounds), lo_chk / up_chk (k) the check
# bounds. A level's inequality rows ("lv"): A_I (mI x n), shifted (2 x mI) = bounds - A_I x0,
# l_nar / l_wid / u_nar / u_wid (mI) the check bounds of fast.LevelRows.


@_jit_inner
def _held_rows(C, g):
    s = g[0] + g[1]
    CS = np.empty((s, C.shape[1]))
    for q in range(s):
        CS[q] = C[g[4 + q]]
    return CS


@_jit_inner
def _held_bounds(LU, g):
    """The held bound of each held row in force (lower rows, then upper rows)."""
    s = g[0] + g[1]
    h = np.empty(s)
    for q in range(s):
        h[q] = LU[g[4 + q], 0 if q < g[0] else 1]
    return h


@_jit_inner
def _decoupled(C, LU, rs, rhs, x0, Zrt, g):
    """:func:`.fast._decoupled` (``Zrt = (Z Q)^T``): ok flag and ``x``."""
    p = rs[1]
    r = Zrt.shape[0]
    s = g[0] + g[1]
    if s > r - p:
        return False, x0
    x = x0.copy()
    if p:
        a = _rs_solve_l(rs, rhs)
        for j in range(p):
            aj = a[j]
            row = Zrt[j]
            for i in range(x.shape[0]):
                x[i] += aj * row[i]
    if not s:
        return True, x
    CS = _held_rows(C, g)
    Nt = Zrt[p:]
    G = _rows_times_basis(CS, Nt)
    h = _held_bounds(LU, g) - _matvec(CS, x)
    ok, b = _min_norm(G, h, 0.0)
    if not ok:
        return False, x0
    return True, _combine(x, Nt, b)


@_jit_inner
def _stacked(C, LU, cx0, B, t, x0, Zt, g, sv_tol):
    """:func:`.fast._stacked`: ok flag and ``x``."""
    s = g[0] + g[1]
    r = Zt.shape[0]
    mb = B.shape[0]
    if mb + s > r:
        return False, x0
    G = np.empty((mb + s, r))
    h = np.empty(mb + s)
    for i in range(mb):
        G[i] = B[i]
        h[i] = t[i]
    if s:
        CS = _held_rows(C, g)
        GZ = _rows_times_basis(CS, Zt)
        hb = _held_bounds(LU, g)
        for q in range(s):
            G[mb + q] = GZ[q]
            h[mb + q] = hb[q] - cx0[g[4 + q]]
    ok, y = _min_norm(G, h, sv_tol * CLEAR)
    if not ok:
        return False, x0
    return True, _combine(x0, Zt, y)


@_jit_inner
def _coupled(C, LU, cx0, B, t, identity, rs, use_space, deficient, Zt, g, sv_tol):
    """:func:`.fast._coupled`: ok flag, ``y`` and the multipliers of the held rows."""
    r = Zt.shape[0]
    s = g[0] + g[1]
    none = np.zeros(0)
    if not s:
        if identity:
            return True, t.copy(), none
        if use_space:
            return True, _rs_lstsq(rs, t, r), none
        if B.shape[0]:
            return True, _rs_lstsq(_row_space(B, sv_tol), t, r), none
        return True, np.zeros(r), none
    if s > r:
        return False, none, none
    CS = _held_rows(C, g)
    G = _rows_times_basis(CS, Zt)  # (s x r): the rows of G, the columns of G^T
    h = _held_bounds(LU, g)
    for q in range(s):
        h[q] -= cx0[g[4 + q]]
    if s == r:
        return _square(G, h, B, t, identity)
    W = G
    tau = np.zeros(s)
    perm = np.zeros(s, dtype=np.int64)
    tq = _qr(W, s, r, tau, perm, r < 0)
    lo, hi = _diag_range(W, tq)
    if lo <= DEGENERATE * max(1.0, hi):
        return False, none, none  # degenerate held rows: the QP decides
    Qt = _explicit_q(W, tau, tq, r)  # row c: column c of Q
    v = _forward_rt(W, h, s)
    y = np.zeros(r)
    for c in range(s):
        vc = v[c]
        row = Qt[c]
        for i in range(r):
            y[i] += vc * row[i]
    Nt = Qt[s:]
    if identity:
        u = t - y
        for j in range(r - s):
            f = _dot(Nt[j], u)
            row = Nt[j]
            for i in range(r):
                y[i] += f * row[i]
    elif B.shape[0]:
        res = t - _matvec(B, y)
        ok = False
        w = np.zeros(r - s)
        if deficient and use_space:
            ok, w = _lstsq_factored(rs, Nt, res, sv_tol)
        if not ok:
            BN = _rows_times_basis(B, Nt)
            w = _lstsq(BN, res, sv_tol, deficient)
        for j in range(r - s):
            f = w[j]
            row = Nt[j]
            for i in range(r):
                y[i] += f * row[i]
    if identity:
        gradient = y - t
    else:
        e = _matvec(B, y) - t
        gradient = np.zeros(r)
        for i in range(B.shape[0]):
            ei = e[i]
            for j in range(r):
                gradient[j] += ei * B[i, j]
    q1g = np.empty(s)
    for c in range(s):
        q1g[c] = _dot(Qt[c], gradient)
    lam = _backward_r(W, q1g, s)
    return True, y, lam


@_jit_inner
def _square(G, h, B, t, identity):
    """:func:`.fast._square`: held rows ``G`` that fix all of ``y`` (one LU of ``G^T``)."""
    none = np.zeros(0)
    LU, piv = _lu(np.ascontiguousarray(G.T))
    lo, hi = _diag_range(LU, LU.shape[0])
    if lo <= DEGENERATE * max(1.0, hi):
        return False, none, none
    y = _lu_solve_t(LU, piv, h)  # G y = h
    if identity:
        gradient = y - t
    else:
        e = _matvec(B, y) - t
        gradient = np.zeros(y.shape[0])
        for i in range(B.shape[0]):
            for j in range(y.shape[0]):
                gradient[j] += e[i] * B[i, j]
    lam = _lu_solve(LU, piv, gradient)  # G^T lam = gradient
    return True, y, lam


@_jit_inner
def _check(C, lo_chk, up_chk, has_level, A_I, l_nar, l_wid, u_nar, u_wid, g, x, lam, cap):
    """:func:`.fast._check`: (0: passed, 1: corrected set), the set, ``C x``, ``A_I x``."""
    nl, nu, nb, na = g[0], g[1], g[2], g[3]
    s = nl + nu
    held_level = has_level and (nb + na) > 0
    ax = _matvec(A_I, x) if has_level else np.zeros(0)
    if lam.shape[0] or held_level:
        # dual feasibility: rows that hold too much are dropped
        keep = np.ones(max(_set_total(g), 1), dtype=np.bool_)
        dropped = False
        if lam.shape[0]:
            top = 0.0
            for i in range(lam.shape[0]):
                top = max(top, abs(lam[i]))
            tol = DUAL_TOLERANCE * (1.0 + top)
            for q in range(nl):
                if lam[q] < -tol:
                    keep[q] = False
                    dropped = True
            for q in range(nl, s):
                if lam[q] > tol:
                    keep[q] = False
                    dropped = True
        if has_level:
            for q in range(nb):
                i = g[4 + s + q]
                if ax[i] > l_wid[i]:
                    keep[s + q] = False
                    dropped = True
            for q in range(na):
                i = g[4 + s + nb + q]
                if ax[i] < u_nar[i]:
                    keep[s + nb + q] = False
                    dropped = True
        if dropped:
            return 1, _shrunk(g, keep, cap), np.zeros(0), ax
    k = C.shape[0]
    cx = _matvec(C, x)
    mI = ax.shape[0]
    add = np.zeros((4, max(k, mI, 1)), dtype=np.int64)
    counts = np.zeros(4, dtype=np.int64)
    for i in range(k):
        if cx[i] < lo_chk[i]:
            add[0, counts[0]] = i
            counts[0] += 1
        if cx[i] > up_chk[i]:
            add[1, counts[1]] = i
            counts[1] += 1
    if has_level:
        skip_low = np.zeros(mI, dtype=np.bool_)
        skip_high = np.zeros(mI, dtype=np.bool_)
        if held_level:  # rows held violated were checked above
            for q in range(nb):
                skip_low[g[4 + s + q]] = True
            for q in range(na):
                skip_high[g[4 + s + nb + q]] = True
        for i in range(mI):
            if ax[i] < l_nar[i] and not skip_low[i]:
                add[2, counts[2]] = i
                counts[2] += 1
            if ax[i] > u_wid[i] and not skip_high[i]:
                add[3, counts[3]] = i
                counts[3] += 1
    if counts[0] + counts[1] + counts[2] + counts[3] == 0:
        return 0, g, cx, ax
    return 1, _grown(g, add, counts, cap), cx, ax


@_jit_inner
def _attempt(
    C, LU, lo_chk, up_chk, cx0, has_M, M, rhs, identity, has_space, rs,
    has_level, A_I, shifted, l_nar, l_wid, u_nar, u_wid, x0, Zt, has_rot, Zrt, g, sv_tol, cap,
):  # fmt: skip
    """:func:`.fast._attempt`: (0: result, 1: corrected set, 2: give up) and its data."""
    r = Zt.shape[0]
    nb, na = g[2], g[3]
    s = g[0] + g[1]
    held_level = has_level and (nb + na) > 0
    # cost rows B y ~ t: the equality rows, then the level rows held violated
    if held_level:
        nv = nb + na
        mM = M.shape[0] if has_M else 0
        B = np.empty((mM + nv, r))
        t = np.empty(mM + nv)
        for i in range(mM):
            B[i] = M[i]
            t[i] = rhs[i]
        for q in range(nv):
            i = g[4 + s + q]
            row = A_I[i]
            for j in range(r):
                B[mM + q, j] = _dot(row, Zt[j])
            t[mM + q] = shifted[0 if q < nb else 1, i]
    elif has_M:
        B = M
        t = rhs
    elif has_level:
        B = np.zeros((0, r))
        t = np.zeros(0)
    else:  # the identity cost of the final step
        B = np.zeros((0, r))
        t = rhs
    deficient = has_space and has_M and rs[1] < M.shape[0]
    lam = np.zeros(0)
    ok = False
    x = x0
    if held_level:
        ok, x = _stacked(C, LU, cx0, B, t, x0, Zt, g, sv_tol)
    elif has_rot and has_space:
        ok, x = _decoupled(C, LU, rs, t, x0, Zrt, g)
    if not ok:
        use_space = has_space and not held_level
        solved, y, lam = _coupled(
            C, LU, cx0, B, t, identity and not held_level, rs, use_space, deficient, Zt, g, sv_tol
        )
        if not solved:
            return 2, g, x0, np.zeros(0), np.zeros(0), lam
        x = _combine(x0, Zt, y)
    if not math.isfinite(_dot(x, x)):
        return 2, g, x0, np.zeros(0), np.zeros(0), lam
    code, guess, cx, ax = _check(
        C, lo_chk, up_chk, has_level, A_I, l_nar, l_wid, u_nar, u_wid, g, x, lam, cap
    )
    return code, guess, x, cx, ax, lam


@_jit_inner
def _solve_level(
    C, LU, lo_chk, up_chk, cx0, has_M, M, rhs, identity, has_space, rs,
    has_level, A_I, shifted, l_nar, l_wid, u_nar, u_wid, x0, Zt, has_rot, Zrt, g, sv_tol, cap,
    steps,
):  # fmt: skip
    """:func:`.fast.solve_level`: ok, whether the first set passed, set, ``x``, ``A_I x``, lam."""
    for attempt in range(steps + 1):
        code, guess, x, _, ax, lam = _attempt(
            C, LU, lo_chk, up_chk, cx0, has_M, M, rhs, identity, has_space, rs,
            has_level, A_I, shifted, l_nar, l_wid, u_nar, u_wid, x0, Zt, has_rot, Zrt, g,
            sv_tol, cap,
        )  # fmt: skip
        if code == 0:
            return True, attempt == 0, guess, x, ax, lam
        if code == 2:
            break
        g = guess
    return False, False, g, x0, np.zeros(0), np.zeros(0)


@_jit_inner
def _least_distance(C, cx0, has_M, M, rhs, Zt):
    """:func:`.search._least_distance` as ``U^T`` (k, r) and ``c`` (ok flag first)."""
    r = Zt.shape[0]
    CZ = _rows_times_basis(C, Zt)  # G = C Z, (k x r)
    if not has_M:
        return True, CZ, rhs.copy()
    H = np.zeros((r, r))
    for i in range(M.shape[0]):
        row = M[i]
        for a in range(r):
            va = row[a]
            if va != 0.0:
                for b in range(r):
                    H[a, b] += va * row[b]
    top = -math.inf
    for a in range(r):
        top = max(top, H[a, a])
    shift = SEARCH_REGULARIZATION * top if top > 0.0 else 1.0
    for a in range(r):
        H[a, a] += shift
    if _cholesky(H, r, 0.0) >= 0:
        return False, CZ, rhs
    L = H  # its lower triangle is the Cholesky factor (the upper one is never read)
    Ut = _forward_rows(L, CZ)
    mt = np.zeros(r)  # M^T rhs
    for i in range(M.shape[0]):
        for a in range(r):
            mt[a] += rhs[i] * M[i, a]
    c = np.empty(r)
    for i in range(r):
        s = mt[i]
        for m in range(i):
            s -= L[i, m] * c[m]
        c[i] = s / L[i, i]
    return True, Ut, c


@_jit_inner
def _forward_rows(L, B):
    """``X`` with row ``q`` = ``L^{-1} B[q]`` (``L``: the lower triangle, ``r x r``).

    Forward substitution of each row (one sum per entry, in column order), four rows side
    by side: independent sums the processor overlaps (the same floats as one at a time).
    """
    k, r = B.shape
    X = np.empty_like(B)
    q = 0
    while q + 4 <= k:
        for i in range(r):
            s0 = B[q, i]
            s1 = B[q + 1, i]
            s2 = B[q + 2, i]
            s3 = B[q + 3, i]
            for m in range(i):
                v = L[i, m]
                s0 -= v * X[q, m]
                s1 -= v * X[q + 1, m]
                s2 -= v * X[q + 2, m]
                s3 -= v * X[q + 3, m]
            d = L[i, i]
            X[q, i] = s0 / d
            X[q + 1, i] = s1 / d
            X[q + 2, i] = s2 / d
            X[q + 3, i] = s3 / d
        q += 4
    while q < k:
        for i in range(r):
            s = B[q, i]
            for m in range(i):
                s -= L[i, m] * X[q, m]
            X[q, i] = s / L[i, i]
        q += 1
    return X


@_jit_inner
def _search(C, LU, lo_chk, up_chk, cx0, has_M, M, rhs, Zt, warm, budget, cap):
    """:func:`.compiled.find_active_set`: ok flag and the set (rows in force only)."""
    k = C.shape[0]
    r = Zt.shape[0]
    if not k or not r:
        return False, warm
    ok, Ut, c = _least_distance(C, cx0, has_M, M, rhs, Zt)
    if not ok:
        return False, warm
    hold_lo = np.empty(k)
    hold_up = np.empty(k)
    check_lo = np.empty(k)
    check_up = np.empty(k)
    for i in range(k):
        hold_lo[i] = LU[i, 0] - cx0[i]
        hold_up[i] = LU[i, 1] - cx0[i]
        check_lo[i] = lo_chk[i] - cx0[i]
        check_up[i] = up_chk[i] - cx0[i]
    work = np.zeros(k, dtype=np.int64)
    sides = np.zeros(k, dtype=np.int64)
    count = warm[0] + warm[1]
    for q in range(count):
        work[q] = warm[4 + q]
        sides[q] = 0 if q < warm[0] else 1
    found = search_kernel(Ut, c, hold_lo, hold_up, check_lo, check_up, work, sides, count, budget)
    if found < 0:
        return False, warm
    return True, _set_from_search(work, sides, found, cap)


# ====================================================================== the cascade
@_jit_inner
def _memory_get(sig_mem, valid, sets, slot, sig):
    """The set stored for ``slot`` if it was found for the same sizes (ok flag, set copy)."""
    cap = sets.shape[1]
    if slot < valid.shape[0] and valid[slot]:
        same = True
        for i in range(4):
            if sig_mem[slot, i] != sig[i]:
                same = False
        if same:
            return True, sets[slot].copy()
    return False, np.zeros(cap, dtype=np.int64)


@_jit_inner
def _memory_store(mem, slot, sig, g):
    """``cascade._Run._store_set``: keep ``g``, and the set it replaces as the older one."""
    sig_a, valid_a, sets_a, sig_o, valid_o, sets_o, _ = mem
    if valid_a[slot]:
        same = True
        for i in range(4):
            if sig_a[slot, i] != sig[i]:
                same = False
        if same and _same_set(sets_a[slot], g):
            return
        sig_o[slot] = sig_a[slot]
        sets_o[slot] = sets_a[slot]
        valid_o[slot] = True
    sig_a[slot] = sig
    sets_a[slot] = g
    valid_a[slot] = True


@_jit_inner
def _fast_level(
    mem, slot, C, LU, lo_chk, up_chk, x0, has_M, M, rhs, identity, has_space, rs,
    has_level, A_I, shifted, l_nar, l_wid, u_nar, u_wid, Zt, has_rot, Zrt, sv_tol, steps, one,
):  # fmt: skip
    """``cascade._Run._fast_level``: ok, ``x``, ``A_I x``, the set and its multipliers.

    ``one``: the number 1 as a run-time value (corrections of a searched or older set).

    Not ok: the QP decides (the caller stops before this level; nothing was stored).
    """
    sig_a, valid_a, sets_a, sig_o, valid_o, sets_o, unsettled = mem
    cap = sets_a.shape[1]
    k = C.shape[0]
    r = Zt.shape[0]
    sig = np.empty(4, dtype=np.int64)
    sig[0] = r
    sig[1] = k
    sig[2] = M.shape[0] if has_M else 0
    sig[3] = A_I.shape[0] if has_level else 0
    _, start = _memory_get(sig_a, valid_a, sets_a, slot, sig)
    cx0 = _matvec(C, x0)
    moving = unsettled[slot]
    searchable = not has_level  # (rhs is given whenever there is no level row)
    found = False
    first = False
    guess = start
    x = x0
    ax = np.zeros(0)
    lam = np.zeros(0)
    if not (moving and searchable):
        found, first, guess, x, ax, lam = _solve_level(
            C, LU, lo_chk, up_chk, cx0, has_M, M, rhs, identity, has_space, rs,
            has_level, A_I, shifted, l_nar, l_wid, u_nar, u_wid, x0, Zt, has_rot, Zrt, start,
            sv_tol, cap, steps,
        )  # fmt: skip
    has_older = False
    older = start
    if not found:
        has_older, older = _memory_get(sig_o, valid_o, sets_o, slot, sig)
    if not found and has_older and not searchable:
        found, _, guess, x, ax, lam = _solve_level(
            C, LU, lo_chk, up_chk, cx0, has_M, M, rhs, identity, has_space, rs,
            has_level, A_I, shifted, l_nar, l_wid, u_nar, u_wid, x0, Zt, has_rot, Zrt, older,
            sv_tol, cap, one,
        )  # fmt: skip
        first = False
    searched = False
    if not found and searchable:
        searched = True
        warm = older if moving and has_older else start
        budget = 3 * min(k, r) + 16
        for attempt in range(2):
            origin = warm if attempt == 0 else np.zeros(cap, dtype=np.int64)
            proposed_ok, proposed = _search(
                C, LU, lo_chk, up_chk, cx0, has_M, M, rhs, Zt, origin, budget, cap
            )
            if proposed_ok:
                found, _, guess, x, ax, lam = _solve_level(
                    C, LU, lo_chk, up_chk, cx0, has_M, M, rhs, identity, has_space, rs,
                    has_level, A_I, shifted, l_nar, l_wid, u_nar, u_wid, x0, Zt, has_rot, Zrt,
                    proposed, sv_tol, cap, one,
                )  # fmt: skip
                first = False
            if found or attempt == 1 or _set_total(origin) == 0:
                break
    if not found:
        return False, x0, ax, guess, lam
    unsettled[slot] = searched and not _same_set(guess, start)
    if not first:
        _memory_store(mem, slot, sig, guess)
    return True, x, ax, guess, lam


@_jit_inner
def _push(C, LU, chk, k, A, lo, up, fix, wide):
    """``cascade._Run._push``: rows ``lo <= A x <= up`` widened; returns the new ``k``.

    ``fix = 0`` (the hard rows): held at their own bounds (``LU = lo, up``).
    """
    for i in range(A.shape[0]):
        if not (math.isfinite(lo[i]) or math.isfinite(up[i])):
            continue  # a free row
        C[k] = A[i]
        sl = abs(lo[i]) + 1.0
        su = abs(up[i]) + 1.0
        if fix == 0.0:
            LU[k, 0] = lo[i]
            LU[k, 1] = up[i]
        else:
            LU[k, 0] = sl * -fix + lo[i]
            LU[k, 1] = su * fix + up[i]
        chk[0, k] = sl * -wide + lo[i]
        chk[1, k] = su * wide + up[i]
        k += 1
    return k


@_jit_inner
def _exact_null(Zt, D):
    """``cascade._exact_null``: ``Zt`` without its residual components along the rows ``D``."""
    d = D.shape[0]
    r = Zt.shape[0]
    floors = np.empty(d)
    big = np.zeros(d, dtype=np.bool_)
    count = 0
    E = _rows_times_basis(D, Zt)
    for i in range(d):
        floors[i] = EXACT_FLOOR * math.sqrt(_dot(D[i], D[i]))
        for j in range(r):
            e = E[i, j]
            if abs(e) > floors[i]:
                big[i] = True
        if big[i]:
            count += 1
    if not count:
        return Zt
    rows = np.empty(count, dtype=np.int64)
    q = 0
    for i in range(d):
        if big[i]:
            rows[q] = i
            q += 1
    ok, out = _exact_correction(Zt, D, E, rows)
    if not ok:
        return Zt
    if count < d:  # the other rows: still below the floor, or all rows corrected at once
        for i in range(d):
            if big[i]:
                continue
            for j in range(r):
                if abs(_dot(D[i], out[j])) > floors[i]:
                    ok, out = _exact_correction(Zt, D, E, np.arange(d))
                    return out if ok else Zt
    return out


@_jit_inner
def _exact_correction(Zt, D, E, rows):
    """``cascade._exact_correction``: ``Zt - X^T`` for the rows ``rows`` of ``D``; ok flag."""
    d = rows.shape[0]
    n = D.shape[1]
    r = Zt.shape[0]
    # pivoted Cholesky of G = D_S D_S^T (as LAPACK's dpstf2, lower): P^T G P = L L^T
    A = np.empty((d, d))
    top = 0.0
    for i in range(d):
        for c in range(i + 1):
            g = _dot(D[rows[i]], D[rows[c]])
            A[i, c] = g
            A[c, i] = g
        top = max(top, A[i, i])
    stop = EXACT_RANK * top
    piv = rows.copy()
    rank = 0
    for j in range(d):
        p = j
        for i in range(j + 1, d):
            if A[i, i] > A[p, p]:
                p = i
        ajj = A[p, p]
        if ajj <= stop or not math.isfinite(ajj) or (j == 0 and ajj <= 0.0):
            break
        if p != j:
            for c in range(d):
                A[j, c], A[p, c] = A[p, c], A[j, c]
            for i in range(d):
                A[i, j], A[i, p] = A[i, p], A[i, j]
            piv[j], piv[p] = piv[p], piv[j]
        ajj = math.sqrt(ajj)
        A[j, j] = ajj
        for i in range(j + 1, d):
            A[i, j] /= ajj
        for i in range(j + 1, d):  # the Schur complement (both triangles)
            lij = A[i, j]
            for c in range(j + 1, d):
                A[i, c] -= lij * A[c, j]
        rank += 1
    if rank == 0:
        return False, Zt
    # W = (L L^T)^{-1} E_P, X = D_P^T W
    W = np.empty((rank, r))
    b = np.empty(rank)
    half = np.empty(rank)
    column = np.empty(rank)
    for j in range(r):
        for q in range(rank):
            b[q] = E[piv[q], j]
        _solve_gram(A, rank, b, half, column)  # its pivots exceed stop: never singular
        for q in range(rank):
            W[q, j] = column[q]
    out = Zt.copy()
    for j in range(r):
        for q in range(rank):
            w = W[q, j]
            row = D[piv[q]]
            for c in range(n):
                out[j, c] -= w * row[c]
    for j in range(r):
        for c in range(n):
            if abs(out[j, c] - Zt[j, c]) > EXACT_LIMIT:
                return False, Zt
    return True, out


@_jit_inner
def _drop_rows(C, LU, chk, k, drop):
    """Remove the rows where ``drop`` (keeping the order); returns the new ``k``."""
    e = 0
    for i in range(k):
        if drop[i]:
            continue
        if e != i:
            C[e] = C[i]
            LU[e, 0] = LU[i, 0]
            LU[e, 1] = LU[i, 1]
            chk[0, e] = chk[0, i]
            chk[1, e] = chk[1, i]
        e += 1
    return e


@_jit_inner
def _fix_binding(C, LU, chk, k, Zt, g, lam, has_level, A_I, violation, sv_tol):
    """``cascade._Run._fix_binding``: the new ``Zt``, ``k`` and the level rows it fixed.

    ``g``, ``lam``: the level's set and multipliers (``_note_binding``); ``violation``: per
    level row held violated (order of the set), by how much it misses its bound.
    """
    s = g[0] + g[1]
    nv = g[2] + g[3]
    r = Zt.shape[0]
    fixed = np.zeros(0, dtype=np.int64)
    n_force = s if lam.shape[0] and s else 0
    n_level = nv if has_level else 0
    if not (n_force or n_level) or not r:
        return Zt, k, fixed
    top = 0.0
    for q in range(n_force):
        top = max(top, abs(lam[q]))
    for q in range(n_level):
        top = max(top, violation[q])
    threshold = BINDING_TOLERANCE * (1.0 + top)
    force = np.zeros(n_force, dtype=np.int64)
    nf = 0
    for q in range(n_force):
        value = lam[q] if q < g[0] else -lam[q]
        if value > threshold:
            force[nf] = g[4 + q]
            nf += 1
    level = np.zeros(n_level, dtype=np.int64)
    nl = 0
    for q in range(n_level):
        if violation[q] > threshold:
            level[nl] = g[4 + s + q]
            nl += 1
    fixed = level[:nl].copy()
    if not (nf or nl):
        return Zt, k, fixed
    G = np.empty((nl + nf, C.shape[1]))
    for q in range(nl):
        G[q] = A_I[level[q]]
    for q in range(nf):
        G[nl + q] = C[force[q]]
    Zt, k = _fix_rows(C, LU, chk, k, Zt, G, force, nf, sv_tol)
    return Zt, k, fixed


@_jit_inner
def _fix_rows(C, LU, chk, k, Zt, G, force, nf, sv_tol):
    """``cascade._Run._fix_rows``: the rows ``G`` fixed, ``force[:nf]`` dropped; ``Zt``, ``k``."""
    rs = _row_space(_rows_times_basis(G, Zt), sv_tol)
    rank = rs[1]
    if rank:
        Zt = _rs_rotate(rs, Zt)[rank:].copy()
    # the rows that leave the rows in force (fixed, then constant): D
    D = np.empty((k, C.shape[1]))
    nd = 0
    if nf:
        drop = np.zeros(k, dtype=np.bool_)
        for q in range(nf):
            drop[force[q]] = True
            D[nd] = C[force[q]]
            nd += 1
        k = _drop_rows(C, LU, chk, k, drop)
    # rows in force the basis can no longer move (_drop_constant_rows)
    if k and Zt.shape[0]:
        drop = np.zeros(k, dtype=np.bool_)
        any_constant = False
        CZ = _rows_times_basis(C[:k], Zt)
        for i in range(k):
            row = C[i]
            cz = 0.0
            for j in range(Zt.shape[0]):
                d = CZ[i, j]
                cz += d * d
            if cz <= _CONSTANT_ROW_2 * _dot(row, row):
                drop[i] = True
                any_constant = True
                D[nd] = row
                nd += 1
        if any_constant:
            k = _drop_rows(C, LU, chk, k, drop)
    if nd and Zt.shape[0]:
        Zt = _exact_null(Zt, D[:nd])
    return Zt, k


@_jit_inner
def _full_row_rank(O, tol):
    """``cascade._full_row_rank``: whether every singular value of ``O`` certainly exceeds ``tol``.

    Cholesky factorisation of ``O O^T - s I`` (``s``: ``tol^2`` and the round-off bound).
    """
    m, r = O.shape
    if m > r:
        return False
    G = np.empty((m, m))
    top = 0.0
    for i in range(m):
        for j in range(i + 1):
            G[i, j] = _dot(O[i], O[j])
        top = max(top, G[i, i])
    shift = tol * tol + CONE_SCREEN * (m + r + 2) * m * _EPS * top
    return _cholesky(G, m, shift) < 0


@_jit_inner
def _close_slabs(C, LU, chk, k, x0, Zt, sv_tol):
    """``cascade._Run._close_slabs``: the rows in force at a bound that close a cone, fixed.

    The SVD runs only when the screen :func:`_full_row_rank` fails, as in the pure path.

    Returns ``Zt``, ``k`` and whether anything was fixed.
    """
    r = Zt.shape[0]
    if k < 1 or r == 0:
        return Zt, k, False
    at_lo = np.zeros(k, dtype=np.bool_)
    at_up = np.zeros(k, dtype=np.bool_)
    n_lo = 0
    n_up = 0
    cx0 = _matvec(C[:k], x0)
    for i in range(k):
        v = cx0[i]
        lo = LU[i, 0]
        up = LU[i, 1]
        if math.isfinite(lo) and abs(v - lo) <= lo - chk[0, i]:  # not a violated row
            at_lo[i] = True
            n_lo += 1
        if math.isfinite(up) and abs(up - v) <= chk[1, i] - up:
            at_up[i] = True
            n_up += 1
    if n_lo + n_up < 2:
        return Zt, k, False
    m = n_lo + n_up
    rows = np.empty(m, dtype=np.int64)
    q = 0
    for i in range(k):
        if at_lo[i]:
            rows[q] = i
            q += 1
    for i in range(k):
        if at_up[i]:
            rows[q] = i
            q += 1
    O = _rows_times_basis(C[rows], Zt)  # the rows at their lower bound: negated
    for q in range(n_lo):
        for j in range(r):
            O[q, j] = -O[q, j]
    closed = np.zeros(k, dtype=np.bool_)
    any_closed = False
    for i in range(k):
        if at_lo[i] and at_up[i]:
            closed[i] = True
            any_closed = True
    # No singular value at or below the cutoff (the cheap screen): the SVD would find nothing.
    if not _full_row_rank(O, sv_tol):
        U, sigma, _ = np.linalg.svd(O)
        for q in range(m):
            if q < sigma.shape[0] and sigma[q] > sv_tol:
                continue
            top = 0.0
            for i in range(m):
                top = max(top, abs(U[i, q]))
            count = 0
            neg = 0
            pos = 0
            for i in range(m):
                w = U[i, q]
                if abs(w) > CONE_SUPPORT * top:
                    count += 1
                    if w < 0.0:
                        neg += 1
                    elif w > 0.0:
                        pos += 1
            if count > 1 and (neg == 0 or pos == 0):
                for i in range(m):
                    if abs(U[i, q]) > CONE_SUPPORT * top:
                        closed[rows[i]] = True
                        any_closed = True
    if not any_closed:
        return Zt, k, False
    nf = 0
    for i in range(k):
        if closed[i]:
            nf += 1
    force = np.empty(nf, dtype=np.int64)
    G = np.empty((nf, C.shape[1]))
    q = 0
    for i in range(k):
        if closed[i]:
            force[q] = i
            G[q] = C[i]
            q += 1
    Zt, k = _fix_rows(C, LU, chk, k, Zt, G, force, nf, sv_tol)
    return Zt, k, True


@_jit
def cascade_kernel(
    A, lo, up, starts, HA, hlo, hup, C, LU, chk, x_out, Zt_out, info, violations, hard_out,
    mem, sv_tol, fix, wide, steps, regularize,
):  # fmt: skip
    """One solve of the cascade (:meth:`.cascade._Run.execute`, lean path).

    Args:
        A: The levels' rows stacked (level ``j``: rows ``starts[j]:starts[j+1]``).
        lo: Their lower bounds.
        up: Their upper bounds.
        starts: The first row of each level, and the number of rows.
        HA: The hard rows stacked.
        hlo: Their lower bounds.
        hup: Their upper bounds.
        C: The rows in force (run buffer, written).
        LU: Their widened bounds (written).
        chk: Their check bounds (written).
        x_out: ``x`` (the solution, or the state where the kernel stopped).
        Zt_out: The basis ``Z^T`` where the kernel stopped (its first ``info[2]`` rows).
        info: ``[status, level, r, k, feasible point known, closed-form solves, x at the
            origin]`` (written).
        violations: Per level, its violation norm at ``x`` (written when done).
        hard_out: ``[largest violation of a hard row]`` (written when done).
        mem: The stored active sets (``compiled.SetMemory``), updated.
        sv_tol: Absolute singular-value cutoff.
        fix: Widening of the rows in force (relative to ``1 + |bound|``).
        wide: Widening of their check bounds.
        steps: Corrections of a stored set.
        regularize: Run the final ``min |x|^2`` step.
    """
    n = A.shape[1]
    p = starts.shape[0] - 1
    # Flags and counts passed on as run-time values (a literal constant would make numba
    # compile one more specialisation of every kernel below per call site).
    yes = p >= 0
    no = p < 0
    one = max(p, 1) // max(p, 1)
    info[0] = NOT_STARTED
    for i in range(HA.shape[0]):
        if hlo[i] == hup[i]:
            return
    x0 = np.zeros(n)
    Zt = np.zeros((n, n))
    for i in range(n):
        Zt[i, i] = 1.0
    eye = True
    origin = True
    # the hard rows: held at their own bounds, checked to HARD_TOLERANCE
    k = _push(C, LU, chk, p - p, HA, hlo, hup, 0.0 * fix, HARD_TOLERANCE + 0.0 * fix)
    feasible = True
    for i in range(k):
        if LU[i, 0] > 0.0 or LU[i, 1] < 0.0:
            feasible = False
    closed = 0
    empty_rs = _row_space(np.zeros((0, 0)), sv_tol)
    empty2 = np.zeros((0, n))
    empty1 = np.zeros(0)
    status = DONE
    stop = p
    for j in range(p + 1):
        r = Zt.shape[0]
        if j == p:
            if not regularize or r == 0:
                break
            Zt, k, closed_now = _close_slabs(C, LU, chk, k, x0, Zt, sv_tol)
            r = Zt.shape[0]
            if r == 0:
                break
            target = np.empty(r)  # min |x0 + Z y|^2: y = -Z^T x0
            for i in range(r):
                target[i] = -_dot(x0, Zt[i])
            if k == 0:
                x0 = _combine(x0, Zt, target)
                origin = False
                break
            ok, x_new, _, g, lam = _fast_level(
                mem, j, C[:k], LU[:k], chk[0, :k], chk[1, :k], x0, no, empty2, target,
                yes, no, empty_rs, no, empty2, np.zeros((2, 0)), empty1, empty1, empty1,
                empty1, Zt, no, Zt, sv_tol, steps, one,
            )  # fmt: skip
            if not ok:
                status = STOPPED
                stop = j
                break
            closed += 1
            x0 = x_new
            origin = False
            break
        a = starts[j]
        b = starts[j + 1]
        m = b - a
        if m == 0 or r == 0:
            continue
        Zt, k, closed_now = _close_slabs(C, LU, chk, k, x0, Zt, sv_tol)
        if closed_now:
            eye = False
            r = Zt.shape[0]
            if r == 0:
                continue
        n_in = 0
        for i in range(a, b):
            if lo[i] != up[i]:
                n_in += 1
        if n_in == 0:
            # ---------------------------------------------- equality level
            A_l = A[a:b]
            M = A_l.copy() if eye else _rows_times_basis(A_l, Zt)
            rhs = lo[a:b].copy()
            if not origin:
                rhs -= _matvec(A_l, x0)
            rs = _row_space(M, sv_tol)
            rank = rs[1]
            has_rot = rank != r
            Zrt = _rs_rotate(rs, Zt) if has_rot else Zt
            if k == 0:
                x_new = _combine(x0, Zt, _rs_lstsq(rs, rhs, r))
                g = np.zeros(4, dtype=np.int64)
                lam = empty1
            else:
                ok, x_new, _, g, lam = _fast_level(
                    mem, j, C[:k], LU[:k], chk[0, :k], chk[1, :k], x0, yes, M, rhs, no,
                    yes, rs, no, empty2, np.zeros((2, 0)), empty1, empty1, empty1, empty1,
                    Zt, has_rot, Zrt, sv_tol, steps, one,
                )  # fmt: skip
                if not ok:
                    status = STOPPED
                    stop = j
                    break
                closed += 1
            x0 = x_new
            origin = False
            feasible = True
            if not has_rot:
                Zt = np.zeros((0, n))
            else:
                Zt, k, _ = _fix_binding(
                    C, LU, chk, k, Zrt[rank:].copy(), g, lam, no, empty2, empty1, sv_tol
                )
            eye = False
            continue
        # -------------------------------------------------- inequality level
        n_eq = m - n_in
        A_I = np.empty((n_in, n))
        l_I = np.empty(n_in)
        u_I = np.empty(n_in)
        A_E = np.empty((n_eq, n))
        b_E = np.empty(n_eq)
        qi = 0
        qe = 0
        for i in range(a, b):
            if lo[i] != up[i]:
                A_I[qi] = A[i]
                l_I[qi] = lo[i]
                u_I[qi] = up[i]
                qi += 1
            else:
                A_E[qe] = A[i]
                b_E[qe] = lo[i]
                qe += 1
        ax0 = _matvec(A_I, x0)
        met = True
        for i in range(n_in):
            if ax0[i] < l_I[i] or ax0[i] > u_I[i]:
                met = False
        mixed = n_eq > 0
        rs = empty_rs
        M = empty2
        rhs = empty1
        if mixed:
            M = _rows_times_basis(A_E, Zt)
            rhs = b_E - _matvec(A_E, x0)
            rs = _row_space(M, sv_tol)
            for i in range(n_eq):
                if not abs(rhs[i]) <= fix:
                    met = False
        g = np.zeros(4, dtype=np.int64)
        lam = empty1
        if met:
            x_new = x0
            ax = ax0
            bl = l_I.copy()
            bu = u_I.copy()
        else:
            shifted = np.empty((2, n_in))
            l_nar = np.empty(n_in)
            l_wid = np.empty(n_in)
            u_nar = np.empty(n_in)
            u_wid = np.empty(n_in)
            for i in range(n_in):
                shifted[0, i] = l_I[i] - ax0[i]
                shifted[1, i] = u_I[i] - ax0[i]
                sl = (min(abs(l_I[i]), 1e300) + 1.0) * PRIMAL_TOLERANCE
                su = (min(abs(u_I[i]), 1e300) + 1.0) * PRIMAL_TOLERANCE
                l_nar[i] = l_I[i] - sl
                l_wid[i] = l_I[i] + sl
                u_nar[i] = u_I[i] - su
                u_wid[i] = u_I[i] + su
            ok, x_new, ax, g, lam = _fast_level(
                mem, j, C[:k], LU[:k], chk[0, :k], chk[1, :k], x0, mixed, M, rhs, no, mixed,
                rs, yes, A_I, shifted, l_nar, l_wid, u_nar, u_wid, Zt, no, Zt, sv_tol, steps,
                one,
            )  # fmt: skip
            if not ok:
                status = STOPPED
                stop = j
                break
            closed += 1
            feasible = True
            bl = np.minimum(l_I, ax)
            bu = np.maximum(u_I, ax)
        if mixed:
            rank = rs[1]
            Zt = _rs_rotate(rs, Zt)[rank:].copy()
            eye = False
        s = g[0] + g[1]
        nv = g[2] + g[3]
        violation = np.zeros(nv)
        for q in range(nv):
            i = g[4 + s + q]
            violation[q] = max(max(l_I[i] - ax[i], ax[i] - u_I[i]), 0.0)
        Zt_new, k, fixed = _fix_binding(C, LU, chk, k, Zt, g, lam, yes, A_I, violation, sv_tol)
        if Zt_new.shape[0] != Zt.shape[0]:
            eye = False
        Zt = Zt_new
        if fixed.shape[0]:
            free = np.ones(n_in, dtype=np.bool_)
            for q in range(fixed.shape[0]):
                free[fixed[q]] = False
            k = _push(C, LU, chk, k, A_I[free], bl[free], bu[free], fix, wide)
        else:
            k = _push(C, LU, chk, k, A_I, bl, bu, fix, wide)
        if not met:
            origin = False
        x0 = x_new
    for i in range(n):
        x_out[i] = x0[i]
    r = Zt.shape[0]
    for i in range(r):
        Zt_out[i] = Zt[i]
    info[0] = status
    info[1] = stop
    info[2] = r
    info[3] = k
    info[4] = 1 if feasible else 0
    info[5] = closed
    info[6] = 1 if origin else 0
    if status != DONE:
        return
    # violations of every level and the largest violation of a hard row
    ax = _matvec(A, x0)
    for j in range(p):
        acc = 0.0
        for i in range(starts[j], starts[j + 1]):
            v = ax[i]
            e = max(max(lo[i] - v, v - up[i]), 0.0)
            acc += e * e
        violations[j] = math.sqrt(acc)
    worst = 0.0
    hx = _matvec(HA, x0)
    for i in range(HA.shape[0]):
        v = hx[i]
        worst = max(worst, max(hlo[i] - v, v - hup[i]))
    hard_out[0] = worst
