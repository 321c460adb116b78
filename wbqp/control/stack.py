"""TaskStack: ordered tasks and constraints, built into solver inputs for one state.

The stack separates building from solving (as pink's ``build_ih``/``solve_ik``): for a
state it builds either the :class:`~wbqp.hierarchy.Level` list of the QP hierarchy (one level
per priority, hard rows from every constraint) or the inputs of the paper's augmented
projection (main task, secondary tasks, gradient of the total constraint cost, eq. 15).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import accumulate

import numpy as np
from numpy.typing import NDArray

from .._validate import FloatArray, as_scalar
from ..constraints.base import Constraint
from ..errors import InvalidInput, UnknownTask
from ..hierarchy import Level, SecondaryTask
from ..model import kernels
from ..model.grasp import Grasp
from ..model.state import SystemState
from ..tasks.base import Task, TaskRows


@dataclass(frozen=True)
class ProjectionInputs:
    """What the augmented-projection law needs at one state (eqs. 14, 21).

    Attributes:
        J: Main-task Jacobian ``J~`` (kept rows).
        rhs: Main-task right-hand side ``G^T (v~_od + K_o e~_o)``.
        tasks: Secondary tasks in priority order (zero rows where an inequality task is idle).
        gradient: Gradient of ``C_Sigma`` over ``q~`` (eq. 15).
        cost: ``C_Sigma`` itself.
    """

    J: FloatArray
    rhs: FloatArray
    tasks: tuple[SecondaryTask, ...]
    gradient: FloatArray
    cost: float


@dataclass(frozen=True)
class _Layout:
    """The enabled part of a stack at one :attr:`TaskStack.revision` (what every tick reads).

    Attributes:
        revision: The stack's revision it describes.
        groups: The stack's ``groups`` it was built from (a new tuple assigned to the
            attribute rebuilds the layout, as a switch does).
        all_constraints: The stack's ``constraints`` it was built from (likewise).
        runs: Per priority level, its enabled tasks in runs: consecutive tasks of one class
            that overrides :meth:`Task.batch_rows <wbqp.tasks.base.Task.batch_rows>` make one
            run (asked at once), every other task is a run of its own.
        names: Per priority level, its name (its tasks' names joined by ``+``).
        constraints: The enabled constraints.
        hard_name: Name of the level of every hard row (the constraints' names joined).
    """

    revision: int
    groups: tuple[tuple[Task, ...], ...]
    all_constraints: tuple[Constraint, ...]
    runs: tuple[tuple[tuple[Task, ...], ...], ...]
    names: tuple[str, ...]
    constraints: tuple[Constraint, ...]
    hard_name: str


_RowClasses = tuple[NDArray[np.bool_], NDArray[np.intp], NDArray[np.intp]]
"""A level's ``is_equality``, ``equality_rows`` and ``inequality_rows``."""


class TaskStack:
    """Tasks in decreasing priority (the first is the main task) and hard constraints.

    Args:
        tasks: Tasks in decreasing priority. An entry may be a sequence of tasks sharing
            one priority level (their rows are stacked).
        constraints: Constraints enforced at every level (hierarchy) or through their cost
            (projection).
        dt: Control period (s), the horizon of the constraints' velocity dampers.

    Raises:
        InvalidInput: on duplicate names or an empty stack.
    """

    def __init__(
        self,
        tasks: Sequence[Task | Sequence[Task]],
        constraints: Sequence[Constraint] = (),
        dt: float = 0.002,
    ):
        groups: list[tuple[Task, ...]] = []
        for entry in tasks:
            groups.append((entry,) if isinstance(entry, Task) else tuple(entry))
        if not groups:
            raise InvalidInput("a task stack needs at least one task (the main task)")
        self.groups = tuple(groups)
        self.constraints = tuple(constraints)
        names = [t.name for g in self.groups for t in g] + [c.name for c in self.constraints]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise InvalidInput(f"task and constraint names must be unique, repeated: {duplicates}")
        self.dt = as_scalar("dt", dt, positive=True)
        self._enabled = {n: True for n in names}
        self.revision = 0
        """Incremented whenever a task or constraint is switched: solvers rebuild on change."""
        self._layout_memo: _Layout | None = None
        # Level row ends and equality mask of the last trusted levels, and their classes.
        self._classes_memo: tuple[tuple[list[int], bytes], list[_RowClasses]] | None = None

    # -- names and switches -------------------------------------------------------------------

    @property
    def tasks(self) -> tuple[Task, ...]:
        """Every task, in priority order."""
        return tuple(t for g in self.groups for t in g)

    @property
    def level_names(self) -> tuple[str, ...]:
        """One name per priority level (tasks of a group joined by ``+``)."""
        return tuple("+".join(t.name for t in g) for g in self.groups)

    def task(self, name: str) -> Task:
        """The task called ``name``."""
        for t in self.tasks:
            if t.name == name:
                return t
        raise UnknownTask(name, [t.name for t in self.tasks])

    def enable(self, name: str, enabled: bool = True) -> None:
        """Switch a task or constraint on (or off with ``enabled=False``)."""
        if name not in self._enabled:
            raise UnknownTask(name, self._enabled)
        if self._enabled[name] != bool(enabled):
            self._enabled[name] = bool(enabled)
            self.revision += 1

    def disable(self, name: str) -> None:
        """Switch a task or constraint off."""
        self.enable(name, False)

    def is_enabled(self, name: str) -> bool:
        """Whether a task or constraint is switched on."""
        if name not in self._enabled:
            raise UnknownTask(name, self._enabled)
        return self._enabled[name]

    def active_groups(self) -> list[tuple[Task, ...]]:
        """The enabled tasks, grouped by priority level (empty groups dropped)."""
        groups = []
        for g in self.groups:
            kept = tuple(t for t in g if self._enabled[t.name])
            if kept:
                groups.append(kept)
        return groups

    def _active_constraints(self) -> list[Constraint]:
        return [c for c in self.constraints if self._enabled[c.name]]

    def _layout(self) -> _Layout:
        """The enabled tasks and constraints and the level names, kept until a switch."""
        layout = self._layout_memo
        if (
            layout is None
            or layout.revision != self.revision
            or layout.groups is not self.groups
            or layout.all_constraints is not self.constraints
        ):
            groups = self.active_groups()
            constraints = tuple(self._active_constraints())
            layout = _Layout(
                self.revision,
                self.groups,
                self.constraints,
                tuple(_runs(g) for g in groups),
                tuple("+".join(t.name for t in g) for g in groups),
                constraints,
                "+".join(c.name for c in constraints),
            )
            self._layout_memo = layout
        return layout

    # -- building -------------------------------------------------------------------------------

    def build_levels(self, grasp: Grasp, state: SystemState) -> tuple[list[Level], list[Level]]:
        """The hierarchy's levels (one per enabled priority group) and hard constraint rows."""
        levels = []
        for group in self.active_groups():
            rows = [t.compute_rows(grasp, state) for t in group]
            levels.append(_level(rows, "+".join(t.name for t in group), grasp.n))
        hard = [
            _level([c.compute_rows(grasp, state, self.dt)], c.name, grasp.n)
            for c in self._active_constraints()
        ]
        return levels, [h for h in hard if h.m > 0]

    def solver_levels(self, grasp: Grasp, state: SystemState) -> tuple[list[Level], list[Level]]:
        """:meth:`build_levels` with every hard row in one level (what the controller solves).

        The rows are those of :meth:`build_levels`, in the same order; the hierarchy enforces
        them all the same way, and one level is built instead of one per constraint. Every
        row is stacked into one matrix, checked once (as :class:`~wbqp.hierarchy.Level`
        checks its rows) and the levels are views of it; when a check fails the levels are
        rebuilt with the validating constructor, which raises its usual message.
        """
        n = grasp.n
        layout = self._layout()
        blocks: list[TaskRows] = []
        cuts = []
        for runs in layout.runs:
            for run in runs:
                rows = type(run[0]).batch_rows(run, grasp, state) if len(run) > 1 else None
                if rows is None:
                    blocks.extend(t.compute_rows(grasp, state) for t in run)
                else:
                    blocks.append(rows)
            cuts.append(len(blocks))
        names = list(layout.names)
        hard = [c.compute_rows(grasp, state, self.dt) for c in layout.constraints]
        hard = [h for h in hard if h.A.shape[0] > 0]
        if hard:
            blocks.extend(hard)
            names.append(layout.hard_name)
            cuts.append(len(blocks))
        levels = self._trusted_levels(blocks, names, cuts, n)
        if levels is None:  # a check failed: the validating path raises the right message
            levels, start = [], 0
            for name, cut in zip(names, cuts):
                levels.append(_level(blocks[start:cut], name, n))
                start = cut
        if hard:
            return levels[:-1], levels[-1:]
        return levels, []

    def _trusted_levels(
        self, blocks: Sequence[TaskRows], names: Sequence[str], cuts: Sequence[int], n: int
    ) -> list[Level] | None:
        """Levels as views of the stacked ``blocks`` after one check of them all (None: failed).

        Level ``k`` is called ``names[k]`` and has the blocks ``cuts[k - 1]:cuts[k]``
        (``cuts[-1] == len(blocks)``). The checks are those of :func:`_stack_rows`. The rows
        are classified (equality or not) for every level at once, and the classes of the
        previous call are reused when the levels have the same sizes and equality rows.
        Each level knows its rows in the stack (:meth:`Level._trusted`'s ``stack``): the
        solver then reads them there instead of stacking them again.
        """
        stacked = _stack_rows(blocks, n)
        if stacked is None:
            return None
        A_all, lo_all, up_all, sizes, stack = stacked
        block_ends = [0, *accumulate(sizes)]
        ends = [block_ends[cut] for cut in cuts]
        eq = lo_all == up_all
        key = (ends, eq.tobytes())
        memo = self._classes_memo
        if memo is None or memo[0] != key:
            memo = (key, _row_classes(eq, ends))
            self._classes_memo = memo
        levels, start = [], 0
        for name, end, classes in zip(names, ends, memo[1]):
            levels.append(
                Level._trusted(
                    A_all[start:end],
                    lo_all[start:end],
                    up_all[start:end],
                    name,
                    *classes,
                    stack=(stack, start, end),
                )
            )
            start = end
        return levels

    def total_cost(self, grasp: Grasp, state: SystemState) -> float:
        """``C_Sigma = sum_c gamma_c C_c`` over the enabled constraints (eq. 15)."""
        return float(sum(c.weight * c.cost(grasp, state) for c in self._active_constraints()))

    def total_cost_gradient(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Gradient of ``C_Sigma`` over ``q~`` (n,)."""
        gradient = np.zeros(grasp.n)
        for c in self._active_constraints():
            gradient += c.weight * c.cost_gradient(grasp, state)
        return gradient

    def main_rows(self, grasp: Grasp, state: SystemState) -> tuple[FloatArray, FloatArray]:
        """``(J, rhs)`` of the main (first) priority level: ``J q~dot = rhs``."""
        rows = [t.compute_rows(grasp, state) for t in self.active_groups()[0]]
        return np.vstack([r.A for r in rows]), np.concatenate([r.lower for r in rows])

    def projection_inputs(
        self, grasp: Grasp, state: SystemState, rho: dict[str, float] | None = None
    ) -> ProjectionInputs:
        """Inputs of the augmented projection (eqs. 14, 21) at a state.

        The first group is the main task.
        Every further priority group becomes one secondary task (its tasks' rows stacked,
        see :meth:`group_task`) with ``rho_h`` from ``rho`` by group name (default 1).
        """
        groups = self.active_groups()
        J, rhs = self.main_rows(grasp, state)
        secondary = []
        for group in groups[1:]:
            J_h, e_h, K_h = self.group_task(grasp, state, group)
            name = "+".join(t.name for t in group)
            weight = 1.0 if rho is None else rho.get(name, 1.0)
            secondary.append(SecondaryTask(J_h, e_h, K_h, weight, name))
        return ProjectionInputs(
            J,
            rhs,
            tuple(secondary),
            self.total_cost_gradient(grasp, state),
            self.total_cost(grasp, state),
        )

    @staticmethod
    def group_task(
        grasp: Grasp, state: SystemState, group: Sequence[Task]
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(J_h, e_h, K_h)`` of one priority group for the projection law (eq. 14).

        The group's rows are stacked, ``K_h`` is the per-row gain; an inequality task that is
        idle (:meth:`Task.is_active` false) contributes zero rows.
        """
        jacobians, errors, gains = [], [], []
        for t in group:
            J_t = t.compute_jacobian(grasp, state)
            e_t = t.compute_error(grasp, state)
            if t.inequality and not t.is_active(grasp, state):
                J_t, e_t = np.zeros_like(J_t), np.zeros_like(e_t)
            jacobians.append(J_t)
            errors.append(e_t)
            gains.append(np.full(e_t.shape[0], t.gain))
        return np.vstack(jacobians), np.concatenate(errors), np.concatenate(gains)


def _runs(group: Sequence[Task]) -> tuple[tuple[Task, ...], ...]:
    """``group`` cut into runs: consecutive tasks of one class that batches its rows."""
    runs: list[list[Task]] = []
    for task in group:
        kind = type(task)
        batches = getattr(kind.batch_rows, "__func__", None) is not Task.batch_rows.__func__  # type: ignore[attr-defined]
        if batches and runs and type(runs[-1][0]) is kind:
            runs[-1].append(task)
        else:
            runs.append([task])
    return tuple(tuple(run) for run in runs)


def _level(rows: Sequence[TaskRows], name: str, n: int) -> Level:
    if not rows:
        return Level(np.zeros((0, n)), np.zeros(0), np.zeros(0), name=name)
    return Level(
        np.vstack([r.A for r in rows]),
        np.concatenate([r.lower for r in rows]),
        np.concatenate([r.upper for r in rows]),
        name=name,
    )


def _stack_rows(
    blocks: Sequence[TaskRows], n: int
) -> (
    tuple[FloatArray, FloatArray, FloatArray, list[int], tuple[FloatArray, FloatArray, FloatArray]]
    | None
):
    """``blocks`` stacked into read-only ``A``, ``lower``, ``upper`` (and rows per block).

    Each is a read-only view of a new array of its own, returned last (the stack).

    None unless every row passes the checks of :class:`~wbqp.hierarchy.Level`: float64
    rows of ``n`` columns, bounds of one entry per row, a finite ``A``, no NaN bound,
    ``lower < +inf``, ``upper > -inf`` and ``lower <= upper``. A sum of ``A`` that overflows
    only sends the rows to the validating constructor.
    """
    if not blocks:
        return None
    rows = [r.A for r in blocks]
    lowers = [r.lower for r in blocks]
    uppers = [r.upper for r in blocks]
    for A, lo, up in zip(rows, lowers, uppers):
        if type(A) is not np.ndarray or type(lo) is not np.ndarray or type(up) is not np.ndarray:
            return None
        shape = A.shape
        if len(shape) != 2 or shape[1] != n or lo.shape != shape[:1] or up.shape != shape[:1]:
            return None
    sizes = [A.shape[0] for A in rows]
    A_all = np.concatenate(rows)
    lo_all = np.concatenate(lowers)
    up_all = np.concatenate(uppers)
    if A_all.dtype != np.float64 or lo_all.dtype != np.float64 or up_all.dtype != np.float64:
        return None
    if lo_all.size:
        if kernels.ENABLED:  # the same checks in one compiled pass
            if not kernels.rows_are_valid(A_all, lo_all, up_all):
                return None
        else:
            if not math.isfinite(float(A_all.sum())):
                return None
            if not (
                float(lo_all.max()) < math.inf
                and float(up_all.min()) > -math.inf
                and bool((lo_all <= up_all).all())
            ):
                return None
    views = [array.view() for array in (A_all, lo_all, up_all)]
    for view in views:  # the arrays stay writable for the solver's kernel, which only reads
        view.setflags(write=False)
    return views[0], views[1], views[2], sizes, (A_all, lo_all, up_all)


def _row_classes(eq: NDArray[np.bool_], ends: Sequence[int]) -> list[_RowClasses]:
    """Every level's ``is_equality``, ``equality_rows`` and ``inequality_rows`` at once.

    ``eq`` is the stacked ``lower == upper``, level ``k`` its rows ``ends[k - 1]:ends[k]``.
    Per level: its part of ``eq`` and the indices (within the level) of its true and false
    entries, as :class:`~wbqp.hierarchy.Level` computes them, from one ``flatnonzero`` of
    ``eq`` and one of its negation. Every array is a view of a read-only array, so no
    caller can make it writeable (the classes are reused from tick to tick).
    """
    eq.setflags(write=False)
    starts = [0, *ends]
    sizes = [end - start for start, end in zip(starts, ends)]
    # each stacked row's index within its level
    within = np.arange(eq.size) - np.repeat(np.array(starts[:-1], dtype=np.intp), sizes)
    eq_rows = np.flatnonzero(eq)
    in_rows = np.flatnonzero(~eq)
    eq_within, in_within = within[eq_rows], within[in_rows]
    eq_within.setflags(write=False)
    in_within.setflags(write=False)
    eq_cuts = np.searchsorted(eq_rows, starts).tolist()
    in_cuts = [s - c for s, c in zip(starts, eq_cuts)]  # rows before s that are not equalities
    return [
        (
            eq[start:end],
            eq_within[eq_cuts[k] : eq_cuts[k + 1]],
            in_within[in_cuts[k] : in_cuts[k + 1]],
        )
        for k, (start, end) in enumerate(zip(starts, ends))
    ]
