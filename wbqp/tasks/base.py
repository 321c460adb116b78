"""The task contract (as in pink and mink): a task maps a state to an error and a Jacobian.

Every task works over the extended configuration ``q~ = [q; eta_free]`` of a
:class:`~wbqp.model.grasp.Grasp`. An *equality* task asks ``J q~dot = gain * e`` (plus an
optional feed-forward); an *inequality* task asks ``lower <= A q~dot <= upper``. The priority
belongs to the :class:`~wbqp.control.stack.TaskStack`, not to the task.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._validate import FloatArray, as_scalar
from ..model.grasp import Grasp
from ..model.state import SystemState


@dataclass(frozen=True)
class TaskRows:
    """Rows ``lower <= A q~dot <= upper`` a task asks for at one state."""

    A: FloatArray
    lower: FloatArray
    upper: FloatArray

    @property
    def is_equality(self) -> bool:
        """Whether every row is an equality."""
        return bool(np.all(self.lower == self.upper))


class Task(ABC):
    """A task over ``q~``: subclasses give ``compute_error`` and ``compute_jacobian``.

    Args:
        name: Unique name in the stack (used in records and reports).
        gain: Proportional gain ``K`` (1/s) of the closed loop ``J q~dot = K e``.
    """

    inequality = False

    def __init__(self, name: str, gain: float = 1.0):
        self.name = str(name)
        self.gain = as_scalar(f"{name}.gain", gain, nonnegative=True)

    @abstractmethod
    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Task error ``e`` (k,): the task is achieved when it is zero."""

    @abstractmethod
    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Jacobian ``J`` (k, n) such that ``edot = -J q~dot`` at fixed references."""

    def feedforward(self, grasp: Grasp, state: SystemState) -> FloatArray | None:
        """Feed-forward velocity term added to ``K e`` (None: none)."""
        return None

    def compute_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """Rows of the task for the hierarchy: ``J q~dot = K e (+ feed-forward)``."""
        target = self.gain * self.compute_error(grasp, state)
        extra = self.feedforward(grasp, state)
        if extra is not None:
            target = target + extra
        return TaskRows(self.compute_jacobian(grasp, state), target, target)

    @classmethod
    def batch_rows(cls, tasks: Sequence[Task], grasp: Grasp, state: SystemState) -> TaskRows | None:
        """The rows of several tasks of this class at once, stacked in their order, or None.

        :meth:`TaskStack.solver_levels <wbqp.control.TaskStack.solver_levels>` (the
        hierarchy's rows) calls it for each run of two or more consecutive tasks of one
        priority level that are all of exactly this class, instead of their
        :meth:`compute_rows` one by one; the other paths (``build_levels``, the projection
        law's rows) ask each task. An override returns those rows stacked, the same floats,
        in fewer Python steps; None (the default, and whenever the override cannot vouch for
        them, e.g. in a subclass that changed a formula or its rows) has each task asked.
        """
        return None

    @classmethod
    def _keeps(cls, base: type[Task], *names: str) -> bool:
        """Whether the class uses ``base``'s own ``names`` (methods a fast path relies on).

        A built-in task's fast path computes its rows from its own formulas; a subclass
        that overrides one of them gets the general path instead.
        """
        return all(getattr(cls, name) is getattr(base, name) for name in names)

    def is_active(self, grasp: Grasp, state: SystemState) -> bool:
        """Whether the task has anything to do at this state (inequality tasks: violated)."""
        return True

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, gain={self.gain})"
