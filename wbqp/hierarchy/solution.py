"""The result of a hierarchy solve."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

SOLVED = "solved"
"""Every QP of the cascade was solved on the first attempt."""
SOLVED_AFTER_RETRY = "solved_after_retry"
"""At least one QP failed warm-started and was solved on a cold retry."""
SOLVED_BY_FALLBACK = "solved_by_fallback"
"""At least one QP failed twice with the primary backend and was solved by the fallback."""


@dataclass(frozen=True)
class Solution:
    """Solution of a strict hierarchy ``min lex (||v_1||^2, ..., ||v_p||^2), then |x|^2``.

    Attributes:
        x: The solution, shape ``(n,)``; always finite.
        violations: Per-level violation norm ``||v_k(x)||_2`` in the order of the levels.
        met: Per-level flag ``violations[k] <= met_tolerance``.
        constraint_violation: Largest violation of a hard constraint row (``>= 0``).
        status: :data:`SOLVED`, :data:`SOLVED_AFTER_RETRY` or :data:`SOLVED_BY_FALLBACK`.
        iterations: Total QP iterations over the cascade (0 when every level took a
            closed-form path).
        solve_time: Wall time of the solve in seconds (``time.perf_counter``).
        backend: The backend asked for.
        backends_used: Backends that produced at least one level's result (the primary one,
            plus the fallback when it was needed).
        retried: A QP was retried cold after a failure or a suspicious status.
        fallback: A QP was solved by the fallback backend.
        qp_solves: Number of QPs solved (closed-form levels do not count).
        closed_form_solves: Levels solved in closed form on an active set that passed the
            KKT check, without a QP (levels met at their starting point do not count).
        level_names: Names of the levels (empty strings when unnamed).
        events: Human-readable notes on retries and fallbacks.
    """

    x: FloatArray
    violations: FloatArray
    met: NDArray[np.bool_]
    constraint_violation: float
    status: str
    iterations: int
    solve_time: float
    backend: str
    backends_used: tuple[str, ...]
    retried: bool
    fallback: bool
    qp_solves: int
    level_names: tuple[str, ...] = ()
    events: tuple[str, ...] = field(default=())
    closed_form_solves: int = 0

    @property
    def all_met(self) -> bool:
        """True when every level's violation is below the tolerance."""
        return bool(np.all(self.met))

    def __repr__(self) -> str:
        viol = ", ".join(f"{v:.3g}" for v in self.violations)
        return (
            f"Solution(status={self.status!r}, backend={self.backend!r}, "
            f"violations=[{viol}], iterations={self.iterations}, "
            f"solve_time={self.solve_time * 1e3:.3f} ms)"
        )
