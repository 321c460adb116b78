import numpy as np
import pytest

from wbqp.errors import InvalidInput
from wbqp.hierarchy import AugmentedProjection, SecondaryTask


def _setup(rng, n=9):
    J = rng.standard_normal((3, n))
    rhs = rng.standard_normal(3)
    tasks = [
        SecondaryTask(rng.standard_normal((2, n)), rng.standard_normal(2), K=2.0, rho=0.7),
        SecondaryTask(rng.standard_normal((3, n)), rng.standard_normal(3), K=[1.0, 2.0, 3.0]),
        SecondaryTask(rng.standard_normal((2, n)), rng.standard_normal(2), K=np.eye(2) * 0.5),
    ]
    grad = rng.standard_normal(n)
    return J, rhs, tasks, grad


@pytest.mark.parametrize("variant", ["paper", "successive"])
@pytest.mark.parametrize("seed", range(3))
def test_main_task_is_met_exactly_and_terms_lie_in_augmented_null_spaces(variant, seed):
    rng = np.random.default_rng(seed)
    J, rhs, tasks, grad = _setup(rng)
    law = AugmentedProjection(variant=variant)
    result = law.compute(J, rhs, tasks, gradient=grad, k_grad=0.8)
    np.testing.assert_allclose(J @ result.x, rhs, atol=1e-10)
    augmented = J
    for task, term in zip(tasks, result.secondary_terms):
        np.testing.assert_allclose(augmented @ term, 0.0, atol=1e-10)
        assert np.linalg.norm(term) > 1e-3  # not trivially zero
        augmented = np.vstack([augmented, task.J])
    np.testing.assert_allclose(augmented @ result.gradient_term, 0.0, atol=1e-10)
    total = result.main_term + sum(result.secondary_terms) + result.gradient_term
    np.testing.assert_allclose(result.x, total, atol=1e-12)


def test_paper_variant_is_eq_14_literally():
    rng = np.random.default_rng(7)
    J, rhs, tasks, grad = _setup(rng)
    result = AugmentedProjection(variant="paper").compute(J, rhs, tasks, grad, k_grad=0.5)
    n = J.shape[1]

    def N(A):
        return np.eye(n) - np.linalg.pinv(A) @ A

    K = [2.0 * np.eye(2), np.diag([1.0, 2.0, 3.0]), 0.5 * np.eye(2)]
    expected = np.linalg.pinv(J) @ rhs
    augmented = J
    for task, K_h in zip(tasks, K):
        expected += N(augmented) @ np.linalg.pinv(task.J) @ (task.rho * K_h @ task.e)
        augmented = np.vstack([augmented, task.J])
    expected -= 0.5 * N(augmented) @ grad
    np.testing.assert_allclose(result.x, expected, atol=1e-10)


def test_successive_variant_tracks_compatible_tasks_exactly_but_paper_does_not():
    rng = np.random.default_rng(11)
    n = 9
    J, rhs = rng.standard_normal((3, n)), rng.standard_normal(3)
    J1, e1 = rng.standard_normal((2, n)), rng.standard_normal(2)
    tasks = [SecondaryTask(J1, e1, K=1.0)]
    succ = AugmentedProjection("successive").compute(J, rhs, tasks)
    paper = AugmentedProjection("paper").compute(J, rhs, tasks)
    # 3 + 2 independent rows in 9 dims: both tasks are compatible.
    np.testing.assert_allclose(J1 @ succ.x, e1, atol=1e-10)
    assert np.linalg.norm(J1 @ paper.x - e1) > 1e-3  # eq. 14 is not priority-consistent


def test_variants_coincide_for_orthogonal_task_row_spaces():
    n = 6
    J = np.eye(n)[:2]
    tasks = [SecondaryTask(np.eye(n)[2:4], np.array([1.0, -2.0]), K=3.0)]
    a = AugmentedProjection("paper").compute(J, np.array([1.0, 2.0]), tasks)
    b = AugmentedProjection("successive").compute(J, np.array([1.0, 2.0]), tasks)
    np.testing.assert_allclose(a.x, b.x, atol=1e-12)


def test_rho_zero_removes_the_task_and_rho_scales_it():
    rng = np.random.default_rng(2)
    J, rhs, tasks, _ = _setup(rng)
    law = AugmentedProjection()
    base = law.compute(J, rhs, [SecondaryTask(tasks[0].J, tasks[0].e, 2.0, 1.0)])
    half = law.compute(J, rhs, [SecondaryTask(tasks[0].J, tasks[0].e, 2.0, 0.5)])
    off = law.compute(J, rhs, [SecondaryTask(tasks[0].J, tasks[0].e, 2.0, 0.0)])
    np.testing.assert_allclose(half.secondary_terms[0], 0.5 * base.secondary_terms[0])
    np.testing.assert_allclose(off.x, off.main_term)


def test_damped_thresholded_pseudo_inverse():
    law = AugmentedProjection(damping=0.1, sv_threshold=1e-3)
    A = np.diag([2.0, 1e-4, 0.5])
    P = law.pinv(A)
    np.testing.assert_allclose(np.diag(P), [2.0 / 4.01, 0.0, 0.5 / 0.26])
    N = law.null_projector(A)
    np.testing.assert_allclose(N, np.diag([0.0, 1.0, 0.0]), atol=1e-12)
    np.testing.assert_allclose(N @ N, N, atol=1e-12)


def test_rank_deficient_main_task_keeps_a_bounded_command():
    law = AugmentedProjection(sv_threshold=1e-6)
    J = np.array([[1.0, 0.0, 0.0], [1.0, 1e-9, 0.0]])
    result = law.compute(J, np.array([1.0, 1.0]))
    assert np.linalg.norm(result.x) < 2.0


def test_bad_inputs():
    with pytest.raises(InvalidInput):
        AugmentedProjection(variant="nope")
    law = AugmentedProjection()
    with pytest.raises(InvalidInput):
        law.compute(np.eye(3), np.ones(2))
    with pytest.raises(InvalidInput):
        law.compute(np.eye(3), np.ones(3), [SecondaryTask(np.eye(2), np.ones(2))])
    with pytest.raises(InvalidInput):
        law.compute(np.eye(3), np.ones(3), [SecondaryTask(np.eye(3), np.ones(3), K=np.ones(2))])
