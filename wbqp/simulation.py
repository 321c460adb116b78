"""Closed-loop simulation: controller and plant, tick by tick, into a :class:`Record`."""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
import sys
import time
from collections.abc import Callable
from importlib import metadata
from typing import Any, NamedTuple, Protocol

import numpy as np

from ._validate import Field
from .constraints import JointLimits, ObjectClearance
from .control.clik import Command, Controller
from .control.stage2 import Stage2Controller, run_tick
from .errors import InvalidInput, WbqpError
from .faults import FaultInjector, FaultPlan
from .interrupts import StopSignals, signal_name
from .model.rotations import matrix_from_quaternion, quaternion_from_matrix
from .plants.kinematic import Measurement
from .record import Record
from .tasks import PalmDistanceTask


class Plant(Protocol):
    """What :func:`simulate` needs of a plant."""

    name: str

    def apply(self, command: Command) -> None:
        """Apply stage 1's command for one period (and step the plant)."""

    def measure(self) -> Measurement:
        """The plant's measurement after the last step."""


Hook = Callable[[float, Controller], None]

MAX_TICKS = 1_000_000
"""Default cap on the ticks of one run (``max_ticks``): about 17 min at 1 ms per tick."""

DURATION = Field("number", exclusive_minimum=0.0, unit="s")
"""What ``duration`` may be."""

TICK_CAP = Field("integer", minimum=1)
"""What ``max_ticks`` may be."""

ERROR_POLICY = Field("choice", choices=("raise", "stop"))
"""What ``on_controller_error`` may be."""


def tick_count(
    duration: Any,
    dt: float,
    max_ticks: Any = MAX_TICKS,
    names: tuple[str, str] = ("duration", "max_ticks"),
) -> int:
    """Whole ticks of ``dt`` covering ``duration``, checked against the cap ``max_ticks``.

    Args:
        duration: Simulated time (s).
        dt: Control period (s).
        max_ticks: Largest number of ticks allowed.
        names: What the caller calls ``duration`` and ``max_ticks``, for messages
            (``("--duration", "--max-ticks")`` on the command line).

    Raises:
        InvalidInput: if ``duration`` is not a finite number > 0, ``max_ticks`` not an int
            >= 1, or the run would take more than ``max_ticks`` ticks (the message gives
            the count and how to raise the cap).
    """
    duration_name, cap_name = names
    DURATION.check(duration_name, duration)
    TICK_CAP.check(cap_name, max_ticks)
    exact = float(duration) / float(dt)
    if exact > max_ticks:
        raise InvalidInput(
            f"{duration_name} = {float(duration):g} s at dt = {dt:g} s is {exact:.4g} ticks, "
            f"more than {cap_name} = {max_ticks}: shorten the run, or raise {cap_name}"
        )
    return max(1, math.ceil(exact - 1e-9))  # whole ticks, none cut short


def prepare_run(
    scenario: Any, solver: str = "hqp", backend: str = "proxqp", plant: str = "kinematic"
) -> tuple[Controller, Any, Any]:
    """The controller, plant and object feedback of a scenario run (what ``wbqp run`` builds).

    The controller starts at the scenario's exact contact configuration; a plant other
    than the ideal one is reset there, and gets the object-pose feedback of the scenario's
    ``[bullet] object_feedback`` gain (None when 0, and on the ideal plant).

    Args:
        scenario: A loaded scenario, as the plant uses it (``scenario.for_plant(plant)``).
        solver: ``"hqp"`` or ``"projection"``.
        backend: QP backend of the hierarchy.
        plant: ``"kinematic"`` or ``"bullet"``.

    Returns:
        ``(controller, plant, feedback)``; the caller closes the plant.
    """
    from .control.object_feedback import object_feedback_from_scenario
    from .plants import make_plant

    controller = Controller.from_scenario(scenario, solver=solver, backend=backend)
    built = make_plant(plant, scenario)
    feedback = None
    if plant != "kinematic":
        # the controller's exact start (after its start-up contact solve), not start_q
        built.reset(controller.state.q)  # type: ignore[union-attr]
        feedback = object_feedback_from_scenario(scenario, controller)
    return controller, built, feedback


