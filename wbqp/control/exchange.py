"""The object-exchange case study (paper section V): stack, controller and phase supervisor.

Phases (docs/case-study.md):

1. **approach**: tips 3, 4 move to the surface under fingertip tasks (low priority);
   a contact becomes active (sliding, small force) when its pad touches.
2. **reconfigure**: all four tips in contact; the residual tasks slide tips 3, 4 to force
   closure (never given as a target); tips 1, 2 hold with the holding force.
3. **transfer**: tips 3, 4 become fixed contacts; their force ramps up while tips 1, 2 ramp
   down (a smooth ``3 s^2 - 2 s^3`` ramp).
4. **retreat**: below the release force tips 1, 2 leave the object and gripper A retreats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._validate import FloatArray
from ..constraints import (
    ContactDomain,
    ContactSpeed,
    FingerDistance,
    JointLimits,
    ObjectClearance,
)
from ..errors import ScenarioError
from ..model.contact import Contact, ContactType
from ..model.grasp import PLANAR_TWIST_ROWS, Grasp
from ..model.robot import Robot
from ..model.rotations import rot_z
from ..model.surfaces import RoundedRectangle
from ..scenario import Scenario
from ..tasks import (
    FingertipPositionTask,
    ForceResidualTask,
    ManipulabilityTask,
    MomentResidualTask,
    ObjectPoseTask,
    PalmDistanceTask,
    PostureTask,
    Task,
)
from .clik import Controller, limits_problem
from .stack import TaskStack

HOLDING = ("tip_1", "tip_2")
RECEIVING = ("tip_3", "tip_4")
PHASES = ("approach", "reconfigure", "transfer", "retreat")


def object_surface(scenario: Scenario) -> RoundedRectangle:
    """The scenario's object surface."""
    o = scenario["object"]
    return RoundedRectangle(o["flat_half_x"], o["flat_half_y"], o["radius"], o["height"])


def object_pose(scenario: Scenario) -> tuple[FloatArray, FloatArray]:
    """The object's (held still) reference pose ``(R, p)``."""
    o = scenario["object"]
    return rot_z(float(o["yaw"])), np.array(o["position"], dtype=float)


def build_grasp(scenario: Scenario, robot: Robot) -> Grasp:
    """The four planar contacts; tips 1, 2 fixed and active, tips 3, 4 inactive (sliding)."""
    pads, surface = scenario["pads"], object_surface(scenario)
    contacts, active = [], []
    for tip in (*HOLDING, *RECEIVING):
        kind = ContactType.PLANAR_FIXED if tip in HOLDING else ContactType.PLANAR_SLIDING
        contacts.append(
            Contact(tip, surface, kind, pads["rest_length"], pads["stiffness"], pads["damping"])
        )
        active.append(tip in HOLDING)
    return Grasp(robot, contacts, active, PLANAR_TWIST_ROWS)


def build_stack(scenario: Scenario, robot: Robot) -> TaskStack:
    """The paper's priority order (Fig. 9), then the approach/retreat tasks, then posture.

    The fingertip tasks come after the manipulability and palm inequalities: moving a free
    finger is the least important thing the stack does besides posture, and it must not
    drive a finger below ``w_bar`` (A's retreat would).
    """
    g, lim = scenario["gains"], scenario["limits"]
    q0 = scenario.start_q
    fingertips: list[Task] = [
        FingertipPositionTask(t, np.zeros(3), g["fingertip"], rows=(0, 1)) for t in robot.fingertips
    ]
    a, b = lim["palm_semi_axes"]
    tasks: list[Task | list[Task]] = [
        ObjectPoseTask(g["object_pose"]),
        ForceResidualTask(g["force_residual"], form=g["residual_form"]),
        MomentResidualTask(
            g["moment_residual"], form=g["residual_form"], moment_scale=g["moment_scale"]
        ),
        [
            ManipulabilityTask(
                t,
                lim["manipulability_threshold_m2"],
                g["manipulability"],
                margin=lim["manipulability_margin"],
            )
            for t in robot.fingertips
        ],
        [PalmDistanceTask(p, (a, b, math.inf), g["palm"]) for p in robot.palms],
        fingertips,
        PostureTask(q0, g["posture"]),
    ]
    weights = scenario["projection"]
    constraints = [
        JointLimits.band(
            robot,
            degrees=lim["joint_band_deg"],
            k=lim["joint_cost_k"],
            delta=lim["joint_cost_delta"],
            weight=weights["weight_joint_limits"],
        ),
        FingerDistance(
            safety_distance=lim["finger_safety_distance"],
            k=lim["finger_cost_k"],
            weight=weights["weight_finger_distance"],
        ),
        ObjectClearance(
            min_distance=lim["link_clearance"],
            influence=lim["link_influence"],
            weight=weights["weight_object_clearance"],
        ),
        ContactDomain(),
        ContactSpeed(lim["contact_speed"], lim["contact_turn_rate"]),
    ]
    return TaskStack(tasks, constraints, dt=scenario.dt)


