"""A controller's parts from a scenario: robot, grasp, task stack, options, phase supervisor.

Nothing here is specific to one case study: the contacts come from ``[[contacts]]``, the
stack from ``[gains]``, ``[limits]`` and ``[projection]`` in the paper's priority order
(its Fig. 9) over every fingertip and palm of the robot, and the phase supervisor from
``[[phases]]`` (:mod:`wbqp.control.phases`). :func:`controller_parts` gathers them;
:func:`wbqp.control.clik.build_controller` (and ``Controller.from_scenario``, which forwards
to it) builds the controller from them and starts it. This module does not import
:mod:`wbqp.control.clik`, so there is no import circle between the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validate import FloatArray
from ..constraints import (
    ContactDomain,
    ContactSpeed,
    FingerDistance,
    HandClearance,
    JointLimits,
    ObjectClearance,
)
from ..constraints.base import Constraint
from ..constraints.finger_distance import CAN_MEET
from ..errors import ScenarioError
from ..model.contact import Contact, ContactType
from ..model.grasp import PLANAR_TWIST_ROWS, SPATIAL_TWIST_ROWS, Grasp
from ..model.robot import Robot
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
from .phases import PhaseSupervisor
from .stack import TaskStack


def build_grasp(scenario: Scenario, robot: Robot) -> Grasp:
    """The grasp of ``[[contacts]]``: one contact per entry, in file order.

    Each contact is on the object's surface with the ``[pads]`` values; it is active when
    its entry says so. Planar contact types keep the planar twist rows (x, y, yaw), the
    others all six.

    Raises:
        ScenarioError: for a ``tip`` that is not a fingertip of the robot (naming the file,
            the key, the value and the robot's fingertips).
    """
    pads, surface = scenario["pads"], scenario.object_surface()
    contacts, active = [], []
    for i, entry in enumerate(scenario["contacts"]):
        tip = entry["tip"]
        if tip not in robot.fingertips:
            raise ScenarioError(
                f"{scenario.path}: contacts[{i}].tip = {tip!r} is not a fingertip of robot "
                f"{robot.name!r} (fingertips: {', '.join(robot.fingertips) or 'none'})"
            )
        contacts.append(
            Contact(
                tip,
                surface,
                ContactType(entry["type"]),
                pads["rest_length"],
                pads["stiffness"],
                pads["damping"],
            )
        )
        active.append(bool(entry["active"]))
    rows = PLANAR_TWIST_ROWS if scenario.planar else SPATIAL_TWIST_ROWS
    return Grasp(robot, contacts, active, rows)


HAND_CLEARANCE = (0.005, 0.01)
"""``(d_min, influence)`` (m) of the hands' clearance in 3-D (ALEX.md: >= 5 mm between hands)."""


def build_stack(scenario: Scenario, robot: Robot) -> TaskStack:
    """The paper's priority order (Fig. 9), then the approach/retreat tasks, then posture.

    The fingertip tasks (one per fingertip of the robot, switched on by the phases that
    move a free tip) come after the manipulability and palm inequalities: moving a free
    finger is the least important thing the stack does besides posture, and it must not
    drive a finger below ``w_bar`` (a retreat would). They act on x, y in the planar case,
    on x, y, z otherwise.

    With 3-D contacts the stack is the same order over the six twist rows of every
    contact (the object pose task, eq. 21), with three changes: the manipulability rows
    use the fingertips' x, y, z (eq. 24 on the 3-row position Jacobian in actuated
    coordinates: ``|J|`` (m) for a 1-DOF coupled finger, ``sigma_1 sigma_2`` (m^2) for a
    2-DOF thumb); the fingertip distances keep the pairs that can meet
    (:data:`~wbqp.constraints.finger_distance.CAN_MEET`); and a robot with two palms and a
    collision model also keeps its hands :data:`HAND_CLEARANCE` apart
    (:class:`~wbqp.constraints.HandClearance`, weighed as the finger distances). The palm
    surface ``S`` is ``limits.palm_semi_axes``: ``(a, b)`` an elliptic cylinder about the
    object's z axis (the planar case), ``(a, b, c)`` an ellipsoid (eq. 26), about the
    palm frame's origin either way.
    """
    g, lim = scenario["gains"], scenario["limits"]
    q0 = scenario.start_q
    planar = scenario.planar
    rows = (0, 1) if planar else (0, 1, 2)
    fingertips: list[Task] = [
        FingertipPositionTask(t, np.zeros(3), g["fingertip"], rows=rows) for t in robot.fingertips
    ]
    axes = tuple(lim["palm_semi_axes"])
    semi_axes = (axes[0], axes[1], math.inf) if len(axes) == 2 else axes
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
                rows=(0, 1) if planar else rows,
            )
            for t in robot.fingertips
        ],
        [PalmDistanceTask(p, semi_axes, g["palm"]) for p in robot.palms],
        fingertips,
        PostureTask(q0, g["posture"]),
    ]
    weights = scenario["projection"]
    constraints: list[Constraint] = [
        JointLimits.band(
            robot,
            degrees=lim["joint_band_deg"],
            margin=lim["joint_margin"],
            k=lim["joint_cost_k"],
            delta=lim["joint_cost_delta"],
            weight=weights["weight_joint_limits"],
            velocity_limits=_joint_speeds(robot, lim["joint_speed"]),
        ),
        FingerDistance(
            safety_distance=lim["finger_safety_distance"],
            k=lim["finger_cost_k"],
            weight=weights["weight_finger_distance"],
            pairs=None if planar else CAN_MEET,
        ),
        ObjectClearance(
            min_distance=lim["link_clearance"],
            influence=lim["link_influence"],
            weight=weights["weight_object_clearance"],
        ),
        ContactDomain(),
        ContactSpeed(lim["contact_speed"], lim["contact_turn_rate"]),
    ]
    if not planar and len(robot.palms) == 2 and robot.collision_model is not None:
        d_min, influence = HAND_CLEARANCE
        constraints.insert(
            3,
            HandClearance(d_min, influence, weight=weights["weight_finger_distance"]),
        )
    return TaskStack(tasks, constraints, dt=scenario.dt)