def package_versions() -> dict[str, str]:
    """Versions of wbqp and the libraries a run depends on."""
    out = {}
    for name in ("wbqp", "numpy", "pin", "proxsuite", "qpsolvers", "coal"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def simulate(
    scenario: Any,
    controller: Controller,
    plant: Plant,
    duration: float | None = None,
    on_tick: Hook | None = None,
    progress: bool | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    on_measurement: Callable[[Measurement, Controller], None] | None = None,
    stop_when: Callable[[dict[str, Any]], bool] | None = None,
    max_ticks: int = MAX_TICKS,
    stop_on_signal: bool = False,
    on_controller_error: str = "raise",
    on_command: Callable[[Command], None] | None = None,
    stage2: Stage2Controller | None = None,
) -> Record:
    """Run the closed loop and record every tick.

    Before each tick the controller's phase supervisor (``controller.phases``, set by
    :meth:`Controller.from_scenario`) and ``on_tick`` run; a plant with a ``sync(controller)``
    method (:class:`~wbqp.plants.BulletPlant`: friction and holding tips from the grasp) is
    synced after stage 1's step, before it applies the command.

    Stage 2: on a torque-controlled plant (one with ``sense()`` and ``step()``,
    :class:`~wbqp.plants.BulletPlant`) ``stage2`` (default the plant's own ``stage2``) runs
    at the physics rate between stage-1 ticks, from the plant's sensed joint states and
    forces (:func:`~wbqp.control.stage2.run_tick`), and hands the plant its torques (and
    derivatives, for the plant's linearly implicit step). Any other plant ``apply``-s the
    command.

    If the plant or ``on_measurement`` raises a :class:`~wbqp.errors.WbqpError` mid-run
    (e.g. :class:`~wbqp.errors.SimulationDiverged`, :class:`~wbqp.errors.ObjectLost`), the
    run stops there, and ``record.meta["error"]`` holds ``{"type", "message", "time"}`` of
    the failure (``time``: the end of the failed tick). The record keeps every tick before
    a plant failure; ``on_measurement`` runs after the tick's row is recorded, so a
    measurement it rejects is in the record (the row that shows, say, the lost object).
    Errors of the controller itself propagate, unless ``on_controller_error="stop"``: then
    they end the run the same way (``meta["error"]``, ``time`` the end of the tick that
    could not be computed, every earlier tick kept).

    Faults: when the scenario's ``[faults]`` section switches any on, a
    :class:`~wbqp.faults.FaultInjector` arms them before each tick, filters the
    measurement (on a plant without its own sensor model) and watches the run;
    ``meta["faults"]`` holds the plan, ``meta["fault_events"]`` every ``[time, fault,
    what]`` and ``meta["fault_counts"]`` the counts (held ticks, dropped readings, forced
    backend failures, saturated torque steps, lost contacts).

    ``stop_when`` is a stopping rule: it sees each tick's finished record row (after
    ``on_record`` and ``on_measurement``) and returning True ends the run after that tick,
    as a success: ``record.meta["stopped_at"]`` is the tick's end time and
    ``meta["duration"]`` the time run. For example, stop at force closure::

        rec = wbqp.simulate(scn, ctrl, plant, duration=4.5,
                            stop_when=lambda row: row["contact_active"].all()
                            and row["eps_f"] < 1e-3)

    With ``stop_on_signal``, SIGINT (Ctrl-C) and SIGTERM end the run after the tick in
    progress: the handler only notes the signal, the loop checks it between ticks, and the
    previous handlers are back when ``simulate`` returns. The record keeps every finished
    tick and ``record.meta["interrupted"]`` is ``{"signal": "SIGINT", "time": t}`` (``t``:
    the end of the last recorded tick, s; ``meta["duration"]`` the time run). ``wbqp run``
    uses it (and exits with 130 or 143).

    Args:
        scenario: The :class:`~wbqp.scenario.Scenario` (for the record's metadata), or None.
        controller: A reset :class:`Controller`.
        plant: The plant (e.g. :class:`~wbqp.plants.KinematicPlant`).
        duration: Simulated time (s); default: the scenario's duration. Rounded up to
            whole ticks (``meta["duration"]`` is the time run).
        on_tick: Extra callback ``(t, controller)`` before each tick.
        progress: Show a progress bar (default: when stderr is a terminal).
        on_record: Callback with each tick's finished record row (a dict of the record's
            fields), e.g. a live viewer.
        on_measurement: Callback ``(measurement, controller)`` after each plant step and
            its record row, before the next tick, e.g. an
            :class:`~wbqp.control.object_feedback.ObjectPoseFeedback`; its
            ``before_tick(t, controller)``, if it has one, runs before each stage-1 step
            (after the phase supervisor and ``on_tick``).
        stop_when: Stopping rule ``row -> bool`` on each tick's record row (a dict of the
            record's fields, e.g. ``row["t"]``, ``row["eps_f"]``, ``row["force"]``); True
            ends the run after that tick (None: run the whole duration).
        max_ticks: Cap on the run's ticks, checked before it starts (a ``duration`` of
            ``1e300`` s or a ``dt`` of ``1e-300`` s is refused instead of running forever).
        stop_on_signal: End the run cleanly on SIGINT and SIGTERM (see above); False:
            they act as usual (``KeyboardInterrupt``). Only from the main thread.
        on_controller_error: ``"raise"`` a :class:`~wbqp.errors.WbqpError` of the
            controller's step, or ``"stop"`` the run there and keep the record.
        on_command: Callback with each tick's :class:`~wbqp.control.clik.Command` (its
            ``diagnostics``: status, level violations, hard-row violation, solve time),
            before the plant applies it.
        stage2: The :class:`~wbqp.control.stage2.Stage2Controller` that drives a
            torque-controlled plant (default ``plant.stage2``); it is synced with the grasp
            each tick. Reset it (``stage2.reset(q)``) with the plant.

    Raises:
        InvalidInput: for a ``duration`` that is not a finite number > 0, a ``max_ticks``
            that is not an int >= 1, a run longer than ``max_ticks`` ticks, or a plant
            whose tick is not the controller's.

    Returns:
        The :class:`Record` of the run (partial, with ``meta["error"]``, if the plant failed).
    """
    if duration is None:
        if scenario is None:
            raise TypeError("simulate needs a duration when no scenario is given")
        duration = scenario.duration
    ERROR_POLICY.check("on_controller_error", on_controller_error)
    ticks = tick_count(duration, controller.dt, max_ticks)
    tick = getattr(plant, "dt", controller.dt)
    if not math.isclose(tick, controller.dt, rel_tol=1e-9):
        raise InvalidInput(
            f"the {plant.name} plant's tick is {tick * 1e3:g} ms, the controller's dt "
            f"{controller.dt * 1e3:g} ms: build both from scenario.for_plant({plant.name!r})"
        )
    duration = ticks * controller.dt
    observer = Observer(controller)
    meta = {
        "scenario": getattr(scenario, "name", None),
        **record_names(controller),
        "solver": controller.solver,
        "backend": controller.backend,
        "plant": plant.name,
        "dt": controller.dt,
        "integrator": controller.integrator,
        "duration": duration,
        "versions": package_versions(),
        "parameters": dict(scenario.data) if scenario is not None else {},
    }
    record = Record(meta, {"task_names": np.array(observer.task_names)})
    show = sys.stderr.isatty() if progress is None else progress
    iterator: Any = range(ticks)
    if show:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"{controller.solver} run", unit="tick", leave=False)
    solver_events: list[tuple[float, str]] = []
    sync = getattr(plant, "sync", None)
    if stage2 is None:
        stage2 = getattr(plant, "stage2", None)
    elif not (hasattr(plant, "sense") and hasattr(plant, "step")):
        raise InvalidInput(f"the {plant.name} plant takes no stage-2 torques (no sense/step)")
    signals = StopSignals() if stop_on_signal else None
    injector = _fault_injector(scenario, controller, plant)
    hooks = _Hooks(on_tick, on_record, on_measurement, stop_when, sync, injector, on_command,
                   stage2, stage2 is not getattr(plant, "stage2", None))  # fmt: skip
    started = time.perf_counter()
    try:
        with signals if signals is not None else contextlib.nullcontext():
            _loop(
                record,
                controller,
                plant,
                observer,
                iterator,
                hooks,
                solver_events,
                signals,
                on_controller_error == "stop",
            )
    finally:
        if injector is not None:
            record.meta.update(injector.finish())
    if show:
        iterator.close()
    record.meta["solver_events"] = solver_events
    record.meta["wall_time"] = time.perf_counter() - started
    if controller.phases is not None:
        record.meta["events"] = [(e.time, e.what) for e in controller.phases.events]
    return record


