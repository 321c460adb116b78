"""The test sets: random hierarchies and the levels of the object exchange at captured ticks.

A :class:`BenchProblem` is one hierarchy (levels in priority order, hard rows), with the
column of each level in its set's table (the object exchange switches tasks on and off, so
the number of levels changes between phases) and, for the real set, the inputs of the
augmented projection at the same state.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..hierarchy import Level
from ..hierarchy.random_problems import HierarchyStream


@dataclass(frozen=True)
class BenchProblem:
    """One hierarchy of a test set.

    Attributes:
        levels: Levels, highest priority first.
        constraints: Hard rows.
        columns: For each level, its column in :attr:`TestSet.level_labels`.
        projection: ``stack.projection_inputs(grasp, state)`` at the same state (real set),
            else ``None``.
        k_grad: Gain of the projection law's gradient term.
        phase: Phase of the scenario at the captured tick (``""`` for random problems).
        ik: The configuration and targets of an ``ik`` set tick (what pink solves from),
            else ``None``.
    """

    levels: tuple[Level, ...]
    constraints: tuple[Level, ...]
    columns: tuple[int, ...]
    projection: Any = None
    k_grad: float = 0.0
    phase: str = ""
    ik: Any = None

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
    """

    __test__ = False  # not a pytest class

    key: str
    title: str
    level_labels: tuple[str, ...]
    problems: tuple[BenchProblem, ...]
    warmup: int = 0
    info: dict[str, Any] = field(default_factory=dict)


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
    ``stack.projection_inputs(grasp, state)`` (all ``rho = 1``).

    Args:
        scenario_name: Bundled scenario name or path.
        duration_s: Simulated time (s); ``None``: the scenario's.
        window: Consecutive ticks captured per window.
        period: A window starts every ``period`` ticks.
        progress: Called with the number of ticks done since the last call.
    """
    from ..control import Controller
    from ..scenario import load_scenario

    scenario = load_scenario(scenario_name)
    controller = Controller.from_scenario(scenario, solver="hqp", backend="proxqp")
    stack = controller.stack
    labels = tuple(group_label(tuple(t.name for t in g)) for g in stack.groups)
    column_of = {t.name: i for i, g in enumerate(stack.groups) for t in g}
    k_grad = float(scenario["projection"]["k_grad"])
    duration = scenario.duration if duration_s is None else duration_s
    ticks = round(duration / controller.dt)
    problems = []
    for k in range(ticks):
        controller.phases.update(controller.state.time, controller)
        if k % period < window:
            grasp, state = controller.grasp, controller.state
            levels, hard = stack.solver_levels(grasp, state)
            columns = tuple(column_of[lv.name.split("+")[0]] for lv in levels)
            inputs = stack.projection_inputs(grasp, state)
            phase = str(controller.phases.phase)
            problems.append(
                BenchProblem(tuple(levels), tuple(hard), columns, inputs, k_grad, phase)
            )
        controller.step()
        if progress is not None:
            progress(1)
    sizes = sorted({p.n for p in problems})
    return TestSet(
        key="real",
        title=(
            f"Real problems: {scenario.name} levels at {len(problems)} ticks "
            f"(windows of {window} every {period} ticks, all phases)"
        ),
        level_labels=labels,
        problems=tuple(problems),
        info={
            "scenario": scenario.name,
            "ticks": len(problems),
            "window": window,
            "period": period,
            "phases": dict(Counter(p.phase for p in problems)),
            "n": sizes,
            "levels": list(labels),
        },
    )
