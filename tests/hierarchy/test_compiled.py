"""The compiled path (numba kernels) against the pure-Python reference.

The kernel of the dual active-set search must propose the sets the reference search
proposes (same steps, same ties), and the whole cascade must give the same ``x`` with
either path on the random, real and ik benchmark sets (to 1e-12; bit for bit where the
proposals agree, which is everywhere on these sets).
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.errors import InvalidInput
from wbqp.hierarchy import HierarchySolver, compiled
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


def _compare(problems: list, monkeypatch: pytest.MonkeyPatch) -> tuple[float, int, int]:
    """Solve in stream order with both paths; worst |dx|, bitwise-equal count, kernel calls."""
    calls = []
    original = compiled.find_active_set

    def counting(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(compiled, "find_active_set", counting)
    pure, fast = HierarchySolver(compiled=False), HierarchySolver(compiled=True)
    worst, same = 0.0, 0
    for levels, hard in problems:
        a = pure.solve(levels, hard).x
        b = fast.solve(levels, hard).x
        worst = max(worst, float(np.abs(a - b).max()))
        same += a.tobytes() == b.tobytes()
    return worst, same, len(calls)


def test_both_paths_agree_on_the_random_set(monkeypatch: pytest.MonkeyPatch) -> None:
    from wbqp.bench.sets import random_set

    problems = [(p.levels, p.constraints) for p in random_set(22, 40, 0).problems]
    problems += [(p.levels, p.constraints) for p in random_set(40, 10, 0, seed=3).problems]
    worst, same, _ = _compare(problems, monkeypatch)
    assert worst <= 1e-12
    assert same == len(problems)


def test_both_paths_agree_on_the_real_set(monkeypatch: pytest.MonkeyPatch) -> None:
    from wbqp.bench.sets import capture_real_set

    captured = capture_real_set("object_exchange", None, 1, 120)
    problems = [(p.levels, p.constraints) for p in captured.problems]
    assert len({p.phase for p in captured.problems}) >= 3  # every part of the exchange
    worst, same, _ = _compare(problems, monkeypatch)
    assert worst <= 1e-12
    assert same == len(problems)


def test_both_paths_agree_on_the_ik_set_with_conflicts(monkeypatch: pytest.MonkeyPatch) -> None:
    from wbqp.bench.ik_set import capture_ik_set
    from wbqp.model.erd import installed_urdfs

    if "alex_psyonic_hands" not in installed_urdfs():
        pytest.skip("needs example-robot-data's alex_psyonic_hands")
    captured = capture_ik_set(240, 0)  # the level-2 target leaves reach from tick 180 on
    problems = [(p.levels, p.constraints) for p in captured.problems]
    worst, same, calls = _compare(problems, monkeypatch)
    assert calls >= len(problems) // 2  # the compiled search did run
    assert worst <= 1e-12
    assert same == len(problems)
