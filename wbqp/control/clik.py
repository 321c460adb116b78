"""Stage 1: closed-loop inverse kinematics with redundancy resolution (eqs. 12, 14, 21).

The controller keeps its own references ``q~_d = [q_d; eta_d]`` and ``dl_d = f_d / k``.
Each tick it builds the task stack at the reference state, resolves the redundancy with
either the strict QP hierarchy (``solver="hqp"``) or the paper's augmented projection with
task sequencing (``solver="projection"``), and integrates ``q~_d`` over one period (explicit
Euler, one solve per tick as a real-time controller runs; or RK4, whose stages re-evaluate
the stack, as the paper simulates).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_matrix, as_rotation, as_scalar, as_vector, check_options
from ..errors import InvalidInput, ScenarioError, SolverFailure, UnknownSolver, WbqpError
from ..hierarchy import AugmentedProjection, HierarchySolver, SupervisedTask, TaskSequencer
from ..model.grasp import Grasp
from ..model.state import SystemState
from ..scenario import Scenario, load_scenario
from ..tasks.base import Task
from .build import controller_parts, start_forces
from .phases import settle
from .stack import TaskStack

SOLVERS = ("hqp", "projection")
INTEGRATORS = ("euler", "rk4")
FAILURE_POLICIES = ("raise", "hold")
SEQUENCER_OPTIONS = ("C_bar", "C_low", "mu", "k_grad", "variant")
"""The keys of ``Controller(sequencer_options=...)``."""


@dataclass(frozen=True)
class Diagnostics:
    """What happened inside one tick of stage 1.

    Attributes:
        solver: ``"hqp"`` or ``"projection"``.
        backend: QP backend of the hierarchy (``"-"`` for the projection law).
        status: The solver's status (``"solved"``, ``"solved_after_retry"``,
            ``"solved_by_fallback"``, ``"projection"``) or ``"held: <reason>"`` when a failure
            was caught and the references held still.
        level_names: One name per priority level.
        level_violations: Violation norm of each level at the command (first RK stage).
        level_met: Whether each level was met (hqp) or its ``rho > 0.5`` (projection).
        task_activity: Per task, in stack order: ``rho`` (projection) or met 1/0 (hqp).
        constraint_violation: Largest violation of a hard constraint row by the command.
        solve_time: Wall time of the redundancy resolution in the tick (s), all stages.
        events: Solver retries/fallbacks and sequencer insertions/removals.
    """

    solver: str
    backend: str
    status: str
    level_names: tuple[str, ...]
    level_violations: FloatArray
    level_met: np.ndarray
    task_activity: dict[str, float]
    constraint_violation: float
    solve_time: float
    events: tuple[str, ...] = ()


@dataclass(frozen=True)
class Command:
    """Stage 1's output for one tick: references for stage 2.

    Attributes:
        time: Time at the end of the tick (s).
        q: Joint position references ``q_d`` (nq,) (rad).
        qdot: Joint velocity references ``qdot_d`` (nv,) (rad/s).
        eta: Contact variable references (N, 5) (NaN for inactive contacts).
        eta_rate: Rates of the free contact variables, in ``q~`` order.
        forces: Desired normal forces ``f_d`` (N,) (N); 0 for inactive contacts.
        state: The reference state after the tick.
        diagnostics: See :class:`Diagnostics`.
    """

    time: float
    q: FloatArray
    qdot: FloatArray
    eta: FloatArray
    eta_rate: FloatArray
    forces: FloatArray
    state: SystemState
    diagnostics: Diagnostics = field(repr=False)


class Controller:
    """Stage-1 controller: ``step()`` returns the references of the next tick.

    Args:
        grasp: The grasp (robot, contacts, which are active).
        stack: The task stack; its first priority level is the main task.
        solver: ``"hqp"`` (strict QP hierarchy, hard constraints) or ``"projection"`` (the
            paper's augmented projection with task sequencing).
        backend: QP backend of the hierarchy (see :func:`wbqp.hierarchy.available_backends`).
        dt: Control period ``T`` (s).
        integrator: ``"euler"`` (one solve per tick) or ``"rk4"``.
        on_failure: ``"raise"`` a :class:`~wbqp.errors.SolverFailure`, or ``"hold"`` the
            references still for the tick and report it in the diagnostics.
        solver_options: Keyword arguments of :class:`~wbqp.hierarchy.HierarchySolver`.
        sequencer_options: ``C_bar``, ``C_low``, ``mu``, ``k_grad``, ``variant`` of the
            projection law and its supervisor (eqs. 16-21).
        max_hold_time: With ``on_failure="hold"``: the longest time (s) the references may
            be held in a row; the tick that would hold longer raises
            :class:`~wbqp.errors.SolverFailure` instead (default: no limit).

    Raises:
        UnknownSolver: for a solver name other than ``"hqp"``/``"projection"``.
        InvalidInput: for an unknown integrator or failure policy, an unknown key of
            ``solver_options`` or ``sequencer_options`` (listing the known ones), or a
            ``dt`` that is not a finite number > 0.
    """

    def __init__(
        self,
        grasp: Grasp,
        stack: TaskStack,
        solver: str = "hqp",
        backend: str = "proxqp",
        dt: float = 0.002,
        integrator: str = "euler",
        on_failure: str = "raise",
        solver_options: dict[str, Any] | None = None,
        sequencer_options: dict[str, Any] | None = None,
        max_hold_time: float = float("inf"),
    ):
        if solver not in SOLVERS:
            raise UnknownSolver(solver, SOLVERS)
        if integrator not in INTEGRATORS:
            raise InvalidInput(f"unknown integrator {integrator!r} (known: euler, rk4)")
        if on_failure not in FAILURE_POLICIES:
            raise InvalidInput(f"unknown on_failure {on_failure!r} (known: raise, hold)")
        if solver == "projection" and grasp.robot.nq != grasp.robot.nv:
            raise InvalidInput(
                "solver='projection' integrates q~ as a vector and needs nq == nv; robot "
                f"{grasp.robot.name!r} has nq={grasp.robot.nq}, nv={grasp.robot.nv} "
                "(a free flyer): use solver='hqp'"
            )
        self.grasp = grasp
        self.stack = stack
        self.solver = solver
        self.backend = backend if solver == "hqp" else "-"
        self.dt = as_scalar("dt", dt, positive=True)
        self.stack.dt = self.dt
        self.integrator = integrator
        self.on_failure = on_failure
        self.max_hold_time = (
            float("inf")
            if max_hold_time == float("inf")
            else as_scalar("max_hold_time", max_hold_time, positive=True)
        )
        self._held_time = 0.0  # references held in a row (s)
        self._hqp = HierarchySolver(backend, **(solver_options or {})) if solver == "hqp" else None
        options = dict(sequencer_options or {})
        check_options("Controller sequencer_options", options, SEQUENCER_OPTIONS)
        self._projection = AugmentedProjection(variant=options.pop("variant", "successive"))
        self._sequencer_options = {"C_bar": 1.0, "C_low": 0.5, "mu": 10.0, "k_grad": 1.0}
        self._sequencer_options.update(options)
        self._sequencer: TaskSequencer | None = None
        self._sequencer_revision = -1
        self._base: SystemState | None = None
        self._memo: (
            tuple[SystemState, dict[bytes, SystemState], dict[tuple[int, Any], Any]] | None
        ) = None
        self._forces = np.zeros(len(grasp.contacts))
        self._state: SystemState | None = None
        self.phases: Any = None
        """Optional phase supervisor: ``phases.update(t, controller)`` runs before each tick."""

    @classmethod
    def from_scenario(
        cls,
        scenario: Any,
        solver: str = "hqp",
        backend: str = "proxqp",
        integrator: str | None = None,
    ) -> Controller:
        """The controller of a scenario (a name, a path or a loaded ``Scenario``), at its start.

        It carries the scenario's phase supervisor in :attr:`phases`. The same as
        :func:`build_controller` (with ``cls`` built: a subclass gets its own class).
        """
        return build_controller(
            scenario, solver=solver, backend=backend, integrator=integrator, controller_class=cls
        )

    @property
    def hierarchy_solver(self) -> Any:
        """The hierarchy solver of ``solver="hqp"`` (None for the projection law)."""
        return self._hqp

    def use_hierarchy_solver(self, solver: Any, name: str) -> None:
        """Replace the hierarchy solver by any object with ``solve(levels, constraints)``.

        The object must return a :class:`~wbqp.hierarchy.Solution` (or the same fields) and
        have ``reset()``; ``name`` becomes :attr:`backend` in the diagnostics and records.
        Benchmarks use it to run external references and weighted QPs in the same loop.

        Raises:
            InvalidInput: for the projection law, or an object without ``solve``/``reset``.
        """
        if self._hqp is None:
            raise InvalidInput("use_hierarchy_solver needs solver='hqp'")
        if not (
            callable(getattr(solver, "solve", None)) and callable(getattr(solver, "reset", None))
        ):
            raise InvalidInput(f"{type(solver).__name__} has no solve() and reset() methods")
        self._hqp = solver
        self.backend = str(name)

    # -- references ------------------------------------------------------------------------------

    @property
    def state(self) -> SystemState:
        """The current reference state ``(q_d, eta_d, dl_d, object reference)``."""
        if self._state is None:
            raise InvalidInput("the controller has no state yet: call reset() first")
        return self._state

    def reset(
        self,
        q: ArrayLike,
        object_rotation: ArrayLike | None = None,
        object_position: ArrayLike | None = None,
        eta: ArrayLike | None = None,
        forces: ArrayLike | None = None,
        time: float = 0.0,
        allow_outside_limits: bool = False,
    ) -> SystemState:
        """Start from joint positions ``q``; ``eta`` from the geometry unless given.

        Args:
            q: Joint positions (nq,) (rad), inside the robot's position limits.
            object_rotation: Object reference orientation, a rotation matrix (default: I).
            object_position: Object reference position (3,) (m) (default: 0).
            eta: Contact variables (N, 5) (default: from the geometry); NaN allowed only
                for inactive contacts.
            forces: Desired normal forces (N,) (N), each >= 0 (default: unchanged).
            time: Start time (s), finite.
            allow_outside_limits: Accept a ``q`` outside the position limits (the joint
                limit constraints then push it back in, if the stack has them).

        Returns:
            The initial reference state.

        Raises:
            InvalidInput: for a wrong size or a non-finite entry; a joint outside its limits
                (naming the joint, its value and its limits) unless ``allow_outside_limits``;
                an ``object_rotation`` that is not a rotation; a negative force.
        """
        n = len(self.grasp.contacts)
        time = as_scalar("time", time)
        forces_arr = None if forces is None else _check_forces(as_vector("forces", forces, n))
        R = (
            np.eye(3)
            if object_rotation is None
            else as_rotation("object_rotation", object_rotation)
        )
        p = (
            np.zeros(3)
            if object_position is None
            else as_vector("object_position", object_position, 3)
        )
        robot = self.grasp.robot
        q_arr = as_vector("q", q, robot.nq)
        robot.check_configuration(q_arr)
        problem = None if allow_outside_limits else limits_problem(robot, q_arr)
        if problem is not None:
            raise InvalidInput(
                f"q: {problem}; pass allow_outside_limits=True to start there anyway"
            )
        if eta is not None:
            eta = np.asarray(eta, dtype=float)
            if eta.shape != (n, 5):
                raise InvalidInput(f"eta must have shape ({n}, 5), got {eta.shape}")
        if forces_arr is not None:
            self._forces = forces_arr
        eta_arr = self.grasp.initial_eta(q_arr, R, p) if eta is None else eta
        self._state = SystemState.create(q_arr, eta_arr, self._compressions(), R, p, time=time)
        self._sequencer = None
        if self._hqp is not None:
            self._hqp.reset()
        self._warm_up_rows()
        return self._state

    def _warm_up_rows(self) -> None:
        """Compile (once per install) or load the row assembly's kernels before any tick.

        numba compiles a kernel for the argument types of its first call: the stack's rows
        are assembled once here, at a copy of the start state (its own cache; the robot's
        kinematics invalidated after), so that the first tick does not pay for it. Errors
        are left to that tick to report.
        """
        from ..model import kernels

        if not kernels.ENABLED:
            return
        if not kernels.compiled_here() and not kernels.cache_is_warm():
            print(kernels.COMPILE_NOTE, file=sys.stderr, flush=True)
        try:
            self.stack.solver_levels(self.grasp, self.state.replace())
        except WbqpError:
            pass
        finally:
            self.grasp.robot.invalidate()

    @property
    def desired_forces(self) -> FloatArray:
        """Desired normal forces ``f_d`` (N,) (N) of every contact."""
        return self._forces.copy()

    def set_desired_forces(self, forces: ArrayLike) -> None:
        """Desired normal forces ``f_d`` (N,) (N), each >= 0; the pads' ``dl_d = f_d / k``.

        Raises:
            InvalidInput: for a wrong size, a non-finite or a negative force.
        """
        self._forces = _check_forces(as_vector("forces", forces, len(self.grasp.contacts)))
        self._state = self.state.replace(compression=self._compressions())

    def set_object_reference(
        self, rotation: ArrayLike, position: ArrayLike, velocity: ArrayLike | None = None
    ) -> None:
        """Desired object pose (and twist) tracked by the main task."""
        self._state = self.state.with_object_reference(
            as_matrix("rotation", rotation, (3, 3)),
            as_vector("position", position, 3),
            np.zeros(6) if velocity is None else as_vector("velocity", velocity, 6),
        )

    def set_grasp(self, grasp: Grasp) -> None:
        """Change the active contacts or their types.

        A contact that stays active keeps its ``eta`` (a type change only freezes or frees
        entries), so the object pose error through it does not jump; a contact that becomes
        active gets ``eta`` from the current reference geometry (:meth:`Grasp.initial_eta`).
        """
        if grasp.robot is not self.grasp.robot or len(grasp.contacts) != len(self.grasp.contacts):
            raise InvalidInput("set_grasp needs a grasp of the same robot and contacts")
        s = self.state
        fresh = grasp.initial_eta(s.q, s.object_rotation, s.object_position, previous=s.eta)
        kept = np.array([was and now for was, now in zip(self.grasp.active, grasp.active)])
        eta = np.where(kept[:, None], s.eta, fresh)
        self.grasp = grasp
        self._state = s.replace(eta=eta)
        self._sequencer = None  # its task sizes follow the grasp

    def _compressions(self) -> FloatArray:
        return np.array([f / c.stiffness for f, c in zip(self._forces, self.grasp.contacts)])

    # -- one tick -----------------------------------------------------------------------------

    def step(self, t: float | None = None) -> Command:
        """Resolve the redundancy at the reference state and integrate one period.

        Args:
            t: Time of the tick (s, finite; default: the state's time).

        Returns:
            The :class:`Command` for the end of the tick.

        Raises:
            InvalidInput: for a ``t`` that is not a finite number.
            SolverFailure: when the solver fails and ``on_failure="raise"``.
        """
        state = self.state
        if t is not None:
            state = state.replace(time=as_scalar("t", t))
        # contacts near an Euler singularity or a chart's edge change coordinates between
        # ticks (never inside a Runge-Kutta step); planar contact types never do
        grasp, state = self.grasp.rebased(state)
        if grasp is not self.grasp:
            self.grasp, self._state = grasp, state
        dt = self.dt
        started = time.perf_counter()
        try:
            rate, diagnostics = self._rate(state, first=True)
            if self.integrator == "rk4":
                k2, _ = self._rate(self._shift(state, 0.5 * dt * rate), first=False)
                k3, _ = self._rate(self._shift(state, 0.5 * dt * k2), first=False)
                k4, _ = self._rate(self._shift(state, dt * k3), first=False)
                rate = (rate + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
        except WbqpError as exc:
            if self.on_failure == "raise":
                raise
            rate = np.zeros(grasp.n)
            diagnostics = self._held(f"held: {exc}", state.time)
        # defensive: never integrate a non-finite rate (a finite sum: every entry is finite)
        if not (math.isfinite(float(rate.sum())) or bool(np.isfinite(rate).all())):
            if self.on_failure == "raise":
                raise SolverFailure(f"{self.solver} produced a non-finite rate at t = {state.time}")
            rate = np.zeros(grasp.n)
            diagnostics = self._held("held: non-finite rate", state.time)
        if not diagnostics.status.startswith("held"):
            self._held_time = 0.0
        elapsed = time.perf_counter() - started
        diagnostics = _with_time(diagnostics, elapsed)
        new_state = grasp.integrate(state, dt * rate).replace(time=state.time + dt)
        self._state = new_state
        nv = grasp.robot.nv
        eta = new_state.eta.copy()
        if not all(grasp.active):
            eta[[i for i in range(len(grasp.contacts)) if not grasp.active[i]]] = np.nan
        forces = np.where(grasp.active, self._forces, 0.0)
        return Command(
            new_state.time,
            new_state.q.copy(),
            rate[:nv].copy(),
            eta,
            rate[nv:].copy(),
            forces,
            new_state,
            diagnostics,
        )

    def _shift(self, state: SystemState, delta: FloatArray) -> SystemState:
        return self.grasp.integrate(state, delta)

    def _rate(self, state: SystemState, first: bool) -> tuple[FloatArray, Diagnostics]:
        if self._hqp is not None:
            return self._hqp_rate(state)
        return self._projection_rate(state, first)

    def _hqp_rate(self, state: SystemState) -> tuple[FloatArray, Diagnostics]:
        assert self._hqp is not None
        levels, hard = self.stack.solver_levels(self.grasp, state)
        try:
            solution = self._hqp.solve(levels, hard)
        except SolverFailure as failure:  # retried once from a cold start, then it holds
            self._hqp.reset()
            solution = self._hqp.solve(levels, hard)
            solution = replace(
                solution,
                status="solved_after_retry",
                events=(*solution.events, f"retried cold after: {failure}"),
            )
        activity = {}
        for level, met in zip(levels, solution.met):
            value = float(met)
            for name in level.name.split("+"):
                activity[name] = value
        return solution.x, Diagnostics(
            "hqp",
            self.backend,
            solution.status,
            tuple(lv.name for lv in levels),
            solution.violations,
            solution.met,
            activity,
            solution.constraint_violation,
            solution.solve_time,
            solution.events,
        )

    # -- the paper's law with its supervisor ---------------------------------------------------

    def _projection_rate(self, state: SystemState, first: bool) -> tuple[FloatArray, Diagnostics]:
        self._base = state
        if self._sequencer is None or self._sequencer_revision != self.stack.revision:
            self._sequencer = self._make_sequencer()
            self._sequencer_revision = self.stack.revision
        sequencer = self._sequencer
        x_ext = self.grasp.pack(state)
        if first:
            result = sequencer.step(x_ext, state.time)
            J, rhs = self._rows_of(x_ext, "main", lambda s: self.stack.main_rows(self.grasp, s))
            rate, rho, events = (
                result.x,
                result.rho,
                tuple(
                    f"t={e.time:.3f}s {e.action} {e.task} (cost {e.cost:.3g})"
                    for e in result.events
                ),
            )
        else:
            rho = {t.name: sequencer.rho(t.name, state.time) for t in sequencer.tasks}
            inputs = self.stack.projection_inputs(self.grasp, state, rho)
            k_grad = float(self._sequencer_options["k_grad"])
            rate = self._projection.compute(
                inputs.J, inputs.rhs, inputs.tasks, inputs.gradient, k_grad
            ).x
            events = ()
            J, rhs = inputs.J, inputs.rhs
        main_violation = float(np.linalg.norm(J @ rate - rhs))
        groups = self.stack.active_groups()
        names = tuple("+".join(t.name for t in g) for g in groups)
        violations = np.array([main_violation] + [0.0] * (len(names) - 1))
        met = np.array([main_violation <= 1e-6] + [rho.get(name, 1.0) > 0.5 for name in names[1:]])
        activity = {t.name: float(rho.get(name, 1.0)) for name, g in zip(names, groups) for t in g}
        return rate, Diagnostics(
            "projection", "-", "projection", names, violations, met, activity, 0.0, 0.0, events
        )

    def _base_state(self) -> SystemState:
        assert self._base is not None
        return self._base

    def _state_of(self, x_ext: FloatArray) -> SystemState:
        assert self._base is not None
        # The sequencer evaluates x, x + T xdot, x again (and the re-insertion targets):
        # keep a few states per base so that none of them is rebuilt (and re-evaluated).
        if self._memo is None or self._memo[0] is not self._base:
            self._memo = (self._base, {}, {})
        states = self._memo[1]
        key = np.asarray(x_ext, dtype=float).tobytes()
        s = states.get(key)
        if s is None:
            if len(states) >= 8:
                states.clear()
                self._memo[2].clear()
            s = self.grasp.unpack(self._base, np.asarray(x_ext, dtype=float))
            states[key] = s
        return s

    def _rows_of(self, x_ext: FloatArray, tag: Any, compute: Any) -> Any:
        """``compute(state)`` at the state of ``x_ext``, once per state and ``tag`` (per tick).

        The sequencer asks for a task's Jacobian and error separately (and for the main rows
        twice); the memo lives only as long as the states of the current base state.
        """
        s = self._state_of(x_ext)
        assert self._memo is not None
        rows = self._memo[2]
        hit = rows.get((id(s), tag))
        if hit is None or hit[0] is not s:
            hit = (s, compute(s))
            rows[(id(s), tag)] = hit
        return hit[1]

    def _make_sequencer(self) -> TaskSequencer:
        grasp, stack = self.grasp, self.stack
        groups = stack.active_groups()

        def main_rows(x: FloatArray) -> tuple[FloatArray, FloatArray]:
            return self._rows_of(x, "main", lambda s: stack.main_rows(grasp, s))

        def group_rows(x: FloatArray, group: tuple[Task, ...]) -> Any:
            return self._rows_of(x, group, lambda s: stack.group_task(grasp, s, group))

        def supervised(group: tuple[Task, ...]) -> SupervisedTask:
            name = "+".join(t.name for t in group)
            gains = stack.group_task(grasp, self._base_state(), group)[2]
            return SupervisedTask(
                name,
                lambda x: group_rows(x, group)[0],
                lambda x: group_rows(x, group)[1],
                gains,
            )

        options = self._sequencer_options
        return TaskSequencer(
            lambda x: main_rows(x)[0],
            lambda x: main_rows(x)[1],
            [supervised(g) for g in groups[1:]],
            lambda x: stack.total_cost(grasp, self._state_of(x)),
            lambda x: stack.total_cost_gradient(grasp, self._state_of(x)),
            dt=self.dt,
            C_bar=float(options["C_bar"]),
            C_low=float(options["C_low"]),
            mu=float(options["mu"]),
            k_grad=float(options["k_grad"]),
            projection=self._projection,
        )

    def _held(self, status: str, time: float) -> Diagnostics:
        """The diagnostics of a held tick, or SolverFailure past :attr:`max_hold_time`."""
        self._held_time += self.dt
        if self._held_time > self.max_hold_time * (1.0 + 1e-9):
            self._held_time = 0.0
            raise SolverFailure(
                f"stage 1 held its references for more than max_hold_time = "
                f"{self.max_hold_time:g} s (up to t = {time + self.dt:.4f} s; last: {status})"
            )
        names = self.stack.level_names
        return Diagnostics(
            self.solver,
            self.backend,
            status,
            names,
            np.full(len(names), np.nan),
            np.zeros(len(names), dtype=bool),
            {},
            float("nan"),
            0.0,
            (status,),
        )


def _check_forces(forces: FloatArray) -> FloatArray:
    """Normal forces push: refuse a negative one, naming its contact index."""
    if (forces < 0.0).any():
        i = int(np.argmax(forces < 0.0))
        raise InvalidInput(f"forces must be >= 0 N, got forces[{i}] = {forces[i]}")
    return forces


def limits_problem(robot: Any, q: FloatArray) -> str | None:
    """What puts ``q`` outside the robot's position limits (naming the joint), or None."""
    lower, upper = robot.lower_limits, robot.upper_limits
    outside = np.flatnonzero((q < lower) | (q > upper))
    if outside.size == 0:
        return None
    i = int(outside[0])
    name = next((j for j in robot.joint_names if robot.joint_q_index(j) == i), f"q[{i}]")
    more = f" ({outside.size - 1} more joints outside theirs)" if outside.size > 1 else ""
    return (
        f"joint {name!r} (q[{i}]) = {q[i]:.6g} is outside its limits "
        f"[{lower[i]:.6g}, {upper[i]:.6g}]{more}"
    )


def build_controller(
    scenario: Any,
    solver: str = "hqp",
    backend: str = "proxqp",
    integrator: str | None = None,
    *,
    controller_class: type[Controller] | None = None,
) -> Controller:
    """The controller of a scenario, at its start, with its phase supervisor.

    Builds the parts (:func:`wbqp.control.build.controller_parts`: robot, grasp, stack,
    options, phase supervisor), checks the start configuration, resets the controller there
    with the contacts' start forces, makes the start exact (:func:`~wbqp.control.phases.settle`:
    the main task alone moves the robot until the object pose through the active contacts
    equals the reference) and starts the phase script (:attr:`Controller.phases`).

    Args:
        scenario: A bundled scenario's name, a path, or a loaded
            :class:`~wbqp.scenario.Scenario`.
        solver: ``"hqp"`` or ``"projection"``.
        backend: QP backend of the hierarchy.
        integrator: ``"euler"`` or ``"rk4"`` (default: the scenario's).
        controller_class: The class built (default :class:`Controller`).

    Raises:
        ScenarioError: for a ``start_q`` of the wrong length, or outside the joint limits
            unless ``robot.allow_outside_limits``; for what :meth:`Scenario.load_robot
            <wbqp.scenario.Scenario.load_robot>` and
            :func:`~wbqp.control.build.build_grasp` refuse.
    """
    loaded = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    parts = controller_parts(loaded, solver=solver, backend=backend, integrator=integrator)
    controller = (controller_class or Controller)(parts.grasp, parts.stack, **parts.options)
    robot, start = parts.robot, loaded.start_q
    if start.shape != (robot.nq,):
        raise ScenarioError(
            f"{loaded.path}: robot.start_q must have {robot.nq} numbers (the "
            f"coordinates of {robot.name!r}), got {start.size}"
        )
    allow = bool(loaded["robot"]["allow_outside_limits"])
    problem = None if allow else limits_problem(robot, start)
    if problem is not None:
        raise ScenarioError(
            f"{loaded.path}: robot.start_q: {problem}; set "
            "robot.allow_outside_limits = true to start there anyway"
        )
    R, p = loaded.object_pose()
    controller.reset(start, R, p, forces=start_forces(loaded), allow_outside_limits=allow)
    settle(controller)
    controller.phases = parts.supervisor
    parts.supervisor.start(controller)
    return controller


def _with_time(d: Diagnostics, elapsed: float) -> Diagnostics:
    return Diagnostics(
        d.solver,
        d.backend,
        d.status,
        d.level_names,
        d.level_violations,
        d.level_met,
        d.task_activity,
        d.constraint_violation,
        elapsed,
        d.events,
    )