class _Hooks(NamedTuple):
    """The callbacks :func:`simulate` runs around each tick."""

    on_tick: Hook | None
    on_record: Callable[[dict[str, Any]], None] | None
    on_measurement: Callable[[Measurement, Controller], None] | None
    stop_when: Callable[[dict[str, Any]], bool] | None
    sync: Any
    faults: FaultInjector | None
    on_command: Callable[[Command], None] | None
    stage2: Stage2Controller | None
    sync_stage2: bool  # a stage 2 the plant's sync does not reach


def record_names(controller: Controller) -> dict[str, Any]:
    """The record's ``meta`` entries that name what its axes hold.

    ``robot`` (the robot's name), ``fingertips`` (the fingertip frames: the order of the
    ``tip_pos`` and ``manipulability`` columns), ``contacts`` (the fingertip of each contact:
    the order of the N axis of ``contact_active``, ``contact_pos``, ``force``, ...),
    ``joint_names`` (the URDF's joints in URDF order, locked ones included: the columns of
    ``q`` and ``q_ref``) and ``twist_rows`` (the twist rows the tasks keep: ``[0, 1, 5]``
    planar, ``[0, ..., 5]`` in 3-D; its position rows are those of ``manipulability``).
    """
    grasp = controller.grasp
    robot = grasp.robot
    return {
        "robot": str(robot.name),
        "fingertips": [str(tip) for tip in robot.fingertips],
        "contacts": [str(contact.tip) for contact in grasp.contacts],
        "joint_names": list(robot.urdf_joint_names),
        "twist_rows": [int(row) for row in grasp.twist_rows],
    }


