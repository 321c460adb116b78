"""Faults inside stage 1: a failing hierarchy solve, a NaN Jacobian row, infeasible hard rows.

Each wraps one object of the controller for the run (its hierarchy solver, a task's row
methods, a constraint's row method) and acts only while the
:class:`~wbqp.faults.FaultInjector` arms it for the tick.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import SolverFailure
from ..tasks.base import TaskRows


class FailingHierarchy:
    """A hierarchy solver whose first solve of an armed tick fails (then it answers again).

    The failure is the one a glitching solver gives: :class:`~wbqp.errors.SolverFailure`,
    which the controller meets by resetting the solver's warm start and solving again
    (``status = "solved_after_retry"``).

    Args:
        inner: The controller's hierarchy solver.
    """

    def __init__(self, inner: Any):
        self.inner = inner
        self.armed = False
        self.failures = 0
        """Solves failed so far."""

    def solve(self, *args: Any, **kwargs: Any) -> Any:
        """A forced failure when armed (once), else the wrapped solver's answer."""
        if self.armed:
            self.armed = False
            self.failures += 1
            raise SolverFailure("forced backend failure (fault injection)")
        return self.inner.solve(*args, **kwargs)

    def reset(self) -> None:
        """Reset the wrapped solver."""
        self.inner.reset()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


class NanJacobianRow:
    """The first Jacobian row of one task is NaN while :attr:`on` (its rows and Jacobian)."""

    def __init__(self, task: Any):
        self.task = task
        self.on = False
        self._rows = task.compute_rows
        self._jacobian = task.compute_jacobian
        task.compute_rows = self.compute_rows
        task.compute_jacobian = self.compute_jacobian

    def compute_rows(self, grasp: Any, state: Any) -> TaskRows:
        """The task's rows, the first one NaN while :attr:`on`."""
        rows: TaskRows = self._rows(grasp, state)
        if not self.on or rows.A.shape[0] == 0:
            return rows
        A = np.array(rows.A)
        A[0] = np.nan
        return TaskRows(A, rows.lower, rows.upper)

    def compute_jacobian(self, grasp: Any, state: Any) -> Any:
        """The task's Jacobian, the first row NaN while :attr:`on`."""
        J = np.array(self._jacobian(grasp, state))
        if self.on and J.shape[0]:
            J[0] = np.nan
        return J

    def restore(self) -> None:
        """Give the task its own methods back."""
        del self.task.compute_rows, self.task.compute_jacobian


class ContradictoryRows:
    """Two hard rows no ``x`` meets join a constraint's rows while :attr:`on`.

    The rows ``x_0 >= 1`` and ``x_0 <= -1`` make the hard constraints infeasible.
    """

    def __init__(self, constraint: Any):
        self.constraint = constraint
        self.on = False
        self._rows = constraint.compute_rows
        constraint.compute_rows = self.compute_rows

    def compute_rows(self, grasp: Any, state: Any, dt: float) -> TaskRows:
        """The constraint's rows, and the two contradictory ones while :attr:`on`."""
        rows: TaskRows = self._rows(grasp, state, dt)
        if not self.on:
            return rows
        extra = np.zeros((2, rows.A.shape[1]))
        extra[:, 0] = 1.0
        return TaskRows(
            np.vstack([rows.A, extra]),
            np.concatenate([rows.lower, [1.0, -np.inf]]),
            np.concatenate([rows.upper, [np.inf, -1.0]]),
        )

    def restore(self) -> None:
        """Give the constraint its own method back."""
        del self.constraint.compute_rows