def build_controller(
    scenario: Scenario, solver: str = "hqp", backend: str = "proxqp", integrator: str | None = None
) -> Controller:
    """Robot, grasp, stack, controller and phase supervisor of the scenario, at its start.

    The start configuration is made exact first (:func:`settle`): the main task alone moves
    gripper A until the object pose through tips 1, 2 equals the reference.
    """
    robot = Robot.load(scenario["robot"]["name"])
    p = scenario["projection"]
    policy = scenario.data.get("controller", {})
    controller = Controller(
        build_grasp(scenario, robot),
        build_stack(scenario, robot),
        solver=solver,
        backend=backend,
        dt=scenario.dt,
        integrator=integrator or scenario["scenario"]["integrator"],
        sequencer_options={
            "C_bar": p["C_bar"],
            "C_low": p["C_low"],
            "mu": p["mu"],
            "k_grad": p["k_grad"],
            "variant": p["variant"],
        },
        on_failure=policy.get("on_failure", "hold"),
        max_hold_time=policy.get("max_hold_time", 0.1),
    )
    phases = ExchangePhases(scenario)
    controller.phases = phases
    phases.start(controller)
    return controller


def settle(controller: Controller, tolerance: float = 1e-12, max_ticks: int = 2000) -> int:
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


def smooth_ramp(fraction: float) -> float:
    """``3 s^2 - 2 s^3`` of ``s`` clipped to [0, 1]: zero slope at both ends."""
    s = min(max(fraction, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


@dataclass
class PhaseEvent:
    """A phase change or contact event of the exchange."""

    time: float
    what: str


@dataclass
class ExchangePhases:
    """Supervisor of the exchange phases; :func:`wbqp.simulate` calls :meth:`update` each tick.

    Attributes:
        phase: The current phase (one of :data:`PHASES`).
        events: What happened when (touches, phase changes, release).
    """

    scenario: Scenario
    phase: str = "approach"
    events: list[PhaseEvent] = field(default_factory=list)
    _transfer_start: float = 0.0

    def start(self, controller: Controller) -> None:
        """Forces, the exact start (tips 1, 2), approach targets for tips 3, 4."""
        R, p = object_pose(self.scenario)
        forces = [self.scenario["phases"]["holding_force"]] * 2 + [0.0, 0.0]
        robot, start = controller.grasp.robot, self.scenario.start_q
        if start.shape != (robot.nq,):
            raise ScenarioError(
                f"{self.scenario.path}: robot.start_q must have {robot.nq} numbers (the "
                f"coordinates of {robot.name!r}), got {start.size}"
            )
        allow = bool(self.scenario["robot"].get("allow_outside_limits", False))
        problem = None if allow else limits_problem(robot, start)
        if problem is not None:
            raise ScenarioError(
                f"{self.scenario.path}: robot.start_q: {problem}; set "
                "robot.allow_outside_limits = true to start there anyway"
            )
        controller.reset(self.scenario.start_q, R, p, forces=forces, allow_outside_limits=allow)
        settle(controller)
        for tip in controller.grasp.robot.fingertips:
            controller.stack.enable(f"fingertip_{tip}", tip in RECEIVING)
        self._aim(controller)
        self.events.append(PhaseEvent(controller.state.time, "approach"))

    def _aim(self, controller: Controller) -> None:
        """Approach targets: the surface point nearest each approaching tip, pad pressed in.

        Re-aimed every tick, so a tip that a constraint pushes sideways (finger distance)
        approaches the surface where it now is instead of stalling against the constraint.
        """
        grasp, state = controller.grasp, controller.state
        R, p = state.object_rotation, state.object_position
        grasp.robot.update(state.q)
        for tip in RECEIVING:
            i = grasp.index(tip)
            if grasp.active[i]:
                continue
            contact = grasp.contacts[i]
            local = R.T @ (grasp.robot.frame_position(tip) - p)
            sp = contact.surface.evaluate(contact.surface.project(local))
            depth = contact.rest_length - self.scenario["phases"]["approach_depth"]
            task = controller.stack.task(f"fingertip_{tip}")
            assert isinstance(task, FingertipPositionTask)
            task.set_target(p + R @ (sp.point + depth * sp.normal))

    def pad_gap(self, controller: Controller, tip: str) -> float:
        """Signed distance of the fingertip's pad surface to the object (m), < 0 pressed in."""
        grasp, state = controller.grasp, controller.state
        contact = grasp.contacts[grasp.index(tip)]
        grasp.robot.update(state.q)
        R, p = state.object_rotation, state.object_position
        local = R.T @ (grasp.robot.frame_position(tip) - p)
        sp = contact.surface.evaluate(contact.surface.project(local))
        return float((local - sp.point) @ sp.normal) - contact.rest_length

    def update(self, t: float, controller: Controller) -> None:
        """Advance the phase logic before the tick at time ``t``."""
        ph = self.scenario["phases"]
        if self.phase == "approach":
            self._approach(t, controller)
        elif self.phase == "reconfigure" and t >= ph["reconfigure_end"]:
            grasp = controller.grasp
            for tip in RECEIVING:
                grasp = grasp.with_type(tip, ContactType.PLANAR_FIXED)
            controller.set_grasp(grasp)
            self._transfer_start = t
            self._switch(t, "transfer")
        if self.phase == "transfer":
            self._transfer(t, controller)

    def _approach(self, t: float, controller: Controller) -> None:
        ph = self.scenario["phases"]
        grasp = controller.grasp
        for tip in RECEIVING:
            i = grasp.index(tip)
            if not grasp.active[i] and self.pad_gap(controller, tip) <= 0.0:
                grasp = grasp.with_active(tip, True)
                controller.set_grasp(grasp)
                forces = controller.desired_forces.copy()
                forces[i] = ph["sliding_force"]
                controller.set_desired_forces(forces)
                controller.stack.disable(f"fingertip_{tip}")
                self.events.append(PhaseEvent(t, f"{tip} touches"))
        if all(grasp.active):
            self._switch(t, "reconfigure")
            return
        self._aim(controller)
        if t >= ph["approach_end"] and not any("late" in e.what for e in self.events):
            self.events.append(PhaseEvent(t, "approach late: tips not in contact yet"))

    def _transfer(self, t: float, controller: Controller) -> None:
        ph = self.scenario["phases"]
        s = smooth_ramp((t - self._transfer_start) / ph["ramp_duration"])
        hold, slide = ph["holding_force"], ph["sliding_force"]
        grasp = controller.grasp
        forces = np.zeros(len(grasp.contacts))
        for tip in RECEIVING:
            forces[grasp.index(tip)] = slide + (hold - slide) * s
        for tip in HOLDING:
            forces[grasp.index(tip)] = hold * (1.0 - s)
        controller.set_desired_forces(forces)
        if hold * (1.0 - s) > ph["release_force"]:
            return
        robot = grasp.robot
        robot.update(controller.state.q)
        dx, dy = ph["retreat_offset"]
        for tip, sign in zip(HOLDING, (1.0, -1.0)):
            grasp = grasp.with_active(tip, False)
            task = controller.stack.task(f"fingertip_{tip}")
            assert isinstance(task, FingertipPositionTask)
            task.set_target(robot.frame_position(tip) + np.array([dx, sign * dy, 0.0]))
            controller.stack.enable(task.name)
        controller.set_grasp(grasp)
        self.events.append(PhaseEvent(t, "tips 1, 2 released"))
        self._switch(t, "retreat")

    def _switch(self, t: float, phase: str) -> None:
        self.phase = phase
        self.events.append(PhaseEvent(t, phase))