def _fault_injector(scenario: Any, controller: Controller, plant: Plant) -> FaultInjector | None:
    """The injector of the scenario's ``[faults]``, or None when none is on."""
    data = getattr(scenario, "data", None)
    plan = FaultPlan.from_mapping(data.get("faults") if data is not None else None)
    return FaultInjector(plan, controller, plant) if plan.enabled else None


def _loop(
    record: Record,
    controller: Controller,
    plant: Plant,
    observer: Observer,
    iterator: Any,
    hooks: _Hooks,
    solver_events: list[tuple[float, str]],
    signals: StopSignals | None,
    stop_on_controller_error: bool,
) -> None:
    """The ticks of :func:`simulate`, appended to ``record`` until done or stopped.

    Without ``on_record``, ``stop_when`` and faults (nothing reads a row before the run
    ends), a tick's row is finished after the next tick's stage-1 step
    (:meth:`Observer.reference_part`): the same row, from kinematics computed once.
    """
    faults = hooks.faults
    deferred = hooks.on_record is None and hooks.stop_when is None and faults is None
    pending: list[_PendingRow] = []  # the last tick's row, its reference part to come
    ended = _ticks(record, controller, plant, observer, iterator, hooks, solver_events,
                   signals, stop_on_controller_error, pending if deferred else None)  # fmt: skip
    if pending:  # the last row (or that of a tick whose successor failed)
        record.append(**observer.reference_part(pending.pop()))
        controller.grasp.robot.invalidate()
    if ended and signals is not None and signals.received is not None:
        _note_interrupt(record, controller, signals.received)