def _joint_speeds(robot: Robot, bound: float) -> FloatArray | None:
    """Each joint's speed limit: its URDF limit, or ``bound`` (rad/s) where smaller (0: none).

    A bound keeps the hierarchy from buying a lower level's progress with joint rates an
    explicit Euler step cannot follow (near a singular finger chain, ``alex_bimanual_hold``).
    """
    if bound <= 0.0:
        return None
    urdf = robot.velocity_limits[robot.scalar_joints[1]].astype(float)
    urdf[~(np.isfinite(urdf) & (urdf > 0.0))] = np.inf
    return np.minimum(urdf, bound)


def build_supervisor(scenario: Scenario) -> PhaseSupervisor:
    """The phase supervisor of ``[[phases]]`` (:mod:`wbqp.control.phases`)."""
    return PhaseSupervisor(scenario["phases"], moment_scale=scenario["gains"]["moment_scale"])


def start_forces(scenario: Scenario) -> list[float]:
    """The desired normal force of each contact at the start (N), in contact order."""
    return [float(entry["force"]) for entry in scenario["contacts"]]


@dataclass(frozen=True)
class ControllerParts:
    """What a scenario's controller is built from.

    Attributes:
        robot: The scenario's robot (:meth:`Scenario.load_robot`).
        grasp: :func:`build_grasp`.
        stack: :func:`build_stack`.
        options: The keyword arguments of ``Controller`` (period, integrator, the projection
            law's sequencer options, the failure policy), with the solver and backend.
        supervisor: :func:`build_supervisor`.
    """

    robot: Robot
    grasp: Grasp
    stack: TaskStack
    options: dict[str, Any]
    supervisor: PhaseSupervisor


def controller_parts(
    scenario: Scenario,
    solver: str = "hqp",
    backend: str = "proxqp",
    integrator: str | None = None,
) -> ControllerParts:
    """The robot, grasp, stack, ``Controller`` options and phase supervisor of a scenario.

    Args:
        scenario: A loaded scenario.
        solver: ``"hqp"`` or ``"projection"``.
        backend: The QP backend of the hierarchy.
        integrator: ``"euler"`` or ``"rk4"`` (default: the scenario's).
    """
    robot = scenario.load_robot()
    p = scenario["projection"]
    policy = scenario.data.get("controller", {})
    options = {
        "solver": solver,
        "backend": backend,
        "dt": scenario.dt,
        "integrator": integrator or scenario["scenario"]["integrator"],
        "sequencer_options": {
            "C_bar": p["C_bar"],
            "C_low": p["C_low"],
            "mu": p["mu"],
            "k_grad": p["k_grad"],
            "variant": p["variant"],
        },
        "on_failure": policy.get("on_failure", "hold"),
        "max_hold_time": policy.get("max_hold_time", 0.1),
    }
    return ControllerParts(
        robot,
        build_grasp(scenario, robot),
        build_stack(scenario, robot),
        options,
        build_supervisor(scenario),
    )
