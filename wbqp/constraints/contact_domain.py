"""Contact variables inside their chart domain and away from ``theta2 = +-pi/2`` singularity."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import FloatArray, as_scalar
from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.robot import IntArray
from ..model.state import SystemState
from ..tasks.base import TaskRows
from ._common import band_excess, check_dt, check_gain, exponential_band_cost
from .base import Constraint

_THETA2 = 3
_ALL_ANGLES = (2, 3, 4)


@dataclass(frozen=True)
class _Bounded:
    """One bounded free contact variable: its column in ``q~`` and its safe band."""

    column: int
    contact: int
    entry: int  # index into eta
    lower: float
    upper: float
    scale: float  # the margin, which normalises the cost's excess


@dataclass(frozen=True)
class _Plan:
    """The bounded variables of one grasp as arrays (read-only), for every tick's rows."""

    variables: tuple[_Bounded, ...]
    contacts: IntArray  # eta row and entry of each variable
    entries: IntArray
    columns: IntArray  # its column in q~
    lower: FloatArray
    upper: FloatArray
    scale: FloatArray
    matrix: FloatArray  # the rows' A: one 1 per row, on the variable's column


class ContactDomain(Constraint):
    """Keep free ``xi`` inside their chart and ``|theta2|`` away from ``pi/2``.

    For every active contact and every free ``xi`` entry on a non-periodic chart axis
    (``Surface.axes``; e.g. the height ``v`` of an extruded surface when it is free), the
    safe band is ``[axis.lower + margin, axis.upper - margin]`` (m or rad, the chart's unit).
    Where all three angles are free (``ContactType.SLIDING`` / ``FIXED``), ``det H = cos
    theta2`` must stay away from 0: the band of ``theta2`` is ``|theta2| <= pi/2 -
    theta2_margin`` (rad). Planar contacts free ``theta2`` alone and have no singularity.

    Hard rows, one per bounded variable ``x`` on its own ``eta`` column (velocity damper):
    ``gain (lower - x)/dt <= xdot <= gain (upper - x)/dt``; consistent and feasible for any
    ``x`` (outside the band both bounds point back into it).

    Cost: with the normalised excess ``t = e / margin`` (``e`` the signed distance beyond the
    safe band, 0 inside; ``t = +-1`` at the chart boundary or at ``theta2 = +-pi/2``),
    ``c = k (exp(delta t^2) - 1)``: zero inside the band, C1 at its edge, growing fast
    towards the domain boundary (a smooth, finite barrier; the hard rows do the blocking).
    Gradient: ``2 k delta t exp(delta t^2) / margin`` on the variable's column.

    Args:
        margin: Margin ``m`` of the chart coordinates (chart units, m here), > 0.
        theta2_margin: Margin of ``theta2`` from ``+-pi/2`` (rad), in (0, pi/2).
        gain: Damper gain in (0, 1].
        k: Cost gain.
        delta: Cost steepness (dimensionless: ``t`` is normalised).
        weight: ``gamma_c`` in ``C_Sigma`` (eq. 15).
        name: Name in the stack.

    Raises:
        InvalidInput: on a non-positive margin, or (at use) a margin that leaves an empty
            band on some chart axis.
    """

    def __init__(
        self,
        margin: float = 0.002,
        theta2_margin: float = 0.1,
        gain: float = 0.2,
        k: float = 1.0,
        delta: float = 2.0,
        weight: float = 1.0,
        name: str = "contact_domain",
    ):
        super().__init__(name, weight)
        self.margin = as_scalar(f"{name}.margin", margin, positive=True)
        self.theta2_margin = as_scalar(f"{name}.theta2_margin", theta2_margin, positive=True)
        if self.theta2_margin >= math.pi / 2:
            raise InvalidInput(f"{name}.theta2_margin must be < pi/2, got {self.theta2_margin}")
        self.gain = check_gain(f"{name}.gain", gain)
        self.k = as_scalar(f"{name}.k", k, nonnegative=True)
        self.delta = as_scalar(f"{name}.delta", delta, positive=True)
        self._plans: dict[int, tuple[Grasp, _Plan]] = {}

    def bounded_variables(self, grasp: Grasp) -> tuple[_Bounded, ...]:
        """The bounded free variables of a grasp (computed once per grasp)."""
        return self._plan(grasp).variables

    def _plan(self, grasp: Grasp) -> _Plan:
        cached = self._plans.get(id(grasp))
        if cached is not None and cached[0] is grasp:
            return cached[1]
        out = []
        half = math.pi / 2 - self.theta2_margin
        for i in grasp.active_indices:
            contact = grasp.contacts[i]
            start = grasp.eta_offsets[i]
            free = contact.free
            for position, entry in enumerate(free):
                column = start + position
                if entry < 2:
                    axis = contact.surface.axes[entry]
                    if axis.periodic:
                        continue
                    lower, upper = axis.lower + self.margin, axis.upper - self.margin
                    if lower > upper:
                        raise InvalidInput(
                            f"{self.name}.margin = {self.margin} leaves no band on axis "
                            f"{axis.name!r} [{axis.lower}, {axis.upper}] of {contact.tip}"
                        )
                    out.append(_Bounded(column, i, entry, lower, upper, self.margin))
                elif entry == _THETA2 and all(a in free for a in _ALL_ANGLES):
                    out.append(_Bounded(column, i, entry, -half, half, self.theta2_margin))
        columns = np.array([b.column for b in out], dtype=np.intp)
        matrix = np.zeros((len(out), grasp.n))
        matrix[np.arange(len(out)), columns] = 1.0
        plan = _Plan(
            tuple(out),
            np.array([b.contact for b in out], dtype=np.intp),
            np.array([b.entry for b in out], dtype=np.intp),
            columns,
            np.array([b.lower for b in out], dtype=float),
            np.array([b.upper for b in out], dtype=float),
            np.array([b.scale for b in out], dtype=float),
            matrix,
        )
        for array in (plan.contacts, plan.entries, columns, plan.lower, plan.upper, matrix):
            array.setflags(write=False)
        plan.scale.setflags(write=False)
        if len(self._plans) > 16:
            self._plans.clear()
        self._plans[id(grasp)] = (grasp, plan)
        return plan

    def _values(self, grasp: Grasp, state: SystemState) -> tuple[_Plan, FloatArray]:
        plan = self._plan(grasp)
        return plan, np.asarray(state.eta[plan.contacts, plan.entries], dtype=float)

    def compute_rows(self, grasp: Grasp, state: SystemState, dt: float) -> TaskRows:
        """Damper rows ``gain (lower - x)/dt <= xdot <= gain (upper - x)/dt`` per variable."""
        dt = check_dt(dt)
        plan, x = self._values(grasp, state)
        return TaskRows(
            plan.matrix, self.gain * (plan.lower - x) / dt, self.gain * (plan.upper - x) / dt
        )

    def cost(self, grasp: Grasp, state: SystemState) -> float:
        """``sum k (exp(delta t^2) - 1)`` over the bounded variables (zero inside the band)."""
        plan, x = self._values(grasp, state)
        excess = band_excess(x, plan.lower, plan.upper) / plan.scale
        value, _ = exponential_band_cost(excess, self.k, self.delta)
        return float(value.sum())

    def cost_gradient(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Exact gradient over ``q~`` (n,): non-zero only on the bounded ``eta`` columns."""
        plan, x = self._values(grasp, state)
        excess = band_excess(x, plan.lower, plan.upper) / plan.scale
        _, slope = exponential_band_cost(excess, self.k, self.delta)
        gradient = np.zeros(grasp.n)
        gradient[plan.columns] = slope / plan.scale
        return gradient
