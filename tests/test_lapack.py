"""The direct LAPACK calls give numpy's results bit for bit, and numpy's errors."""

import numpy as np
import pytest

from wbqp._lapack import singular_values_and_rows, solve


def test_singular_values_and_rows_are_numpys_bit_for_bit():
    rng = np.random.default_rng(0)
    for trial in range(3000):
        k = int(rng.integers(1, 5))
        rows = rng.normal(size=(k, 6))
        if trial % 3 == 0:
            rows[-1] = rows[0]  # rank deficient
        matrix = rows.T  # a transposed view, as stage 2 builds it
        sigma, vt = singular_values_and_rows(matrix)
        _, expected_sigma, expected_vt = np.linalg.svd(matrix, full_matrices=False)
        assert sigma.tobytes() == expected_sigma.tobytes()
        assert vt.tobytes() == expected_vt.tobytes() and vt.shape == expected_vt.shape


def test_solve_is_numpys_bit_for_bit_and_refuses_a_singular_matrix():
    rng = np.random.default_rng(1)
    for size in (1, 3, 17, 20):
        for _ in range(200):
            matrix = rng.normal(size=(size, size)) + size * np.eye(size)
            rhs = rng.normal(size=size)
            assert solve(matrix, rhs).tobytes() == np.linalg.solve(matrix, rhs).tobytes()
    with pytest.raises(np.linalg.LinAlgError, match="Singular"):
        solve(np.zeros((3, 3)), np.ones(3))