def _ticks(
    record: Record,
    controller: Controller,
    plant: Plant,
    observer: Observer,
    iterator: Any,
    hooks: _Hooks,
    solver_events: list[tuple[float, str]],
    signals: StopSignals | None,
    stop_on_controller_error: bool,
    pending: list[_PendingRow] | None,
) -> bool:
    """:func:`_loop`'s ticks; ``pending`` (None: every row at once) holds a deferred row.

    Returns whether the run ended by a signal or after its last tick (not by a failure or
    the stopping rule).
    """
    faults = hooks.faults
    for _ in iterator:
        if signals is not None and signals.received is not None:
            return True
        t = controller.state.time
        if controller.phases is not None:
            controller.phases.update(t, controller)
        if hooks.on_tick is not None:
            hooks.on_tick(t, controller)
        before = getattr(hooks.on_measurement, "before_tick", None)
        if before is not None:  # e.g. ObjectPoseFeedback: correct what the phase just set
            before(t, controller)
        if faults is not None:
            faults.before_tick(t)
        stage1 = controller.state
        try:
            command = controller.step()
        except WbqpError as exc:
            if not stop_on_controller_error:
                raise
            record.meta["error"] = _error(exc, t + controller.dt)
            return False
        if pending:  # the last tick's row, from what this step computed at its reference
            record.append(**observer.reference_part(pending.pop(), stage1))
            controller.grasp.robot.invalidate()
        solver_events.extend((command.time, e) for e in command.diagnostics.events)
        if hooks.on_command is not None:
            hooks.on_command(command)
        try:
            if hooks.sync is not None:
                hooks.sync(controller)
            if hooks.stage2 is not None:
                if hooks.sync_stage2:
                    hooks.stage2.sync(controller)
                run_tick(hooks.stage2, plant, command)  # type: ignore[arg-type]
            else:
                plant.apply(command)
            measured = plant.measure()
        except WbqpError as exc:
            record.meta["error"] = _error(exc, command.time)
            return False
        if faults is not None:
            measured = faults.measurement(measured)
        if pending is not None:
            pending.append(observer.measured_part(command, measured))
            controller.grasp.robot.invalidate()
            row = None
        else:
            row = observer.row(command, measured)
            record.append(**row)
        if faults is not None:
            faults.after_tick(command, measured)
        if hooks.on_record is not None and row is not None:
            hooks.on_record(row)
        if hooks.on_measurement is not None:
            try:
                hooks.on_measurement(measured, controller)
            except WbqpError as exc:  # the tick's row is kept: it shows what went wrong
                record.meta["error"] = _error(exc, command.time)
                return False
        if hooks.stop_when is not None and row is not None and hooks.stop_when(row):
            record.meta["stopped_at"] = command.time
            record.meta["duration"] = len(record) * controller.dt
            return False
    return True


def _note_interrupt(record: Record, controller: Controller, signum: int) -> None:
    """``meta["interrupted"]`` and ``meta["duration"]`` of a run ended by a signal."""
    end = float(record["t"][-1]) if len(record) else controller.state.time
    record.meta["interrupted"] = {"signal": signal_name(signum), "time": end}
    record.meta["duration"] = len(record) * controller.dt


