"""The 39-joint fingertip IK problem on Alex (``alex_psyonic_hands``) with conflicting levels.

Robot: example-robot-data's ``alex_psyonic_hands`` (39 revolute joints, fixed base, no
coupling), its 10 ``<side>_<finger>_anchor`` frames as fingertips, no object (a grasp
without contacts). Stack, highest priority first:

1. the index and thumb tips of both hands (4 tips, 12 rows), gain 10 /s;
2. the six other tips (18 rows), gain 10 /s;
3. a posture task towards the start posture ``q0`` (39 rows), gain 1 /s;

under the joint limits (velocity dampers, hard). The start ``q0`` is the sphere-grasp posture of the
Alex profile (``robots/alex_psyonic_hands.toml``). Each tip's target is its position at ``q0`` plus
a smooth periodic offset (3 cm sinusoids per axis, phases spread over the tips, period 4 s); during
40 % of every period the ``Left_middle`` target (level 2) is moreover pushed 0.25 m forward (smooth
ramps), out of reach of a hand whose index and thumb keep their level-1 targets: level 2 then
conflicts with level 1 and with the joint limits (it is left with what level 1 leaves), while level
1 stays feasible, so its linearised residual must stay at round-off. (Pushing a level-1 target
instead, :data:`PUSHED_TIP` = ``Left_index_anchor``, makes level 1 conflict with the limits:
``tests/hierarchy/test_conflicts.py`` keeps saved ticks of that case.) The targets are a pure
function of the tick index (:meth:`AlexIkProblem.targets`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

SIDES = ("Left", "Right")
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
TIPS: tuple[str, ...] = tuple(f"{s}_{f}_anchor" for s in SIDES for f in FINGERS)
"""The 10 fingertip frames, left hand first."""
LEVEL1_TIPS: tuple[str, ...] = (
    "Left_index_anchor",
    "Left_thumb_anchor",
    "Right_index_anchor",
    "Right_thumb_anchor",
)
LEVEL2_TIPS: tuple[str, ...] = tuple(t for t in TIPS if t not in LEVEL1_TIPS)
PUSHED_TIP = "Left_middle_anchor"

DT_S = 0.01
"""Control period (s)."""
TICKS = 3000
"""Ticks of the probe (30 s)."""
PERIOD_TICKS = 400
"""Period of the target motion (4 s)."""
AMPLITUDE_M = 0.03
"""Amplitude of each target's sinusoidal offset per axis (m)."""
PUSH_M = 0.25
"""How far the pushed target moves out (m)."""
PUSH_DIRECTION = (1.0, 0.0, 0.0)
"""World direction of the push (forward, away from the torso)."""
PUSH_WINDOW = (0.45, 0.8)
"""Fractions of the period at which the push starts and ends (plateau between the ramps)."""
PUSH_RAMP = 0.05
"""Duration of each push ramp, as a fraction of the period."""
TIP_GAIN = 10.0
POSTURE_GAIN = 1.0

COUPLING_RATIO = 1.05851325
COUPLING_OFFSET = 0.72349796
"""Finger coupling ``q2 = ratio q1 + offset`` (the Alex profile); the posture follows it."""

_SPHERE_GRASP: dict[str, float] = {
    "SpineYaw": 0.035,
    "SpineRoll": -0.006,
    "SpinePitch": -0.289,
    "LeftShoulderPitch": -0.224,
    "LeftShoulderRoll": -0.031,
    "LeftShoulderYaw": -0.409,
    "LeftElbowPitch": -1.265,
    "LeftWristYaw": 0.244,
    "LeftWristRoll": 0.228,
    "LeftGripperYaw": 0.138,
    "Left_index_q1": 0.089,
    "Left_middle_q1": 0.099,
    "Left_thumb_q1": -1.522,
    "Left_thumb_q2": 0.086,
    "RightShoulderPitch": -0.261,
    "RightShoulderRoll": -0.006,
    "RightShoulderYaw": 0.408,
    "RightElbowPitch": -1.243,
    "RightWristYaw": -0.184,
    "RightWristRoll": -0.374,
    "RightGripperYaw": -0.108,
    "Right_index_q1": 0.150,
    "Right_middle_q1": 0.182,
    "Right_thumb_q1": -0.587,
    "Right_thumb_q2": 0.287,
}
"""The sphere-grasp posture of robots/alex_psyonic_hands.toml (rad); joints not listed are 0."""


def sphere_grasp_posture(joint_names: list[str]) -> FloatArray:
    """``q0``: the profile's sphere-grasp posture, finger ``q2`` on the coupling curve.

    Finger (not thumb) ``q2 = 1.05851325 q1 + 0.72349796`` with ``q1`` as listed (0 if not).
    """
    q = np.zeros(len(joint_names))
    for i, name in enumerate(joint_names):
        if name in _SPHERE_GRASP:
            q[i] = _SPHERE_GRASP[name]
        elif name.endswith("_q2") and "thumb" not in name:
            q1 = _SPHERE_GRASP.get(name[:-1] + "1", 0.0)
            q[i] = COUPLING_RATIO * q1 + COUPLING_OFFSET
    return q


