"""The phase supervisor: runs a scenario's phase script (``[[phases]]``) on a controller.

The script is data (:data:`wbqp.scenario.PHASE_KINDS`); the phases run in order, each from
the tick its predecessor ends. Before each tick :func:`wbqp.simulate` calls
:meth:`PhaseSupervisor.update`, which lets the current phase act and, when it is done,
starts the next one in the same tick (and lets it act too). What each kind does:

* **hold**: nothing, for ``duration``.
* **approach**: the tips move to the surface under their fingertip tasks, each aimed at the
  surface point nearest it with the pad pressed ``depth`` into its rest length (re-aimed
  every tick); a contact becomes active (its type, with ``force``) when its pad touches,
  and its fingertip task switches off. Ends when every tip touches; past ``deadline``
  (a run time) an event says the approach is late.
* **reconfigure**: nothing is commanded: the residual tasks (eqs. 22-23) slide the sliding
  contacts to force closure, which is never given as a target. Ends once ``eps_f`` and
  ``eps_m`` are both at most ``tolerance`` (0: never), or at ``deadline``.
* **ramp**: the tips named in ``fix`` become fixed contacts; each tip's desired force goes
  from its value at the start to its ``forces`` entry along ``3 s^2 - 2 s^3``,
  ``s = (t - t_0) / duration``. Ends at ``s = 1``, or once every tip whose force falls is
  at or below ``stop_below`` (> 0).
* **release**: the tips' contacts become inactive.
* **retreat**: each tip's fingertip task switches on with the target ``p_tip + offset``
  (world frame); ends after ``duration``.
* **trajectory**: the object reference moves from its pose at the start to ``position``
  and ``orientation`` (roll, pitch, yaw) along the same smooth ramp, with its twist as the
  feedforward; ends after ``duration``.

The last phase stays current once done (:attr:`PhaseSupervisor.phase`); nothing is undone.
The supervisor reads and writes the controller only through the methods of
:class:`SupervisedController` (:class:`wbqp.control.clik.Controller` has them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray
from ..errors import InvalidInput
from ..model.contact import ContactType
from ..model.grasp import Grasp
from ..model.rotations import exp3, log3
from ..model.state import SystemState
from ..scenario import rpy_matrix
from ..tasks import FingertipPositionTask
from .stack import TaskStack

FIXED = {
    ContactType.SLIDING: ContactType.FIXED,
    ContactType.PLANAR_SLIDING: ContactType.PLANAR_FIXED,
    ContactType.FIXED: ContactType.FIXED,
    ContactType.PLANAR_FIXED: ContactType.PLANAR_FIXED,
}
"""The type a contact takes when a ramp fixes it (it stops sliding)."""


class SupervisedController(Protocol):
    """What the supervisor uses of a controller (:class:`~wbqp.control.clik.Controller`)."""

    grasp: Grasp
    stack: TaskStack

    @property
    def state(self) -> SystemState:
        """The reference state."""
        ...

    @property
    def desired_forces(self) -> FloatArray:
        """The desired normal forces (N,) (N)."""
        ...

    def set_grasp(self, grasp: Grasp) -> None:
        """Change the active contacts or their types."""
        ...

    def set_desired_forces(self, forces: ArrayLike) -> None:
        """Set the desired normal forces (N)."""
        ...

    def set_object_reference(
        self, rotation: ArrayLike, position: ArrayLike, velocity: ArrayLike | None = None
    ) -> None:
        """Set the desired object pose (and twist)."""
        ...

    def step(self, t: float | None = None) -> Any:
        """Run one tick."""
        ...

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
        """Start from joint positions ``q``."""
        ...


def smooth_ramp(fraction: float) -> float:
    """``3 s^2 - 2 s^3`` of ``s`` clipped to [0, 1]: zero slope at both ends."""
    s = min(max(fraction, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def smooth_ramp_rate(fraction: float) -> float:
    """``d/ds (3 s^2 - 2 s^3) = 6 s (1 - s)`` for ``s`` in [0, 1] (0 outside)."""
    if not 0.0 < fraction < 1.0:
        return 0.0
    return 6.0 * fraction * (1.0 - fraction)


def settle(
    controller: SupervisedController, tolerance: float = 1e-12, max_ticks: int = 2000
) -> int:
    """Converge the main task alone (the start-up contact solve); returns the ticks used."""
    stack, state = controller.stack, controller.state
    others = [t.name for t in stack.tasks[1:] if stack.is_enabled(t.name)]
    for name in others:
        stack.disable(name)
    ticks = 0
    try:
        while ticks < max_ticks:
            if np.abs(controller.grasp.object_pose_errors(controller.state)).max() <= tolerance:
                break
            controller.step()
            ticks += 1
    finally:
        for name in others:
            stack.enable(name)
    settled = controller.state
    controller.reset(
        settled.q,
        settled.object_rotation,
        settled.object_position,
        eta=settled.eta,
        time=state.time,
        allow_outside_limits=True,  # the start was checked; this is where it converged
    )
    return ticks


@dataclass
class PhaseEvent:
    """A phase change or contact event of a run."""

    time: float
    what: str


def _fingertip_task(controller: SupervisedController, tip: str) -> FingertipPositionTask:
    task = controller.stack.task(f"fingertip_{tip}")
    assert isinstance(task, FingertipPositionTask)
    return task


@dataclass
class Phase:
    """One phase of the script: :meth:`enter` once, then :meth:`tick` until it is done.

    Attributes:
        name: Its name in events and records (the kind when the file gives none).
        spec: Its keys, as validated (:data:`wbqp.scenario.PHASE_KINDS`).
        started: The run time it started at (s).
    """

    name: str
    spec: Mapping[str, Any]
    started: float = 0.0

    kind = ""

    def enter(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> None:
        """Start the phase at time ``t``."""
        self.started = t

    def tick(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> bool:
        """Act before the tick at time ``t``; whether the phase is done."""
        return t - self.started >= float(self.spec.get("duration", 0.0))


class HoldPhase(Phase):
    """Nothing changes for ``duration``."""

    kind = "hold"


@dataclass
class ApproachPhase(Phase):
    """The tips move to the surface; each contact becomes active when its pad touches."""

    kind = "approach"
    late: bool = False

    def enter(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> None:
        """Start the phase at time ``t`` (see the class)."""
        super().enter(t, controller, log)
        for tip in self.spec["tips"]:
            controller.stack.enable(f"fingertip_{tip}")
        self._aim(controller)

    def tick(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> bool:
        """Act before the tick at time ``t``; whether the phase is done."""
        grasp = controller.grasp
        for tip in self.spec["tips"]:
            i = grasp.index(tip)
            if not grasp.active[i] and pad_gap(controller, tip) <= 0.0:
                grasp = grasp.with_active(tip, True)
                controller.set_grasp(grasp)
                forces = controller.desired_forces.copy()
                forces[i] = self.spec["force"]
                controller.set_desired_forces(forces)
                controller.stack.disable(f"fingertip_{tip}")
                log.append(PhaseEvent(t, f"{tip} touches"))
        if all(grasp.active[grasp.index(tip)] for tip in self.spec["tips"]):
            return True
        self._aim(controller)
        if t >= self.spec["deadline"] and not self.late:
            self.late = True
            log.append(PhaseEvent(t, f"{self.name} late: tips not in contact yet"))
        return False

    def _aim(self, controller: SupervisedController) -> None:
        """Targets: the surface point nearest each approaching tip, pad pressed in.

        Re-aimed every tick, so a tip that a constraint pushes sideways (finger distance)
        approaches the surface where it now is instead of stalling against the constraint.
        """
        grasp, state = controller.grasp, controller.state
        R, p = state.object_rotation, state.object_position
        grasp.robot.update(state.q)
        for tip in self.spec["tips"]:
            i = grasp.index(tip)
            if grasp.active[i]:
                continue
            contact = grasp.contacts[i]
            local = R.T @ (grasp.robot.frame_position(tip) - p)
            sp = contact.surface.evaluate(contact.surface.project(local))
            depth = contact.rest_length - self.spec["depth"]
            _fingertip_task(controller, tip).set_target(p + R @ (sp.point + depth * sp.normal))


def pad_gap(controller: SupervisedController, tip: str) -> float:
    """Signed distance of the fingertip's pad surface to the object (m), < 0 pressed in."""
    grasp, state = controller.grasp, controller.state
    contact = grasp.contacts[grasp.index(tip)]
    grasp.robot.update(state.q)
    R, p = state.object_rotation, state.object_position
    local = R.T @ (grasp.robot.frame_position(tip) - p)
    sp = contact.surface.evaluate(contact.surface.project(local))
    return float((local - sp.point) @ sp.normal) - contact.rest_length


