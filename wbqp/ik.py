"""Prioritized differential IK without an object, in one call (as pink's ``solve_ik``).

The stack is the same :class:`~wbqp.control.stack.TaskStack` the grasp controller uses, on a
grasp with no contact, so ``q~ = q`` and every task and constraint works unchanged::

    import wbqp
    robot = wbqp.Robot.load("alex_psyonic_hands")
    tip = wbqp.tasks.FingertipPositionTask("Left_index_anchor", target)
    posture = wbqp.tasks.PostureTask(q)
    v = wbqp.solve_ik(robot, q, [tip, posture], dt=0.01,
                      constraints=[wbqp.constraints.JointLimits()])
    q = robot.integrate(q, v, 0.01)

For a control loop, :class:`IKSolver` keeps the hierarchy's QPs warm from tick to tick (what
:func:`solve_ik` does for one call).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validate import FloatArray, as_scalar, as_vector
from .constraints.base import Constraint
from .control.stack import TaskStack
from .errors import InvalidInput, SolverFailure
from .hierarchy import HierarchySolver, Solution
from .model.grasp import Grasp
from .model.robot import Robot
from .model.state import SystemState
from .tasks.base import Task

__all__ = ["IKSolver", "solve_ik"]


class IKSolver:
    """A strict task hierarchy on a robot with no object, solved tick after tick.

    Args:
        robot: The robot.
        levels: Tasks in decreasing priority; an entry may be a sequence of tasks that share
            one level.
        constraints: Hard constraints held at every level (joint limits, distances ...).
        dt: Control period (s): the horizon of the constraints' velocity dampers.
        backend: QP backend of the hierarchy (see
            :func:`wbqp.hierarchy.available_backends`).
        **solver_options: Keyword arguments of :class:`~wbqp.hierarchy.HierarchySolver`.

    Raises:
        InvalidInput: for an empty or ill-formed stack, or a non-positive ``dt``.
        UnknownBackend: for an unknown backend.
    """

    def __init__(
        self,
        robot: Robot,
        levels: Sequence[Task | Sequence[Task]],
        constraints: Sequence[Constraint] = (),
        dt: float = 0.01,
        backend: str = "proxqp",
        **solver_options: Any,
    ):
        if not isinstance(robot, Robot):
            raise InvalidInput(f"robot must be a wbqp Robot, got {type(robot).__name__}")
        self.robot = robot
        self.grasp = Grasp(robot, [])
        self.stack = TaskStack(levels, constraints, dt=as_scalar("dt", dt, positive=True))
        self.solver = HierarchySolver(backend, **solver_options)
        self.last_solution: Solution | None = None
        """The hierarchy's solution of the last :meth:`solve` (levels, violations, status)."""

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return self.stack.dt

    def solve(self, q: ArrayLike, time: float = 0.0) -> FloatArray:
        """The joint velocity (nv,) (rad/s) of the hierarchy at configuration ``q``.

        Args:
            q: Configuration (nq,) in the robot's coordinates.
            time: Time of the tick (s), passed to the tasks through the state.

        Raises:
            InvalidInput: for a ``q`` of the wrong shape or with a non-finite entry.
            SolverFailure: when the hierarchy cannot be solved (no unsolved velocity is
                ever returned).
        """
        q_arr = as_vector("q", q, self.robot.nq)
        state = SystemState(q_arr, np.zeros((0, 5)), np.zeros(0), time=float(time))
        levels, hard = self.stack.solver_levels(self.grasp, state)
        solution = self.solver.solve(levels, hard)
        if not np.all(np.isfinite(solution.x)):  # the solver guarantees it; never pass one on
            raise SolverFailure(f"the hierarchy returned a non-finite velocity at t = {time}")
        self.last_solution = solution
        return np.array(solution.x[: self.robot.nv])

    def reset(self) -> None:
        """Forget the warm starts (after a jump in ``q`` or a change of the stack)."""
        self.solver.reset()
        self.last_solution = None


def solve_ik(
    robot: Robot,
    q: ArrayLike,
    levels: Sequence[Task | Sequence[Task]],
    dt: float,
    constraints: Sequence[Constraint] = (),
    backend: str = "proxqp",
    **solver_options: Any,
) -> FloatArray:
    """One prioritized differential-IK step: the joint velocity (nv,) (rad/s) at ``q``.

    Level 1 is met as well as it can be; each next level is met as well as it can be without
    changing what the levels above it reach; every constraint holds at every level. Integrate
    with ``robot.integrate(q, v, dt)``. See :class:`IKSolver` for a loop (warm starts).

    Args:
        robot: The robot.
        q: Configuration (nq,).
        levels: Tasks in decreasing priority (an entry may be a list of tasks: one level).
        dt: Control period (s).
        constraints: Hard constraints.
        backend: QP backend of the hierarchy.
        **solver_options: Keyword arguments of :class:`~wbqp.hierarchy.HierarchySolver`.

    Raises:
        InvalidInput: for bad arguments (the message names them).
        SolverFailure: when the hierarchy cannot be solved.
    """
    return IKSolver(robot, levels, constraints, dt, backend, **solver_options).solve(q)