def _smooth_step(s: float) -> float:
    """``0`` for ``s <= 0``, ``1`` for ``s >= 1``, ``(1 - cos(pi s)) / 2`` between."""
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    return 0.5 * (1.0 - math.cos(math.pi * s))


def push_fraction(tick: int) -> float:
    """How much of :data:`PUSH_M` the pushed target has at ``tick`` (0..1, smooth)."""
    phase = (tick % PERIOD_TICKS) / PERIOD_TICKS
    start, end = PUSH_WINDOW
    return _smooth_step((phase - start) / PUSH_RAMP) * (
        1.0 - _smooth_step((phase - end) / PUSH_RAMP)
    )


@dataclass
class AlexIkProblem:
    """The built problem (see the module docstring).

    Attributes:
        robot: The robot.
        grasp: A grasp without contacts.
        stack: The task stack (3 levels, joint limits).
        q0: The start posture.
        initial_tips: Each tip's position at ``q0`` (world, m), in :data:`TIPS` order.
        tasks: The fingertip tasks by tip name.
        make_controller: A fresh controller at ``q0`` (``Controller(grasp, stack, ...)`` with
            the keyword arguments given, reset at ``q0``).
    """

    robot: object
    grasp: object
    stack: object
    q0: FloatArray
    initial_tips: FloatArray
    tasks: dict[str, object]
    make_controller: Callable[..., object]

    def targets(self, tick: int) -> FloatArray:
        """Target of every tip at ``tick`` (10, 3), :data:`TIPS` order; pure in ``tick``."""
        return tip_targets(self.initial_tips, tick)

    def set_targets(self, tick: int) -> None:
        """Give every fingertip task its target of ``tick``."""
        for name, target in zip(TIPS, self.targets(tick)):
            self.tasks[name].set_target(target)  # type: ignore[attr-defined]


def tip_targets(initial_tips: FloatArray, tick: int) -> FloatArray:
    """Targets (10, 3) at ``tick``: initial positions + sinusoids (+ the push of one tip)."""
    omega_t = 2.0 * math.pi * tick / PERIOD_TICKS
    out = np.array(initial_tips, dtype=np.float64, copy=True)
    for i in range(len(TIPS)):
        for axis in range(3):
            phase = 2.0 * math.pi * (0.1 * i + axis / 3.0)
            out[i, axis] += AMPLITUDE_M * math.sin(omega_t + phase)
    push = PUSH_M * push_fraction(tick)
    pushed = TIPS.index(PUSHED_TIP)
    for axis in range(3):
        out[pushed, axis] += push * PUSH_DIRECTION[axis]
    return out


def build_alex_ik_problem() -> AlexIkProblem:
    """Build the Alex fingertip IK problem (robot, grasp, stack, controller factory, targets).

    Raises:
        UnknownRobot: if example-robot-data (with Alex) is not installed.
    """
    from ..constraints import JointLimits
    from ..control import Controller, TaskStack
    from ..model.erd import urdf_path
    from ..model.grasp import Grasp
    from ..model.robot import Robot
    from ..tasks import FingertipPositionTask, PostureTask

    # the bare 39-joint model (its URDF mimic tags are broken: see robots/alex_psyonic_hands.toml)
    robot = Robot.from_urdf(
        urdf_path("alex_psyonic_hands"), TIPS, load_collision=False, use_mimic=False
    )
    q0 = sphere_grasp_posture(robot.joint_names)
    grasp = Grasp(robot, [])
    robot.update(q0)
    initial = np.array([robot.frame_position(t) for t in TIPS])
    tasks = {t: FingertipPositionTask(t, initial[i], gain=TIP_GAIN) for i, t in enumerate(TIPS)}
    level1 = [tasks[t] for t in LEVEL1_TIPS]
    level2 = [tasks[t] for t in LEVEL2_TIPS]
    stack = TaskStack(
        [level1, level2, PostureTask(q0, gain=POSTURE_GAIN)], [JointLimits()], dt=DT_S
    )

    def make_controller(**options: object) -> Controller:
        settings: dict[str, object] = {
            "solver": "hqp",
            "backend": "proxqp",
            "dt": DT_S,
            "on_failure": "hold",
        }
        settings.update(options)
        controller = Controller(grasp, stack, **settings)  # type: ignore[arg-type]
        controller.reset(q0)
        return controller

    return AlexIkProblem(robot, grasp, stack, q0, initial, dict(tasks), make_controller)
