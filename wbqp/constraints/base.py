"""The constraint contract: hard rows for the hierarchy AND a cost for the projection law.

A constraint gives, at a state, rows ``lower <= C q~dot <= upper`` that the QP hierarchy
enforces as hard inequalities at every level (velocity dampers over the horizon ``dt``), and
a scalar cost ``C(q~) >= 0`` with its gradient over ``q~`` that the paper's augmented
projection descends (eq. 21) and its task supervisor watches (eqs. 15-17). The cost is zero
where the constraint is far from active.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from .._validate import FloatArray, as_scalar
from ..model.grasp import Grasp
from ..model.state import SystemState
from ..tasks.base import TaskRows


class Constraint(ABC):
    """A constraint over ``q~ = [q; eta_free]``.

    Args:
        name: Unique name in the stack.
        weight: ``gamma_c`` of the constraint in the total cost ``C_Sigma`` (eq. 15).
    """

    def __init__(self, name: str, weight: float = 1.0):
        self.name = str(name)
        self.weight = as_scalar(f"{name}.weight", weight, nonnegative=True)

    @abstractmethod
    def compute_rows(self, grasp: Grasp, state: SystemState, dt: float) -> TaskRows:
        """Hard rows ``lower <= C q~dot <= upper`` for a control period ``dt`` (s)."""

    @abstractmethod
    def cost(self, grasp: Grasp, state: SystemState) -> float:
        """Cost ``C(q~) >= 0``, zero away from the constraint."""

    @abstractmethod
    def cost_gradient(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Gradient of :meth:`cost` over ``q~`` (n,)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"
