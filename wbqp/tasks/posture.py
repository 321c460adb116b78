"""Joint posture regularisation (the lowest level)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_vector
from ..model.grasp import Grasp
from ..model.state import SystemState
from .base import FloatArray, Task


class PostureTask(Task):
    """``qdot = K (q_ref - q)`` on the active joints; the contact variables are left free.

    Args:
        target: Reference posture (nq,) (rad).
        gain: ``K`` (1/s).
        name: Name in the stack.
    """

    def __init__(self, target: ArrayLike, gain: float = 1.0, name: str = "posture"):
        super().__init__(name, gain)
        self.target = as_vector("target", target)

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``q_ref - q`` (nq,)."""
        return self.target - state.q

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``[I 0]`` (nq, n)."""
        J = np.zeros((grasp.robot.nv, grasp.n))
        J[:, : grasp.robot.nv] = np.eye(grasp.robot.nv)
        return J
