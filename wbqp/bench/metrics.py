r"""What the report measures, and how.

* **Success**: the solver returned a finite ``x`` (no exception, no failure flag).
* **Feasible**: success and every hard row met to :data:`FEASIBILITY_TOLERANCE`.
* **Per-level optimality gap** of level ``k`` on one problem, against the reference
  (DAQP's native hierarchy, exact through residual variables):

  .. math:: g_k = \frac{v_k - v_k^{ref}}{\max(1, v_k^{ref})},

  ``v_k = |v_k(x)|_2`` the level's violation norm at the solver's ``x``. ``g_k > 0`` is
  excess violation (absolute below 1, relative above). The comparison is lexicographic, as
  the hierarchy is: the first level with ``|g_k| > DECIDING_TOLERANCE`` (above round-off)
  decides a problem, and
  the levels below it are not compared there (a solver that meets a level better than the
  reference, e.g. where the reference's own tolerance leaves a near-singular level
  ``1e-5`` above its optimum, may then leave more to the next level: that is not a gap).
  The table shows, per level, the worst ``max(0, g_k)`` over the problems where both solved
  and the level was compared; *exact* is the share of problems with every compared
  ``g_k <= GAP_TOLERANCE``; *better* the share decided in the solver's favour.
  A gap below a level where the *reference* was worse, by more than round-off
  (``g_j < -ROUND_OFF``) but less than the deciding tolerance, was bought by the reference
  with that higher level: the *unbought* gap of level ``k`` is the worst over the problems
  where the reference met every level above ``k`` at least as well (to ``ROUND_OFF``).
* **Solve time**: median, p95, p99, and the shifted geometric mean
  ``exp(mean(log(t_i + s))) - s`` with ``s = 10 us`` (as qpbenchmark, whose shift keeps
  tiny times from dominating the mean); *ratio* is the median over the reference's median,
  measured in the same run with solvers interleaved problem by problem.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .adapter import hard_violation
from .sets import BenchProblem

FloatArray = NDArray[np.float64]
SHIFT_US = 10.0
"""Shift of the shifted geometric mean (microseconds)."""
FEASIBILITY_TOLERANCE = 1e-6
"""A hard row counts as met when violated by at most this."""
GAP_TOLERANCE = 1e-6
"""A level counts as solved exactly when its gap is at most this."""
DECIDING_TOLERANCE = 1e-10
"""The first level whose gap exceeds this in magnitude decides a problem lexicographically."""
ROUND_OFF = 1e-13
"""A level where the reference is worse by more than this (``g_j < -ROUND_OFF``) has paid for
the levels below it (see the unbought gap in the module doc)."""


def time_stats(seconds: Sequence[float] | FloatArray) -> dict[str, float]:
    """Median, p95, p99, mean and shifted geometric mean of times, in microseconds."""
    t = np.asarray(seconds, dtype=np.float64) * 1e6
    if t.size == 0:
        return {k: math.nan for k in ("median_us", "p95_us", "p99_us", "mean_us", "sgm_us")}
    return {
        "median_us": float(np.median(t)),
        "p95_us": float(np.percentile(t, 95)),
        "p99_us": float(np.percentile(t, 99)),
        "mean_us": float(np.mean(t)),
        "sgm_us": shifted_geometric_mean(t),
    }


def shifted_geometric_mean(values: FloatArray, shift: float = SHIFT_US) -> float:
    """``exp(mean(log(v + shift))) - shift``."""
    return float(np.exp(np.mean(np.log(np.asarray(values) + shift))) - shift)


def level_violations(problem: BenchProblem, x: FloatArray, columns: int) -> FloatArray:
    """Violation norm of each level in its column (NaN where the problem has no such level)."""
    out = np.full(columns, np.nan)
    for level, column in zip(problem.levels, problem.columns):
        out[column] = level.violation_norm(x)
    return out


@dataclass
class Tally:
    """Everything one solver produced on one test set.

    Attributes:
        name: The solver's name.
        columns: Number of level columns of the set.
        times: Seconds per solve, in problem order (failures included).
        violations: Per problem, the level violations (NaN rows for failures/skips).
        hard: Per problem, the worst hard-row violation (NaN for failures/skips).
        statuses: Count of each status.
        attempted: Problems attempted (the solver applied to them).
    """

    name: str
    columns: int
    times: list[float] = field(default_factory=list)
    violations: list[FloatArray] = field(default_factory=list)
    hard: list[float] = field(default_factory=list)
    statuses: Counter[str] = field(default_factory=Counter)
    attempted: int = 0

    def add(self, problem: BenchProblem, x: FloatArray | None, seconds: float, status: str) -> None:
        """Record one solve."""
        self.attempted += 1
        self.times.append(seconds)
        self.statuses[status] += 1
        if x is None or not np.all(np.isfinite(x)):
            self.violations.append(np.full(self.columns, np.nan))
            self.hard.append(math.nan)
            return
        self.violations.append(level_violations(problem, x, self.columns))
        self.hard.append(hard_violation(problem.constraints, x))

    def skip(self) -> None:
        """Record a problem the solver does not apply to."""
        self.times.append(math.nan)
        self.violations.append(np.full(self.columns, np.nan))
        self.hard.append(math.nan)

    def summary(self, reference: Tally | None, warmup: int) -> dict[str, Any]:
        """The table row: success, feasibility, gaps, hard violation, time statistics."""
        hard = np.array(self.hard)
        solved = np.isfinite(hard)
        times = [t for t in self.times[warmup:] if np.isfinite(t)]
        row: dict[str, Any] = {
            "problems": self.attempted,
            "success_rate": float(solved.sum() / self.attempted) if self.attempted else math.nan,
            "feasible_rate": (
                float((hard[solved] <= FEASIBILITY_TOLERANCE).sum() / self.attempted)
                if self.attempted
                else math.nan
            ),
            "worst_hard_violation": float(hard[solved].max()) if solved.any() else math.nan,
            **time_stats(times),
            "statuses": dict(self.statuses),
        }
        if reference is not None:
            row.update(gaps(np.array(self.violations), np.array(reference.violations)))
        return row


def gaps(violations: FloatArray, reference: FloatArray) -> dict[str, Any]:
    """Worst per-level gap and the share of exactly solved problems (see the module doc).

    Args:
        violations: ``(problems, columns)`` level violations of a solver (NaN: none).
        reference: The same for the reference.
    """
    with np.errstate(invalid="ignore"):
        g = (violations - reference) / np.maximum(1.0, reference)
    compared = np.isfinite(violations).any(axis=1) & np.isfinite(reference).any(axis=1)
    if not compared.any():
        return {
            "gap_per_level": [math.nan] * violations.shape[1],
            "unbought_gap_per_level": [math.nan] * violations.shape[1],
            "exact_rate": math.nan,
            "better_rate": math.nan,
        }
    g = g[compared]
    # lexicographic: after the first level with |g| > tolerance, the levels are not compared
    deciding = np.where(np.isfinite(g), np.abs(g) > DECIDING_TOLERANCE, False)
    decided_above = np.cumsum(deciding, axis=1) - deciding > 0
    g = np.where(decided_above, np.nan, g)
    first = np.argmax(deciding, axis=1)
    decided = deciding.any(axis=1)
    better = decided & (g[np.arange(g.shape[0]), first] < 0.0)
    excess = np.where(np.isfinite(g), np.maximum(g, 0.0), np.nan)
    worst = [float(np.nanmax(col)) if np.isfinite(col).any() else math.nan for col in excess.T]
    exact = np.all(np.where(np.isfinite(excess), excess <= GAP_TOLERANCE, True), axis=1)
    paid = np.where(np.isfinite(g), g < -ROUND_OFF, False)
    bought = np.cumsum(paid, axis=1) - paid > 0  # the reference paid at a level above
    unbought = np.where(bought, np.nan, excess)
    return {
        "gap_per_level": worst,
        "unbought_gap_per_level": [
            float(np.nanmax(col)) if np.isfinite(col).any() else math.nan for col in unbought.T
        ],
        "exact_rate": float(exact.mean()),
        "better_rate": float(better.mean()),
        "compared": int(compared.sum()),
    }
