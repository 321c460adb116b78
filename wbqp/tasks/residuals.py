"""Frictionless-equilibrium tasks: force and moment residuals of the contact normals (eqs. 22-23).

Both come in two forms. ``"scalar"`` is the paper's: ``eps_f = |f|^2 / 2`` driven to zero by
``grad eps . q~dot = -K eps``; its gradient vanishes with ``f``, so it slows down near the
equilibrium. ``"vector"`` drives the vector itself, ``J_f q~dot = -K f``, and converges
exponentially (docs/math.md). The moment is scaled by a characteristic length so both are O(1).

With no active contact the tasks have nothing to move (no free ``xi``): their rows are zero
and met by any rate, so a stack keeps them through the phases without contacts; their
:meth:`~_ResidualTask.value` is undefined there and raises, as ``Grasp.residuals`` does.
"""

from __future__ import annotations

import numpy as np

from .._validate import as_scalar
from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.state import SystemState
from .base import FloatArray, Task, TaskRows

FORMS = ("vector", "scalar")


class _ResidualTask(Task):
    _moment = False

    def __init__(self, name: str, gain: float, form: str, moment_scale: float):
        super().__init__(name, gain)
        if form not in FORMS:
            raise InvalidInput(f"{name}: unknown form {form!r} (known: {', '.join(FORMS)})")
        self.form = form
        self.moment_scale = as_scalar(f"{name}.moment_scale", moment_scale, positive=True)
        self._key = f"residuals@{self.moment_scale!r}"  # shared by the tasks of one scale

    def _rows(self, grasp: Grasp) -> list[int]:
        offset = 3 if self._moment else 0
        return [r - offset for r in grasp.twist_rows if offset <= r < offset + 3]

    def _vector(self, grasp: Grasp, state: SystemState) -> tuple[FloatArray, FloatArray]:
        f, J_f, m, J_m = state.memo(
            self._key,
            grasp,
            lambda: grasp.residual_vectors(state, self.moment_scale),
            object_free=True,
        )
        return (m, J_m) if self._moment else (f, J_f)

    def value(self, grasp: Grasp, state: SystemState) -> float:
        """The paper's scalar residual ``|v|^2 / 2`` (``eps_f`` or ``eps_m``).

        Raises:
            InvalidInput: if no contact is active (as :meth:`Grasp.residuals`: the residual
                of no contact is not defined; its zero would read as force closure).
        """
        if not grasp.active_indices:
            raise InvalidInput(f"{self.name}: no active contact, so no residual to evaluate")
        v, _ = self._vector(grasp, state)
        return 0.5 * float(v @ v)

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``-f`` (vector form, kept rows) or ``[-eps]`` (scalar form)."""
        v, _ = self._vector(grasp, state)
        if self.form == "scalar":
            return np.array([-0.5 * float(v @ v)])
        return -v[self._rows(grasp)]

    def compute_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """``J_f q~dot = -K f`` (vector form, kept rows) or the scalar form's row."""
        if self.form != "vector" or not type(self)._keeps(
            _ResidualTask, "compute_error", "compute_jacobian", "feedforward"
        ):
            return super().compute_rows(grasp, state)
        v, J = self._vector(grasp, state)  # the base rows from one look-up
        rows = self._rows(grasp)
        target = self.gain * -v[rows]
        return TaskRows(J[rows], target, target)

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``J_f`` (kept rows) or ``grad eps^T = (J_f^T f)^T`` (1, n)."""
        v, J = self._vector(grasp, state)
        if self.form == "scalar":
            return (J.T @ v).reshape(1, -1)
        return J[self._rows(grasp)]


class ForceResidualTask(_ResidualTask):
    """Drive ``f = sum_i n_i^o`` to zero (eq. 22), over the free ``xi`` of the active contacts.

    Args:
        gain: ``K_f`` (1/s).
        form: ``"vector"`` (``J_f q~dot = -K f``) or ``"scalar"`` (the paper's ``eps_f``).
        name: Name in the stack.
    """

    def __init__(self, gain: float = 10.0, form: str = "vector", name: str = "force_residual"):
        super().__init__(name, gain, form, 1.0)


class MomentResidualTask(_ResidualTask):
    """Drive ``m = sum_i c_i^o x n_i^o / L`` to zero (eq. 23).

    Args:
        gain: ``K_m`` (1/s).
        form: ``"vector"`` or ``"scalar"`` (the paper's ``eps_m``, with ``L = 1``).
        moment_scale: Characteristic length ``L`` (m) that makes ``m`` O(1).
        name: Name in the stack.
    """

    _moment = True

    def __init__(
        self,
        gain: float = 20.0,
        form: str = "vector",
        moment_scale: float = 0.05,
        name: str = "moment_residual",
    ):
        super().__init__(name, gain, form, moment_scale)
