"""Two LAPACK routines called directly, for the small systems of the plant's and stage 2's tick.

``numpy.linalg.svd`` and ``numpy.linalg.solve`` run LAPACK's ``dgesdd`` and ``dgesv`` behind
a wrapper (a workspace query, the gufunc machinery, error state) that costs more than the
arithmetic on a 6 x 4 or 17 x 17 matrix: measured in the PyBullet exchange's loop, 49 and 34
us per call, 26 and 18 us through SciPy's own bindings of the same routines. The results
were the same bits on every call of that loop and on 20000 random matrices
(tests/test_lapack.py compares them on every run). A routine that reports a failure is asked
again through numpy, which raises its usual ``LinAlgError``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from ._validate import FloatArray


def singular_values_and_rows(matrix: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``np.linalg.svd(matrix, full_matrices=False)[1:]``: ``(sigma, V^T)`` by ``dgesdd``."""
    _, sigma, vt, info = lapack.dgesdd(matrix, compute_uv=1, full_matrices=0)
    if info != 0:
        _, sigma, vt = np.linalg.svd(matrix, full_matrices=False)
    return sigma, vt


def solve(matrix: FloatArray, rhs: FloatArray) -> FloatArray:
    """``np.linalg.solve(matrix, rhs)`` for a square ``matrix`` and a vector ``rhs``, by ``dgesv``.

    Raises:
        numpy.linalg.LinAlgError: if ``matrix`` is singular (as numpy does).
    """
    _, _, x, info = lapack.dgesv(matrix, rhs)
    if info != 0:
        x = np.linalg.solve(matrix, rhs)
    return np.asarray(x, dtype=np.float64)
