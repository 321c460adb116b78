r"""The paper's three-layer task sequencing with smooth gains (eqs. 16-20, section IV-B).

Every control tick ``k`` (period ``T = dt``, time ``t``):

1. **Compute** the command ``x = qdot`` with the active stack through the augmented
   projection (eqs. 14, 21; :class:`~wbqp.hierarchy.AugmentedProjection`), each secondary
   term weighted by its gain ``rho_h``.
2. **Remove.** Predict ``q^ = q(k) + T x`` (eq. 16). If ``C(q^) >= C_bar`` (eq. 17) and
   (``require_increase``, default) ``C(q^) > C(q(k))``, the
   active task with the smallest ``P_h = ||N(J_h) (-grad C(q(k)))||`` (eq. 18) is removed:
   its null space keeps the least of the cost's descent direction, so it is the task that
   most blocks the cost decrease.
3. **Re-insert.** A removed task ``h`` comes back when the configuration it asks for is
   cheap: ``C(q(k) + J_h^+ e_h(k)) <= C_low`` (eqs. 19-20).

Gains move smoothly and always start from their current value (so a task leaving while
still fading in does not jump): removal at ``tau'`` gives ``rho(t) = rho(tau')
exp(-mu (t - tau'))``, insertion at ``tau`` gives ``rho(t) = 1 - (1 - rho(tau))
exp(-mu (t - tau))``. Both satisfy ``|d rho / dt| <= mu``, hence ``|Delta rho| <= mu dt`` per
tick. A removed task leaves the stack at once (it no longer enters the augmented Jacobians
of the tasks below it, nor the gradient's projector) but its own term keeps acting with its
decaying gain until ``rho`` falls below ``rho_floor``.

Defaults (the paper gives no numbers): ``C_bar = 1.0`` and ``C_low = 0.5`` (hysteresis
``C_low < C_bar`` avoids chattering; both in the units of ``C``), ``mu = 10 1/s`` (a 0.1 s
time constant, 0.23 s to fall to 10 %), ``dt = 2 ms`` (the paper's period), ``k_grad = 1``,
``rho_floor = 1e-4``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_scalar, as_vector
from ..errors import InvalidInput, UnknownTask
from .projection import AugmentedProjection, SecondaryTask

FloatArray = NDArray[np.float64]
Vector = Callable[[FloatArray], ArrayLike]


@dataclass(frozen=True)
class SupervisedTask:
    """A secondary task known to the sequencer through callables of the configuration.

    Attributes:
        name: Unique name (used in the event log).
        jacobian: ``q -> J_h(q)``, shape ``(k_h, n)``.
        error: ``q -> e_h(q)``, shape ``(k_h,)``.
        gain: ``K_h`` (scalar, vector or matrix; see :class:`SecondaryTask`).
        active: Whether the task starts in the stack (``rho = 1``) or out of it (``rho = 0``).
    """

    name: str
    jacobian: Vector
    error: Vector
    gain: float | ArrayLike = 1.0
    active: bool = True


@dataclass(frozen=True)
class SequencerEvent:
    """One removal or insertion.

    Attributes:
        time: Time of the event (s).
        task: Name of the task.
        action: ``"removed"`` or ``"inserted"``.
        cost: The cost that triggered it: ``C(q^)`` (eq. 17) for a removal,
            ``C(q + J_h^+ e_h)`` (eq. 19) for an insertion.
    """

    time: float
    task: str
    action: str
    cost: float


@dataclass(frozen=True)
class SequencerStep:
    """Output of one tick of :meth:`TaskSequencer.step`.

    Attributes:
        x: The command (joint rates) computed in layer 1.
        time: Time of the tick (s).
        rho: Gain of every task at this tick (the ones used for ``x``).
        active: Names of the tasks in the stack after this tick's decisions.
        predicted_cost: ``C(q + T x)`` (eq. 16-17).
        events: The events of this tick.
    """

    x: FloatArray
    time: float
    rho: dict[str, float]
    active: tuple[str, ...]
    predicted_cost: float
    events: tuple[SequencerEvent, ...]


class _Gain:
    """Smooth gain ``rho(t)``: an exponential started from its value at the last switch."""

    def __init__(self, active: bool) -> None:
        self.active = active
        self.tau = 0.0
        self.rho_tau = 1.0 if active else 0.0

    def value(self, t: float, mu: float) -> float:
        decay = float(np.exp(-mu * max(t - self.tau, 0.0)))
        if self.active:
            return 1.0 - (1.0 - self.rho_tau) * decay
        return self.rho_tau * decay

    def switch(self, t: float, mu: float, active: bool) -> None:
        self.rho_tau = self.value(t, mu)
        self.tau = t
        self.active = active


class TaskSequencer:
    """Three-layer supervisor of the secondary tasks (eqs. 16-20); see the module docstring.

    Args:
        main_jacobian: ``q -> J(q)`` of the main task (for the paper ``J~``).
        main_rhs: ``q -> rhs(q)`` of the main task (``G^T (v~_od + K_o e~_o)``).
        tasks: Secondary tasks in decreasing priority.
        cost: ``q -> C(q)`` (the paper's ``C_Sigma``).
        cost_gradient: ``q -> grad C(q)``, shape ``(n,)``.
        dt: Control period ``T`` (s) of the prediction ``q^ = q + T x`` (eq. 16).
        C_bar: Removal threshold of eq. 17.
        C_low: Re-insertion threshold of eq. 19 (``<= C_bar``).
        mu: Rate of the smooth gains (1/s).
        k_grad: Gain of the gradient term of eq. 21.
        projection: The law used in layer 1 (default: ``AugmentedProjection()``).
        rho_floor: A removed task stops contributing once its gain is below this.
        require_increase: Remove only while the command still drives the cost up
            (``C(q^) > C(q)``) as well as above ``C_bar``. Without it, eq. 17 keeps firing
            while a removed task fades out (its gain decays over ``~1/mu``) and empties the
            stack one task per tick; with it, a removal waits until the previous one has
            turned the cost around.

    Raises:
        InvalidInput: on duplicate task names, non-positive ``dt``/``mu`` or ``C_low > C_bar``.
    """

    def __init__(
        self,
        main_jacobian: Vector,
        main_rhs: Vector,
        tasks: Sequence[SupervisedTask],
        cost: Callable[[FloatArray], float],
        cost_gradient: Vector,
        *,
        dt: float = 2e-3,
        C_bar: float = 1.0,
        C_low: float = 0.5,
        mu: float = 10.0,
        k_grad: float = 1.0,
        projection: AugmentedProjection | None = None,
        rho_floor: float = 1e-4,
        require_increase: bool = True,
    ) -> None:
        names = [task.name for task in tasks]
        if len(set(names)) != len(names):
            raise InvalidInput(f"task names must be unique, got {names}")
        self.dt = as_scalar("dt", dt, positive=True)
        self.C_bar = as_scalar("C_bar", C_bar)
        self.C_low = as_scalar("C_low", C_low)
        if self.C_low > self.C_bar:
            raise InvalidInput(f"C_low ({C_low}) must not exceed C_bar ({C_bar})")
        self.mu = as_scalar("mu", mu, positive=True)
        self.k_grad = as_scalar("k_grad", k_grad)
        self.rho_floor = as_scalar("rho_floor", rho_floor, nonnegative=True)
        self.require_increase = bool(require_increase)
        self.main_jacobian = main_jacobian
        self.main_rhs = main_rhs
        self.tasks = tuple(tasks)
        self.cost = cost
        self.cost_gradient = cost_gradient
        self.projection = projection if projection is not None else AugmentedProjection()
        self._gains = {task.name: _Gain(task.active) for task in self.tasks}
        self._events: list[SequencerEvent] = []
        self._time = 0.0

    # ------------------------------------------------------------------ inspection
    @property
    def events(self) -> tuple[SequencerEvent, ...]:
        """Every event so far, in time order."""
        return tuple(self._events)

    @property
    def active(self) -> tuple[str, ...]:
        """Names of the tasks currently in the stack."""
        return tuple(task.name for task in self.tasks if self._gains[task.name].active)

    def rho(self, name: str, t: float | None = None) -> float:
        """Gain of task ``name`` at time ``t`` (default: the time of the next tick)."""
        if name not in self._gains:
            raise UnknownTask(name, self._gains)
        return self._gains[name].value(self._time if t is None else t, self.mu)

    # ------------------------------------------------------------------ one tick
    def step(self, q: ArrayLike, t: float | None = None) -> SequencerStep:
        """Run the three layers at configuration ``q`` and time ``t`` (default: ``k dt``).

        Returns:
            The command of layer 1 and the decisions of layers 2-3 (:class:`SequencerStep`).
        """
        q_arr = as_vector("q", q)
        t_now = self._time if t is None else float(t)
        mu = self.mu
        rho = {name: gain.value(t_now, mu) for name, gain in self._gains.items()}

        # Layer 1: the command with the current stack and gains.
        jacobians: dict[str, FloatArray] = {}
        errors: dict[str, FloatArray] = {}
        stack: list[SecondaryTask] = []
        for task in self.tasks:
            J_h = np.asarray(task.jacobian(q_arr), dtype=np.float64)
            e_h = np.asarray(task.error(q_arr), dtype=np.float64)
            jacobians[task.name], errors[task.name] = J_h, e_h
            if self._gains[task.name].active or rho[task.name] > self.rho_floor:
                in_stack = self._gains[task.name].active
                stack.append(
                    SecondaryTask(J_h, e_h, task.gain, rho[task.name], task.name, in_stack)
                )
        gradient = as_vector("cost_gradient(q)", self.cost_gradient(q_arr), q_arr.shape[0])
        result = self.projection.compute(
            self.main_jacobian(q_arr), self.main_rhs(q_arr), stack, gradient, self.k_grad
        )
        x = result.x

        # Layer 2: remove the task that blocks the cost decrease most (eqs. 16-18).
        new_events: list[SequencerEvent] = []
        predicted = float(self.cost(q_arr + self.dt * x))
        removed_now: str | None = None
        active = [task.name for task in self.tasks if self._gains[task.name].active]
        rising = predicted > float(self.cost(q_arr)) if self.require_increase else True
        if predicted >= self.C_bar and rising and active:
            scores = {
                name: float(
                    np.linalg.norm(self.projection.null_projector(jacobians[name]) @ -gradient)
                )
                for name in active
            }
            removed_now = min(active, key=lambda name: scores[name])
            self._gains[removed_now].switch(t_now, mu, active=False)
            new_events.append(SequencerEvent(t_now, removed_now, "removed", predicted))

        # Layer 3: re-insert a removed task whose own goal is cheap (eqs. 19-20).
        for task in self.tasks:
            gain = self._gains[task.name]
            if gain.active or task.name == removed_now:
                continue
            target = q_arr + self.projection.pinv(jacobians[task.name]) @ errors[task.name]
            reach_cost = float(self.cost(target))
            if reach_cost <= self.C_low:
                gain.switch(t_now, mu, active=True)
                new_events.append(SequencerEvent(t_now, task.name, "inserted", reach_cost))

        self._events.extend(new_events)
        self._time = t_now + self.dt
        return SequencerStep(
            x=x,
            time=t_now,
            rho=rho,
            active=self.active,
            predicted_cost=predicted,
            events=tuple(new_events),
        )