@dataclass
class ReconfigurePhase(Phase):
    """The residual tasks reconfigure the contacts until they converge or the deadline."""

    kind = "reconfigure"
    moment_scale: float = 1.0

    def tick(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> bool:
        """Act before the tick at time ``t``; whether the phase is done."""
        if t >= self.spec["deadline"]:
            return True
        tolerance = float(self.spec["tolerance"])
        if tolerance <= 0.0 or not controller.grasp.active_indices:
            return False
        eps_f, eps_m = controller.grasp.residuals(controller.state, self.moment_scale)
        if eps_f <= tolerance and eps_m <= tolerance:
            log.append(
                PhaseEvent(t, f"{self.name} converged: eps_f {eps_f:.3g}, eps_m {eps_m:.3g}")
            )
            return True
        return False


@dataclass
class RampPhase(Phase):
    """The tips' desired forces go smoothly to their targets; ``fix`` tips stop sliding."""

    kind = "ramp"
    _from: dict[str, float] = field(default_factory=dict)

    def enter(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> None:
        """Start the phase at time ``t`` (see the class)."""
        super().enter(t, controller, log)
        if self.spec["fix"]:
            grasp = controller.grasp
            for tip in self.spec["fix"]:
                grasp = grasp.with_type(tip, FIXED[grasp.contacts[grasp.index(tip)].contact_type])
            controller.set_grasp(grasp)
        forces = controller.desired_forces
        self._from = {tip: float(forces[controller.grasp.index(tip)]) for tip in self.spec["tips"]}

    def tick(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> bool:
        """Act before the tick at time ``t``; whether the phase is done."""
        s = smooth_ramp((t - self.started) / self.spec["duration"])
        grasp = controller.grasp
        forces = controller.desired_forces.copy()
        falling = []
        for tip, target in zip(self.spec["tips"], self.spec["forces"]):
            start = self._from[tip]
            forces[grasp.index(tip)] = start + (target - start) * s
            if target < start:
                falling.append(forces[grasp.index(tip)])
        controller.set_desired_forces(forces)
        stop = float(self.spec["stop_below"])
        return s >= 1.0 or (stop > 0.0 and bool(falling) and max(falling) <= stop)


class ReleasePhase(Phase):
    """The tips' contacts become inactive."""

    kind = "release"

    def enter(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> None:
        """Start the phase at time ``t`` (see the class)."""
        super().enter(t, controller, log)
        grasp = controller.grasp
        for tip in self.spec["tips"]:
            grasp = grasp.with_active(tip, False)
        controller.set_grasp(grasp)


class RetreatPhase(Phase):
    """The released tips move by their offsets under their fingertip tasks."""

    kind = "retreat"

    def enter(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> None:
        """Start the phase at time ``t`` (see the class)."""
        super().enter(t, controller, log)
        robot = controller.grasp.robot
        robot.update(controller.state.q)
        for tip, offset in zip(self.spec["tips"], self.spec["offsets"]):
            task = _fingertip_task(controller, tip)
            task.set_target(robot.frame_position(tip) + np.array(offset, dtype=float))
            controller.stack.enable(task.name)


@dataclass
class TrajectoryPhase(Phase):
    """The object reference moves smoothly to a pose, with its twist as the feedforward."""

    kind = "trajectory"
    _start: tuple[FloatArray, FloatArray] | None = None
    _goal: tuple[FloatArray, FloatArray] | None = None

    def enter(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> None:
        """Start the phase at time ``t`` (see the class)."""
        super().enter(t, controller, log)
        state = controller.state
        self._start = (state.object_rotation.copy(), state.object_position.copy())
        self._goal = (
            rpy_matrix(*self.spec["orientation"]),
            np.array(self.spec["position"], dtype=float),
        )

    def tick(self, t: float, controller: SupervisedController, log: list[PhaseEvent]) -> bool:
        """Act before the tick at time ``t``; whether the phase is done."""
        assert self._start is not None and self._goal is not None
        (R0, p0), (R1, p1) = self._start, self._goal
        duration = float(self.spec["duration"])
        fraction = (t - self.started) / duration
        s, rate = smooth_ramp(fraction), smooth_ramp_rate(fraction) / duration
        turn = log3(R0.T @ R1)  # in the start frame
        R = R0 @ exp3(turn * s)
        p = p0 + (p1 - p0) * s
        velocity = np.concatenate([(p1 - p0) * rate, R0 @ turn * rate])
        controller.set_object_reference(R, p, velocity)
        return fraction >= 1.0


PHASE_TYPES: dict[str, type[Phase]] = {
    cls.kind: cls
    for cls in (
        HoldPhase,
        ApproachPhase,
        ReconfigurePhase,
        RampPhase,
        ReleasePhase,
        RetreatPhase,
        TrajectoryPhase,
    )
}
"""The class that runs each kind of :data:`wbqp.scenario.PHASE_KINDS`."""


class PhaseSupervisor:
    """Runs a phase script on a controller; :func:`wbqp.simulate` calls :meth:`update`.

    Args:
        phases: The script: one mapping per phase, as ``[[phases]]`` entries are validated
            (:data:`wbqp.scenario.PHASE_KINDS`; ``name`` "" takes the kind).
        moment_scale: The characteristic length of the moment residual (m), for a
            reconfiguration's ``tolerance``.

    Raises:
        InvalidInput: for an empty script.

    Attributes:
        phases: The :class:`Phase` objects, in order.
        events: What happened when (phase starts, touches, a late approach, convergence).
        finished: Whether the last phase is done.
    """

    def __init__(self, phases: Sequence[Mapping[str, Any]], moment_scale: float = 1.0):
        if not phases:
            raise InvalidInput("a phase script needs at least one phase")
        self.phases: list[Phase] = []
        for spec in phases:
            cls = PHASE_TYPES[str(spec["kind"])]
            phase = cls(str(spec.get("name") or spec["kind"]), spec)
            if isinstance(phase, ReconfigurePhase):
                phase.moment_scale = float(moment_scale)
            self.phases.append(phase)
        self.events: list[PhaseEvent] = []
        self.finished = False
        self._index = 0

    @property
    def current(self) -> Phase:
        """The phase running now (the last one once the script is finished)."""
        return self.phases[self._index]

    @property
    def phase(self) -> str:
        """The name of the phase running now."""
        return self.current.name

    def start(self, controller: SupervisedController) -> None:
        """Every fingertip task off, then the first phase starts at the controller's time."""
        names = {task.name for task in controller.stack.tasks}
        for tip in controller.grasp.robot.fingertips:
            if f"fingertip_{tip}" in names:
                controller.stack.disable(f"fingertip_{tip}")
        self._enter(controller.state.time, controller)

    def update(self, t: float, controller: SupervisedController) -> None:
        """Advance the script before the tick at time ``t``."""
        while not self.finished:
            if not self.current.tick(t, controller, self.events):
                return
            if self._index + 1 == len(self.phases):
                self.finished = True
                return
            self._index += 1
            self._enter(t, controller)

    def _enter(self, t: float, controller: SupervisedController) -> None:
        self.events.append(PhaseEvent(t, self.current.name))
        self.current.enter(t, controller, self.events)
