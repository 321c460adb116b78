"""Inject a run's faults into the closed loop and write down what happened.

:func:`wbqp.simulate` builds a :class:`FaultInjector` when the scenario's ``[faults]``
section switches a fault on; it arms the transient faults before each tick, filters the
measurement of a plant without its own sensor model, watches for lost contacts and keeps
every event: ``(time, fault, what)`` in ``record.meta["fault_events"]``, with the plan in
``meta["faults"]`` and the counts in ``meta["fault_counts"]``.

What the controller does about each fault (the response the events show):

* force-sensor noise and bias: nothing (stage 2's feedback and the object feedback act on
  the readings as they come);
* sensor dropout: stage 2 switches the tip's force feedback off for the step, the record
  keeps the tip's last reading (``sensor_dropout`` counts the steps);
* a lost contact: detected when a tip that has touched (read at least 20 % of its
  force demand) reads below 20 % of it for 20 ms (``contact lost`` / ``contact restored``
  events); on PyBullet the object may then fall, and the run stops cleanly with
  :class:`~wbqp.errors.ObjectLost`;
* a failing backend: the tick's first hierarchy solve fails
  (:class:`~wbqp.errors.SolverFailure`); the controller resets the solver's warm start
  and solves again (``solved_after_retry``; a second failure holds the tick). Inside the
  hierarchy, a failing QP is retried cold and then given to the fallback backend;
* a NaN Jacobian row, infeasible hard constraints: the hierarchy refuses the tick
  (:class:`~wbqp.errors.InvalidLevel` / :class:`~wbqp.errors.InfeasibleConstraints`) and the
  controller holds its references (``held`` / ``resumed`` events); held longer than its
  ``max_hold_time``, it stops the run cleanly (:class:`~wbqp.errors.SolverFailure`);
* torque saturation: the torques are clipped at the limit (``torque_saturated`` counts the
  physics steps);
* model mismatch: stage 2 and the object feedback absorb it (nothing to detect).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InvalidInput, UnknownFrame
from .plan import PLANT_ONLY, STATIC, FaultPlan
from .sensor import SensorFaults
from .solver import ContradictoryRows, FailingHierarchy, NanJacobianRow

if TYPE_CHECKING:  # the plants import the scenario schema, which imports this package
    from ..plants.kinematic import Measurement

LOSS_FRACTION = 0.2
"""A tip reading below this fraction of its desired force ..."""
LOSS_TIME = 0.02
"""... for this long (s) has lost its contact."""


class FaultInjector:
    """The faults of one run, installed on its controller and plant.

    Args:
        plan: The faults.
        controller: The run's :class:`~wbqp.control.clik.Controller` (at its start).
        plant: The run's plant (a PyBullet plant models lost contacts, sensor faults and
            torque saturation itself; on another plant the injector filters the readings).

    Raises:
        UnknownFrame: if ``contact_loss`` is not a fingertip of the robot.
        UnknownTask: if ``jacobian_nan`` is not a task of the stack.
        InvalidInput: if ``infeasible_constraints`` is asked of a stack without hard
            constraints, or ``backend_failure`` of a controller without a QP hierarchy.
    """

    def __init__(self, plan: FaultPlan, controller: Any, plant: Any):
        self.plan = plan
        self.controller = controller
        self.plant = plant
        self.events: list[tuple[float, str, str]] = []
        self.counts: dict[str, int] = {}
        seeds = np.random.SeedSequence(plan.seed).spawn(3)
        noise, dropout, ticks = (np.random.default_rng(s) for s in seeds)
        self._ticks = ticks
        tips = controller.grasp.robot.fingertips
        lost = None
        if plan.contact_loss:
            if plan.contact_loss not in tips:
                raise UnknownFrame(plan.contact_loss, tips)
            lost = tips.index(plan.contact_loss)
        self.sensor = SensorFaults(plan, lost, (noise, dropout))
        self._own_sensor = hasattr(plant, "faults")  # the plant applies them itself
        if self._own_sensor and self.sensor.enabled:
            plant.faults = self.sensor
        if plan.torque_limit and hasattr(plant, "torque_limit"):
            plant.torque_limit = plan.torque_limit
        self._backend = self._failing_backend() if plan.backend_failure else None
        self._nan = (
            NanJacobianRow(controller.stack.task(plan.jacobian_nan)) if plan.jacobian_nan else None
        )
        self._contradiction = self._contradictory_rows() if plan.infeasible_constraints else None
        self._window = False
        self._held_since: float | None = None
        self._low_since: dict[int, float] = {}
        self._lost: set[int] = set()
        self._touched: set[int] = set()
        self._last_readings: np.ndarray | None = None
        for kind in plan.enabled:
            if kind in STATIC:
                self._event(0.0, kind, f"{kind} = {getattr(plan, kind)} for the whole run")
        not_here = [k for k in plan.enabled if k in PLANT_ONLY and not hasattr(plant, "faults")]
        if not_here:
            self._event(0.0, ",".join(not_here), f"no effect on the {plant.name} plant")

    def _failing_backend(self) -> FailingHierarchy:
        controller = self.controller
        if controller.hierarchy_solver is None:
            raise InvalidInput("faults.backend_failure needs solver='hqp' (a QP hierarchy)")
        failing = FailingHierarchy(controller.hierarchy_solver)
        controller.use_hierarchy_solver(failing, controller.backend)
        return failing

    def _contradictory_rows(self) -> ContradictoryRows:
        constraints = list(self.controller.stack.constraints)
        if not constraints:
            raise InvalidInput("faults.infeasible_constraints needs a stack with hard constraints")
        return ContradictoryRows(constraints[0])

    # -- the loop's hooks -------------------------------------------------------------------

    def before_tick(self, t: float) -> None:
        """Arm the transient faults for the tick starting at ``t`` (s)."""
        active = self.plan.active(t)
        if active != self._window:
            self._window = active
            self._event(t, "window", "transient faults on" if active else "transient faults off")
            if self._nan is not None:
                self._nan.on = active
            if self._contradiction is not None:
                self._contradiction.on = active
        if self._backend is not None:
            failing = active and bool(self._ticks.random() < self.plan.backend_failure)
            self._backend.armed = failing
            if failing:
                self._count("backend_failure_ticks")

    def measurement(self, measured: Measurement) -> Measurement:
        """The measurement as the controller sees it (sensor faults of a plant without its own)."""
        if self._own_sensor or not self.sensor.enabled:
            return measured
        readings = self.sensor.sense(measured.time, measured.forces)
        missing = ~np.isfinite(readings)
        if missing.any():
            self._count("sensor_dropout", int(missing.sum()))
            last = self._last_readings if self._last_readings is not None else measured.forces
            readings = np.where(missing, last, readings)
        self._last_readings = readings
        from ..plants.kinematic import Measurement

        return Measurement(
            measured.time,
            measured.q,
            measured.qdot,
            readings,
            measured.object_position,
            measured.object_quaternion,
        )

    def after_tick(self, command: Any, measured: Measurement) -> None:
        """Note holds, resumptions and lost contacts of the tick just finished."""
        t = command.time
        status = command.diagnostics.status
        if status.startswith("held"):
            self._count("held_ticks")
            if self._held_since is None:
                self._held_since = t
                self._event(t, "controller", status)
        elif self._held_since is not None:
            self._event(t, "controller", f"resumed after {t - self._held_since:.4g} s held")
            self._held_since = None
        self._watch_contacts(t, command.forces, measured.forces)

    def _watch_contacts(self, t: float, desired: np.ndarray, readings: np.ndarray) -> None:
        """Lost contacts: a tip that has touched (read its demand) and then reads below it."""
        tips = self.controller.grasp.robot.fingertips
        for k, (f_d, f) in enumerate(zip(desired, readings)):
            if f_d <= 0.0:
                self._touched.discard(k)
            elif f >= LOSS_FRACTION * f_d:
                self._touched.add(k)
            low = k in self._touched and f < LOSS_FRACTION * f_d
            if not low:
                self._low_since.pop(k, None)
                if k in self._lost:
                    self._lost.discard(k)
                    self._event(t, "contact_loss", f"contact restored: {tips[k]}")
                continue
            since = self._low_since.setdefault(k, t)
            if k not in self._lost and t - since >= LOSS_TIME - 1e-12:
                self._lost.add(k)
                self._count("contacts_lost")
                self._event(
                    t, "contact_loss", f"contact lost: {tips[k]} reads {f:.3g} N of {f_d:.3g} N"
                )

    def finish(self) -> dict[str, Any]:
        """Restore the controller and give the record's fault entries."""
        if self._nan is not None:
            self._nan.restore()
        if self._contradiction is not None:
            self._contradiction.restore()
        if self._backend is not None:
            controller = self.controller
            controller.use_hierarchy_solver(self._backend.inner, controller.backend)
            self.counts["backend_failures"] = self._backend.failures
        counts = dict(self.counts)
        for name, value in getattr(self.plant, "fault_counts", {}).items():
            counts[name] = counts.get(name, 0) + int(value)
        if self.sensor.dropouts and self._own_sensor:
            counts["readings_dropped"] = self.sensor.dropouts
        return {
            "faults": self.plan.as_dict(),
            "fault_events": [list(e) for e in self.events],
            "fault_counts": counts,
        }

    def _event(self, t: float, fault: str, what: str) -> None:
        self.events.append((float(t), fault, what))

    def _count(self, name: str, amount: int = 1) -> None:
        self.counts[name] = self.counts.get(name, 0) + amount