def _error(exc: WbqpError, time: float) -> dict[str, Any]:
    """The record's ``meta["error"]`` of a run stopped by ``exc`` at the tick of ``time``."""
    return {"type": type(exc).__name__, "message": str(exc), "time": time}


class Observer:
    """Computes one record row per tick (everything the paper plots, SI units, world frame).

    A row has two parts: the quantities of the measured configuration
    (:meth:`measured_part`) and those of the reference state ``command.state``, whose
    configuration is the next tick's (:meth:`reference_part`). :meth:`row` computes both
    at once; :func:`simulate` (without ``on_record`` and ``stop_when``) finishes the second
    after the next tick's stage-1 step, from the kinematics that step computed at the same
    configuration (the same values, computed once; see :meth:`reference_part`).
    """

    def __init__(self, controller: Controller):
        self.controller = controller
        stack = controller.stack
        self.task_names = [t.name for t in stack.tasks]
        self.palm_tasks = [t for t in stack.tasks if isinstance(t, PalmDistanceTask)]
        self.joint_limits = next((c for c in stack.constraints if isinstance(c, JointLimits)), None)
        self.clearance = next(
            (c for c in stack.constraints if isinstance(c, ObjectClearance)), None
        )
        robot = controller.grasp.robot
        # the URDF's configuration is the controller's (no coupling, no locked joint)
        self._urdf_is_q = bool(robot.actuation.identity and robot.urdf_layout.is_identity)

    def row(self, command: Command, measured: Measurement) -> dict[str, Any]:
        """The record fields of one tick.

        The quantities of the measured configuration come first: those of the reference
        state (``command.state``, whose configuration is the next tick's) then leave the
        robot there. They are computed on a copy of that state with a cache of its own, and
        the robot's kinematics are forgotten at the end
        (:meth:`~wbqp.model.robot.Robot.invalidate`): kept, they would be the next tick's
        contact kinematics, forward kinematics and frame Jacobians, done here, outside the
        tick's timing (``tick_time`` would leave them out).
        """
        pending = self.measured_part(command, measured)
        row = self.reference_part(pending)
        self.controller.grasp.robot.invalidate()
        return row

    def measured_part(self, command: Command, measured: Measurement) -> _PendingRow:
        """The quantities of the measured configuration; the robot's kinematics are left there.

        Returns the row so far, with what its reference part needs (the tick's grasp).
        """
        grasp = self.controller.grasp
        robot = grasp.robot
        robot.update(measured.q)
        tips = robot.frame_positions(robot.fingertips)
        rows = [r for r in grasp.twist_rows if r < 3]
        manipulability = robot.manipulabilities(robot.fingertips, rows)
        finger_distance = min(math.dist(a, b) for a, b in itertools.combinations(tips.tolist(), 2))
        values = {
            "tip_pos": tips,
            "manipulability": manipulability,
            "finger_distance_min": finger_distance,
            "joint_band_margin": self._band_margin(measured.q),
        }
        return _PendingRow(command, measured, grasp, values)

    def reference_part(self, pending: _PendingRow, stage1: Any = None) -> dict[str, Any]:
        """The whole row: ``pending`` with the quantities of its reference state.

        They are computed on a copy of ``command.state`` with a cache of its own. With
        ``stage1``, the state the next tick's stage 1 has just stepped from, the copy starts
        with what stage 1 computed there, when that state has the reference state's ``q``,
        ``eta`` and compressions (the very arrays): all of its cache when its desired object
        motion is the reference state's too, else the entries that do not depend on it
        (:meth:`~wbqp.model.state.SystemState.with_object_reference`: contact kinematics,
        closure residuals; the object feedback and a trajectory phase move the object
        reference between ticks). Those are the values a fresh computation gives, and
        stage 1's timing is not touched.
        """
        command, measured, grasp, values = pending
        ref = command.state
        if stage1 is None or not (
            stage1.q is ref.q and stage1.eta is ref.eta and stage1.compression is ref.compression
        ):
            state = ref.replace()
        elif (
            stage1.object_rotation is ref.object_rotation
            and stage1.object_position is ref.object_position
            and stage1.object_velocity is ref.object_velocity
        ):
            state = dataclasses.replace(stage1, cache=dict(stage1.cache))
        else:
            state = stage1.with_object_reference(
                ref.object_rotation, ref.object_position, ref.object_velocity
            )
        return self._row(command, measured, grasp, state, values)

    def _row(
        self,
        command: Command,
        measured: Measurement,
        grasp: Any,
        state: Any,
        values: dict[str, Any],
    ) -> dict[str, Any]:
        robot = grasp.robot
        n = len(grasp.contacts)
        eta = np.full((n, 5), np.nan)
        if grasp.eta_layout:
            free = tuple(np.array(grasp.eta_layout).T)
            eta[free] = state.eta[free]
        contact_pos, contact_normal = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
        pose_error = np.full((n, 2), np.nan)
        active = list(grasp.active_indices)
        if active:
            points, normals = grasp.evaluate(state).object_frame_points()
            R_obj = matrix_from_quaternion(measured.object_quaternion)
            contact_pos[active] = measured.object_position + points @ R_obj.T
            contact_normal[active] = normals @ R_obj.T
            errors = grasp.object_pose_errors(state).reshape(-1, 2, 3)  # [position; orientation]
            pose_error[active] = np.sqrt(np.einsum("rij,rij->ri", errors, errors))
        # the closure residuals of no contact are not defined: NaN, not (0, 0)
        eps_f, eps_m = grasp.residuals(state) if active else (math.nan, math.nan)
        activity = command.diagnostics.task_activity
        return {
            "t": command.time,
            "q": self._urdf_configuration(robot, measured.q),  # every joint, URDF order
            "q_ref": self._urdf_configuration(robot, command.q),
            "eta": eta,
            "object_pose": np.concatenate([measured.object_position, measured.object_quaternion]),
            "object_pose_ref": np.concatenate(
                [state.object_position, quaternion_from_matrix(state.object_rotation)]
            ),
            "contact_active": np.array(grasp.active),
            "tip_pos": values["tip_pos"],
            "contact_pos": contact_pos,
            "contact_normal": contact_normal,
            "pose_error": pose_error,
            "force": measured.forces,
            "force_ref": (
                command.forces if measured.desired_forces is None else measured.desired_forces
            ),
            "eps_f": eps_f,
            "eps_m": eps_m,
            "manipulability": values["manipulability"],
            "palm_sigma": [task.value(grasp, state) for task in self.palm_tasks],
            "task_active": [activity.get(name, np.nan) for name in self.task_names],
            "finger_distance_min": values["finger_distance_min"],
            "link_clearance_min": self._clearance(grasp, state),
            "joint_band_margin": values["joint_band_margin"],
            "tick_time": command.diagnostics.solve_time,
        }

    def _urdf_configuration(self, robot: Any, q: np.ndarray) -> np.ndarray:
        """``robot.urdf_configuration(q)``: a copy of ``q`` itself when they are the same."""
        if self._urdf_is_q and robot is self.controller.grasp.robot:
            return np.array(q, dtype=float)
        return robot.urdf_configuration(q)

    def _clearance(self, grasp: Any, state: Any) -> float:
        if self.clearance is None:
            return float("nan")
        return float(self.clearance.least_distance(grasp, state))

    def _band_margin(self, q: np.ndarray) -> float:
        if self.joint_limits is None:
            return float("nan")
        lower, upper, _ = self.joint_limits.limits(self.controller.grasp.robot)
        return float(np.min(np.minimum(q - lower, upper - q)))


class _PendingRow(NamedTuple):
    """A tick's record row whose reference-state part is still to come."""

    command: Command
    measured: Measurement
    grasp: Any  # the tick's grasp (the next tick's phase may replace the controller's)
    values: dict[str, Any]  # the measured configuration's fields
