"""The compiled path (numba kernels) against the pure-Python reference.

The kernel of the dual active-set search must propose the sets the reference search
proposes (same steps, same ties), and the compiled cascade (:func:`.kernels.cascade_kernel`)
must take the pure path's decisions (the same closed forms, the same QPs) and give its ``x``
to round-off: to 1e-12 on the random and real benchmark sets; on the ik set, as closely as a
one-ulp change of the inputs moves the pure path itself (its factorisations are its own
loops, not LAPACK's, so not bit for bit).
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.bench.sets import TestSet
from wbqp.errors import InvalidInput
from wbqp.hierarchy import HierarchySolver, Level, cascade, compiled, kernels, search
from wbqp.hierarchy.active_set import ActiveSet
from wbqp.hierarchy.fast import InForce
from wbqp.hierarchy.search import find_active_set

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="needs numba")


def _in_force(rng: np.random.Generator, k: int, n: int, inside: np.ndarray) -> InForce:
    """``k`` rows in force, met at the point ``inside`` (a feasible level)."""
    C = rng.standard_normal((k, n))
    width = rng.uniform(0.05, 1.0, k)
    centre = C.dot(inside) + rng.uniform(-0.5, 0.5, k) * width
    LU = np.column_stack((centre - width, centre + width))
    # some one-sided rows
    LU[rng.random(k) < 0.2, 0] = -np.inf
    LU[rng.random(k) < 0.2, 1] = np.inf
    scale = 1e-10 * (1.0 + np.minimum(np.abs(LU), 1e300))
    return InForce(C, LU, np.ascontiguousarray(LU[:, 0] - scale[:, 0]), LU[:, 1] + scale[:, 1])


def _same(a: ActiveSet | None, b: ActiveSet | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    level_rows = a.below.size or a.above.size or b.below.size or b.above.size
    pairs = ((a.lower, b.lower), (a.upper, b.upper))
    return not level_rows and all(np.array_equal(p, q) for p, q in pairs)


def _search_case(seed: int) -> tuple:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 30))
    k = int(rng.integers(1, 2 * n))
    r = int(rng.integers(1, n + 1))
    Z = np.linalg.qr(rng.standard_normal((n, r)))[0]
    x0 = rng.standard_normal(n) * 0.1
    rows = _in_force(rng, k, n, x0 + Z.dot(rng.standard_normal(r) * 0.1))
    cx0 = rows.C.dot(x0)
    m = int(rng.integers(1, n))
    M = rng.standard_normal((m, r)) if seed % 3 else None  # None: the identity cost
    rhs = rng.standard_normal(m if M is not None else r) * 10.0  # far outside the rows
    held = rng.choice(k, size=min(k, max(1, r // 2)), replace=False)
    warm = ActiveSet(np.sort(held[: held.size // 2]), np.sort(held[held.size // 2 :]))
    return rows, cx0, M, rhs, Z, warm, 3 * min(k, r) + 16


def test_kernel_proposes_the_reference_set() -> None:
    holding = given_up = 0
    for seed in range(40):
        rows, cx0, M, rhs, Z, warm_set, budget = _search_case(seed)
        for warm in (None, warm_set):
            for steps in (budget, 3):  # a tight budget: both must give up at the same step
                ref = find_active_set(rows, cx0, M, rhs, Z, warm, steps)
                got = compiled.find_active_set(rows, cx0, M, rhs, Z, warm, steps)
                assert _same(ref, got), (seed, warm, steps, ref, got)
                holding += got is not None and got.size > 0
                given_up += got is None
    # Not a vacuous comparison: most searches end holding rows, some give up (budget 3).
    assert holding >= 60 and given_up >= 10


def test_kernel_constants_are_the_pure_paths() -> None:
    from wbqp.hierarchy import active_set, fast, linalg

    assert kernels.PRIMAL_TOLERANCE == active_set.PRIMAL_TOLERANCE
    assert kernels.DUAL_TOLERANCE == active_set.DUAL_TOLERANCE
    assert kernels.DEGENERATE == fast._DEGENERATE
    assert kernels.CLEAR == fast._CLEAR
    assert kernels.SAFE == fast._SAFE
    assert kernels.K_REGULAR == fast._K_REGULAR
    assert kernels.AMBIGUITY == linalg._AMBIGUITY
    assert kernels.CONSTANT_ROW == cascade.CONSTANT_ROW
    assert kernels.BINDING_TOLERANCE == cascade.BINDING_TOLERANCE
    assert kernels.HARD_TOLERANCE == cascade.HARD_TOLERANCE
    assert kernels.EXACT_FLOOR == cascade.EXACT_FLOOR
    assert kernels.EXACT_RANK == cascade.EXACT_RANK
    assert kernels.EXACT_LIMIT == cascade.EXACT_LIMIT
    assert kernels.SEARCH_REGULARIZATION == search.REGULARIZATION
    assert kernels.DEPENDENT == search._DEPENDENT


def test_switch_and_its_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("WBQP_COMPILED", raising=False)
    assert HierarchySolver().compiled is True  # default: on when numba is installed
    monkeypatch.setenv("WBQP_COMPILED", "0")
    assert HierarchySolver().compiled is False  # unless switched off
    assert HierarchySolver(compiled=True).compiled is True
    assert HierarchySolver(compiled=False).compiled is False
    with pytest.raises(InvalidInput, match="compiled"):
        HierarchySolver(compiled="yes")  # type: ignore[arg-type]
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    with pytest.raises(InvalidInput, match="numba"):
        HierarchySolver(compiled=True)
    assert HierarchySolver(compiled=False).compiled is False
    assert compiled.warm_up() == 0.0  # already compiled or loaded in this process


def _compare(problems: list, monkeypatch: pytest.MonkeyPatch) -> dict:
    """Solve in stream order with both paths: the worst differences, and what both did.

    Both paths must take the same decisions (the same number of closed-form levels and of
    QPs on every problem); returns the worst ``|dx|``, the worst difference of a level's
    violation (relative to ``1 + v``), per problem ``|dx|``, the pure search's calls and
    the problems that went through a QP (the compiled cascade stopped and Python went on).
    """
    calls = []
    original = search.find_active_set

    def counting(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(cascade, "find_active_set", counting)
    pure, fast = HierarchySolver(compiled=False), HierarchySolver(compiled=True)
    assert fast._memory is not None and pure._memory is None
    dx, dv, qp = [], 0.0, 0
    for levels, hard in problems:
        a = pure.solve(levels, hard)
        b = fast.solve(levels, hard)
        assert (a.closed_form_solves, a.qp_solves) == (b.closed_form_solves, b.qp_solves)
        assert a.status == b.status and a.events == b.events
        dx.append(float(np.abs(a.x - b.x).max()))
        dv = max(dv, float((np.abs(a.violations - b.violations) / (1.0 + a.violations)).max()))
        dv = max(dv, abs(a.constraint_violation - b.constraint_violation))
        qp += b.qp_solves > 0
    return {"dx": max(dx), "dv": dv, "each": np.array(dx), "calls": len(calls), "qp": qp}


def test_both_paths_agree_on_the_random_set(monkeypatch: pytest.MonkeyPatch) -> None:
    from wbqp.bench.sets import random_set
    from wbqp.hierarchy.random_problems import HierarchyStream

    problems = [(p.levels, p.constraints) for p in random_set(22, 40, 0).problems]
    problems += [(p.levels, p.constraints) for p in random_set(40, 10, 0, seed=3).problems]
    # a stream whose levels take every closed form, and a QP now and then (the compiled
    # cascade stops before such a level and the Python path goes on with its state)
    stream = HierarchyStream(22, seed=2)
    problems += [(p.levels, p.constraints) for p in map(stream.problem, range(20))]
    got = _compare(problems, monkeypatch)
    assert got["dx"] <= 1e-12 and got["dv"] <= 1e-12
    assert got["qp"] >= 3


def test_both_paths_agree_on_the_real_set(
    monkeypatch: pytest.MonkeyPatch, real_set: TestSet
) -> None:
    problems = [(p.levels, p.constraints) for p in real_set.problems]
    assert len({p.phase for p in real_set.problems}) >= 3  # every part of the exchange
    got = _compare(problems, monkeypatch)
    assert got["dx"] <= 1e-12 and got["dv"] <= 1e-12


SAMPLES = 3
"""One-ulp changes of the ik set per tick (the response is the largest of them)."""


def _one_ulp(levels: tuple, rng: np.random.Generator) -> list:
    """The levels with every entry of their rows moved by about one unit in the last place."""
    return [
        Level(lv.A * (1.0 + 2.0**-52 * rng.standard_normal(lv.A.shape)), lv.lower, lv.upper)
        for lv in levels
    ]


def test_both_paths_agree_on_the_ik_set_with_conflicts(
    monkeypatch: pytest.MonkeyPatch, ik_set: TestSet
) -> None:
    """On the ik set the paths agree to round-off as amplified by the problem itself.

    Its level 2 is nearly singular (singular values down to ~1e-7 kept above the absolute
    cutoff): a round-off change of the inputs moves ``x`` by up to ~1e-8 on the pure path
    itself. The compiled factorisations are not LAPACK's, so the paths can agree only to
    that: their difference is measured against the pure path's own response to a one-ulp
    change of every row entry, on the same problems. One such change is a sample, not the
    response: at tick 177 (level 2 in conflict with the joint-rate bounds, the posture held
    at them) single changes move the pure path by 2e-10 to 8e-9, and the paths differ by
    3.4e-9 with the same decisions. The response of a tick is the largest of
    ``SAMPLES`` changes.
    """
    # ik_set: 240 ticks; the level-2 target leaves reach from tick 180 on
    problems = [(p.levels, p.constraints) for p in ik_set.problems]
    got = _compare(problems, monkeypatch)
    assert got["calls"] >= len(problems) // 2  # the search ran (pure path; same decisions)
    rng = np.random.default_rng(0)
    pure = HierarchySolver(compiled=False)
    moved = [HierarchySolver(compiled=False) for _ in range(SAMPLES)]
    response = np.empty(len(problems))
    for t, (levels, hard) in enumerate(problems):
        x = pure.solve(levels, hard).x
        response[t] = max(
            float(np.abs(x - solver.solve(_one_ulp(levels, rng), hard).x).max()) for solver in moved
        )
    # (measured: |dx| median 1.5e-12, largest 3.4e-9; the response 3.6e-12 and 7.3e-9)
    assert got["dx"] <= 5.0 * float(response.max())
    assert float(np.median(got["each"])) <= 3.0 * float(np.median(response)) + 1e-13
    assert got["dv"] <= 1e-8  # the levels' violations (1e-15 on levels 1 and 2)


def _edge_cases() -> list:
    rng = np.random.default_rng(7)
    n = 6
    A = rng.standard_normal((3, n))
    box = Level.box(n, -0.3, 0.3)
    eq = Level.equality(A, rng.standard_normal(3), name="task")
    lower_only = Level.inequality(rng.standard_normal((2, n)), lower=[1.0, 2.0], name="lower")
    mixed = Level(rng.standard_normal((3, n)), [0.5, -np.inf, -1.0], [0.5, 0.2, 1.0], name="mixed")
    empty = Level(np.zeros((0, n)), np.zeros(0), np.zeros(0), name="empty")
    posture = Level.equality(np.eye(n), rng.uniform(-1, 1, n), name="posture")
    hard_eq = Level(np.ones((1, n)), [0.1], [0.1], name="sum")
    free_row = Level(np.ones((1, n)), [-np.inf], [np.inf], name="free")
    return [
        ([eq, lower_only, posture], [box], {}),
        ([eq, empty, mixed, posture], [box, free_row], {}),
        ([eq, lower_only, posture], None, {}),  # no hard rows
        ([], [box], {}),  # hard rows only
        ([mixed, eq], [box], {"regularization": 0.0}),
        ([eq, mixed, posture], [box, hard_eq], {}),  # hard equality: the Python path
        ([eq, lower_only, mixed, posture], [box], {"warm_start": False}),
    ]


@pytest.mark.parametrize("case", range(len(_edge_cases())))
def test_both_paths_agree_on_edge_cases(case: int) -> None:
    """Empty levels, no hard rows, no levels, free rows, mixed levels, hard equalities."""
    levels, hard, options = _edge_cases()[case]
    pure = HierarchySolver(compiled=False, **options)
    fast = HierarchySolver(compiled=True, **options)
    for _ in range(3):  # warm: the stored sets are used from the second solve on
        a = pure.solve(levels, hard)
        b = fast.solve(levels, hard)
        np.testing.assert_allclose(b.x, a.x, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(b.violations, a.violations, rtol=0.0, atol=1e-12)
        assert b.constraint_violation <= a.constraint_violation + 1e-12
        assert (a.closed_form_solves, a.qp_solves) == (b.closed_form_solves, b.qp_solves)
        assert b.level_names == a.level_names
