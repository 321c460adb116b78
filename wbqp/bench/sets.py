"""The test sets: random hierarchies and the levels of a scenario at captured ticks.

A :class:`BenchProblem` is one hierarchy (levels in priority order, hard rows), with the
column of each level in its set's table (a scenario switches tasks on and off, so the
number of levels changes between phases) and, for a set captured from a scenario, the
inputs of the augmented projection at the same state.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..hierarchy import Level
from ..hierarchy.random_problems import HierarchyStream


@dataclass(frozen=True)
class BenchProblem:
    """One hierarchy of a test set.

    Attributes:
        levels: Levels, highest priority first.
        constraints: Hard rows.
        columns: For each level, its column in :attr:`TestSet.level_labels`.
        projection: ``stack.projection_inputs(grasp, state)`` at the same state (sets
            captured from a scenario), else ``None``.
        k_grad: Gain of the projection law's gradient term.
        phase: Phase of the scenario at the captured tick (``""`` for random problems).
        ik: The configuration and targets of an ``ik`` set tick (what pink solves from),
            else ``None``.
        status: The controller's status at the captured tick (``"solved"``, ``"held"``,
            ...; ``""`` for random and ``ik`` problems).
    """

    levels: tuple[Level, ...]
    constraints: tuple[Level, ...]
    columns: tuple[int, ...]
    projection: Any = None
    k_grad: float = 0.0
    phase: str = ""
    ik: Any = None
    status: str = ""

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.levels[0].n


@dataclass(frozen=True)
class TestSet:
    """Problems that share a table.

    Attributes:
        key: Short name (``"random-n22"``, ``"real"``).
        title: One-line title of the set's table.
        level_labels: Column labels of the per-level gaps.
        problems: The problems, in stream order (warm starts follow it).
        warmup: Leading problems left out of the time statistics.
        info: What the report says about the set (sizes, phases).
        extra: Further measurements copied into the set's results entry (a captured set:
            ``"level_sizes"``, ``"phase_sizes"``; a scenario set also ``"timing"``).
    """

    __test__ = False  # not a pytest class

    key: str
    title: str
    level_labels: tuple[str, ...]
    problems: tuple[BenchProblem, ...]
    warmup: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


def random_set(n: int, steps: int, warmup: int, seed: int = 0) -> TestSet:
    """The first ``steps`` ticks of a :class:`~wbqp.hierarchy.random_problems.HierarchyStream`.

    Args:
        n: Number of variables.
        steps: Number of problems (ticks of the stream).
        warmup: Leading ticks left out of the time statistics.
        seed: Seed of the stream.
    """
    stream = HierarchyStream(n, seed=seed)
    problems = []
    for k in range(steps):
        p = stream.problem(k)
        problems.append(BenchProblem(p.levels, p.constraints, tuple(range(len(p.levels)))))
    first = problems[0]
    labels = tuple(lv.name for lv in first.levels)
    rows = ", ".join(f"{lv.name} ({lv.m})" for lv in first.levels)
    return TestSet(
        key=f"random-n{n}",
        title=f"Random hierarchies, n = {n}: {steps} ticks of a drifting stream, hard box",
        level_labels=labels,
        problems=tuple(problems),
        warmup=warmup,
        info={"n": n, "steps": steps, "warmup": warmup, "levels": rows, "seed": seed},
    )


def group_label(names: tuple[str, ...]) -> str:
    """Short label of a priority group: ``manipulability`` for ``manipulability_tip_1, ...``."""
    if len(names) == 1:
        return names[0]
    return names[0].split("_")[0]


def level_sizes(problems: Sequence[BenchProblem], labels: Sequence[str]) -> list[dict[str, Any]]:
    """Columns and rows of each level column, and of the hard rows, over the problems.

    For each column of ``labels`` (and ``"hard rows"``: every constraint level together),
    over the problems that have it: ``"problems"`` (how many), and ``[min, max]`` of
    ``"columns"`` (variables ``n``), ``"rows"``, ``"equalities"`` (rows with ``lower ==
    upper``) and ``"inequalities"``. A column no problem has gives ``"problems": 0`` only.
    """
    sizes: list[list[tuple[int, int, int]]] = [[] for _ in range(len(labels) + 1)]
    for problem in problems:
        for level, column in zip(problem.levels, problem.columns):
            sizes[column].append((level.n, level.m, int(level.is_equality.sum())))
        hard_eq = sum(int(h.is_equality.sum()) for h in problem.constraints)
        sizes[-1].append((problem.n, sum(h.m for h in problem.constraints), hard_eq))
    out: list[dict[str, Any]] = []
    for label, found in zip((*labels, "hard rows"), sizes):
        entry: dict[str, Any] = {"level": label, "problems": len(found)}
        if found:
            table = np.array(found, dtype=np.int64)  # (problems, [n, rows, equalities])
            counts = {
                "columns": table[:, 0],
                "rows": table[:, 1],
                "equalities": table[:, 2],
                "inequalities": table[:, 1] - table[:, 2],
            }
            for key, v in counts.items():
                entry[key] = [int(v.min()), int(v.max())]
        out.append(entry)
    return out


def phase_sizes(
    problems: Sequence[BenchProblem], labels: Sequence[str]
) -> dict[str, list[dict[str, Any]]]:
    """:func:`level_sizes` of the problems of each phase, in the order the phases come."""
    phases = dict.fromkeys(p.phase for p in problems)
    return {
        phase: level_sizes([p for p in problems if p.phase == phase], labels) for phase in phases
    }


def capture_real_set(
    scenario_name: str,
    duration_s: float | None,
    window: int,
    period: int,
    progress: Callable[[int], None] | None = None,
) -> TestSet:
    """Run the scenario with the HQP controller and capture the stack's levels at sampled ticks.

    At every tick ``k`` with ``k % period < window`` (after the phase supervisor has run, as
    the controller sees it) it stores ``stack.solver_levels(grasp, state)`` (the levels of
    ``build_levels`` with the hard rows of every constraint in one level) and
    ``stack.projection_inputs(grasp, state)`` (all ``rho = 1``): the capture of
    :func:`~.scenario_set.run_scenario`, without timing. A failure that ends the run stops
    the capture there (``info["stopped"]``).

    Args:
        scenario_name: Bundled scenario name or path.
        duration_s: Simulated time (s); ``None``: the scenario's.
        window: Consecutive ticks captured per window.
        period: A window starts every ``period`` ticks.
        progress: Called with the number of ticks done since the last call.
    """
    from ..scenario import load_scenario
    from .scenario_set import run_scenario

    scenario = load_scenario(scenario_name)
    run = run_scenario(scenario, "hqp", duration_s, window, period, timed=False, progress=progress)
    problems = tuple(run.problems)
    sizes = sorted({p.n for p in problems})
    info = {
        "scenario": scenario.name,
        "ticks": len(problems),
        "window": window,
        "period": period,
        "phases": dict(Counter(p.phase for p in problems)),
        "n": sizes,
        "levels": list(run.labels),
    }
    if run.stopped is not None:
        info["stopped"] = run.stopped["message"]
    return TestSet(
        key="real",
        title=(
            f"Real problems: {scenario.name} levels at {len(problems)} ticks "
            f"(windows of {window} every {period} ticks, all phases)"
        ),
        level_labels=run.labels,
        problems=problems,
        info=info,
        extra={
            "level_sizes": level_sizes(problems, run.labels),
            "phase_sizes": phase_sizes(problems, run.labels),
        },
    )
