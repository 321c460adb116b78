"""Bound the sliding speed of contact points on the object surface."""

from __future__ import annotations

import numpy as np

from .._validate import FloatArray, as_scalar
from ..model.grasp import Grasp
from ..model.kernels import ROW_FIELDS
from ..model.state import SystemState
from ..tasks.base import TaskRows
from .base import Constraint

_Layout = tuple[tuple[int, ...], tuple[tuple[int, int, int, tuple[tuple[int, int], ...]], ...]]
"""Speed columns in ``q~``; per sliding contact: index, position among the active contacts,
first ``eta`` column, free ``xi``."""


class ContactSpeed(Constraint):
    """Bound how fast the contact points slide and how fast their contact frames turn.

    Rows, for every active contact with free ``xi``:

    - ``|xidot_k| <= v_max`` for each free chart coordinate (chart units/s; m/s for an
      arc-length coordinate);
    - ``|Omega(xi) xidot|_j <= omega_max`` for each axis j of the contact frame's angular
      velocity relative to the object (rad/s), ``Omega`` as in eq. 9.

    The turn-rate bound is what keeps one explicit Euler step per tick exact enough where the
    curvature jumps (a C1 surface such as the rounded rectangle): the predicted frame
    rotation ``kappa udot dt`` is wrong by at most ``omega_max dt`` per tick there. A velocity
    bound is not a function of the configuration, so the projection law's cost is zero: only
    the hierarchy enforces it.

    Args:
        max_speed: ``v_max`` (> 0).
        max_turn_rate: ``omega_max`` (rad/s, > 0), or None for no turn-rate rows.
        name: Name in the stack.
    """

    def __init__(
        self,
        max_speed: float = 0.05,
        max_turn_rate: float | None = 0.75,
        name: str = "contact_speed",
    ):
        super().__init__(name, 0.0)
        self.max_speed = as_scalar(f"{name}.max_speed", max_speed, positive=True)
        self.max_turn_rate = (
            None
            if max_turn_rate is None
            else as_scalar(f"{name}.max_turn_rate", max_turn_rate, positive=True)
        )
        self._layouts: dict[int, tuple[Grasp, _Layout]] = {}

    def _layout(self, grasp: Grasp) -> _Layout:
        """The grasp's speed columns and sliding contacts (computed once per grasp)."""
        cached = self._layouts.get(id(grasp))
        if cached is not None and cached[0] is grasp:
            return cached[1]
        columns = tuple(grasp.robot.nv + j for j, (_, k) in enumerate(grasp.eta_layout) if k < 2)
        sliding = []
        for i in grasp.active_indices:
            free_xi = tuple((j, k) for j, k in enumerate(grasp.contacts[i].free) if k < 2)
            if free_xi:
                sliding.append((i, grasp.active_indices.index(i), grasp.eta_offsets[i], free_xi))
        layout = (columns, tuple(sliding))
        if len(self._layouts) > 16:
            self._layouts.clear()
        self._layouts[id(grasp)] = (grasp, layout)
        return layout

    def compute_rows(self, grasp: Grasp, state: SystemState, dt: float) -> TaskRows:
        """Speed rows (one per free ``xi``) and turn-rate rows (non-zero axes only)."""
        columns, sliding = self._layout(grasp)
        n_speed = len(columns)
        rows, cols, values = list(range(n_speed)), list(columns), [1.0] * n_speed
        m = n_speed
        if self.max_turn_rate is not None:
            # the grasp's kinematics of this state, when already evaluated, hold every Omega
            gk = state.cached("grasp", grasp)
            for i, r, offset, free_xi in sliding:
                if gk is not None and gk._kernel_rows is not None:  # the kernel's Omega
                    omega = gk._kernel_rows[r, ROW_FIELDS["omega"]].reshape(3, 2).tolist()
                elif gk is not None:
                    omega = gk.contacts[r]._omega
                else:
                    surface = grasp.contacts[i].surface
                    # Omega of surface.evaluate(xi), from the memoised geometry (same floats)
                    omega = surface._geometry_memo(surface.wrap(state.eta[i, :2])).omega
                for axis in omega:
                    entries = [(offset + j, axis[k]) for j, k in free_xi]
                    if max(abs(v) for _, v in entries) > 1e-12:
                        for col, v in entries:
                            rows.append(m)
                            cols.append(col)
                            values.append(v)
                        m += 1
        A = np.zeros((m, grasp.n))
        A[rows, cols] = values
        bound = np.empty(m)
        bound[:n_speed] = self.max_speed
        if m > n_speed:
            bound[n_speed:] = self.max_turn_rate
        return TaskRows(A, -bound, bound)

    def cost(self, grasp: Grasp, state: SystemState) -> float:
        """Zero: a velocity bound has no configuration cost."""
        return 0.0

    def cost_gradient(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Zeros (n,)."""
        return np.zeros(grasp.n)
