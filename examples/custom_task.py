"""Write your own task: an error, its Jacobian, a finite-difference check, and a stack.

The task here is a gripper's *aperture*: the distance ``d = |p_a - p_b|`` between two
fingertips should reach ``d*``. The contract (``wbqp/tasks/base.py``, as in pink and mink):

* ``compute_error(grasp, state) -> e`` (k,): zero when the task is achieved, here
  ``e = d* - d``;
* ``compute_jacobian(grasp, state) -> J`` (k, n) over ``q~ = [q; eta_free]`` with
  ``edot = -J q~dot`` at a fixed target, here ``J = u^T (J_a - J_b)`` with
  ``u = (p_a - p_b) / d`` and ``J_a``, ``J_b`` the tips' positional Jacobians.

The stack asks ``J q~dot = K e``; the priority belongs to the stack, not to the task. The
script checks ``J`` against central finite differences of ``e`` (seeded random directions,
``robot.integrate`` for the perturbation), then opens gripper A by 1 cm and closes gripper B
by 1 cm at level 1, with the posture at level 2 and hard joint limits, on the planar robot.

Run: python examples/custom_task.py
"""

from __future__ import annotations

import numpy as np

import wbqp
from wbqp.constraints import JointLimits
from wbqp.model.grasp import Grasp
from wbqp.model.state import SystemState
from wbqp.tasks import PostureTask, Task


class ApertureTask(Task):
    """Distance between two fingertips: ``J q~dot = K (d* - |p_a - p_b|)``.

    Args:
        tip_a, tip_b: Fingertip frame names.
        target: Desired distance ``d*`` (m).
        gain: ``K`` (1/s).
    """

    def __init__(self, tip_a: str, tip_b: str, target: float, gain: float = 10.0):
        super().__init__(f"aperture_{tip_a}_{tip_b}", gain)
        self.tip_a, self.tip_b, self.target = tip_a, tip_b, float(target)

    def distance(self, grasp: Grasp, state: SystemState) -> float:
        """``|p_a - p_b|`` (m)."""
        robot = grasp.robot
        robot.update(state.q)
        return float(
            np.linalg.norm(robot.frame_position(self.tip_a) - robot.frame_position(self.tip_b))
        )

    def compute_error(self, grasp: Grasp, state: SystemState) -> np.ndarray:
        """``[d* - d]`` (1,) (m)."""
        return np.array([self.target - self.distance(grasp, state)])

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> np.ndarray:
        """``u^T (J_a - J_b)`` on the joint columns, zero on the contact variables (1, n)."""
        robot = grasp.robot
        robot.update(state.q)
        offset = robot.frame_position(self.tip_a) - robot.frame_position(self.tip_b)
        u = offset / np.linalg.norm(offset)
        J = np.zeros((1, grasp.n))
        J[0, : robot.nv] = u @ (
            robot.frame_jacobian(self.tip_a)[:3] - robot.frame_jacobian(self.tip_b)[:3]
        )
        return J


def finite_difference_error(task: Task, robot: wbqp.Robot, q: np.ndarray, seed: int = 0) -> float:
    """Largest ``|J v + (e(q (+) h v) - e(q (-) h v)) / 2h|`` over random unit directions ``v``."""
    grasp = Grasp(robot, [])  # no contact: q~ = q

    def state(q_: np.ndarray) -> SystemState:
        return SystemState(q_, np.zeros((0, 5)), np.zeros(0))

    rng = np.random.default_rng(seed)
    J = task.compute_jacobian(grasp, state(q))
    h, worst = 1e-6, 0.0
    for _ in range(10):
        v = rng.standard_normal(robot.nv)
        v /= np.linalg.norm(v)
        e_plus = task.compute_error(grasp, state(robot.integrate(q, v, h)))
        e_minus = task.compute_error(grasp, state(robot.integrate(q, v, -h)))
        worst = max(worst, float(np.abs(J @ v + (e_plus - e_minus) / (2 * h)).max()))
    return worst


def main(ticks: int = 150, dt: float = 0.01) -> tuple[float, float]:
    """Check the Jacobian, run the IK loop; return (finite-difference error, final error in m)."""
    robot = wbqp.Robot.load("planar_bimanual")
    q = wbqp.load_scenario("object_exchange").start_q  # the exchange's start, object held by A

    def aperture(tip_a: str, tip_b: str) -> float:
        return float(
            np.linalg.norm(robot.frame_position(tip_a, q) - robot.frame_position(tip_b, q))
        )

    start = {"A": aperture("tip_1", "tip_2"), "B": aperture("tip_3", "tip_4")}
    open_a = ApertureTask("tip_1", "tip_2", target=start["A"] + 0.01)
    close_b = ApertureTask("tip_3", "tip_4", target=start["B"] - 0.01)
    fd_error = max(finite_difference_error(task, robot, q) for task in (open_a, close_b))
    print(f"Jacobian vs central finite differences: max error {fd_error:.2e} m/rad")

    ik = wbqp.IKSolver(robot, [[open_a, close_b], PostureTask(q)], [JointLimits()], dt=dt)
    for _ in range(ticks):
        q = robot.integrate(q, ik.solve(q), dt)
    finals = {"A": aperture("tip_1", "tip_2"), "B": aperture("tip_3", "tip_4")}
    for gripper, task in (("A", open_a), ("B", close_b)):
        before, after, target = start[gripper] * 1e3, finals[gripper] * 1e3, task.target * 1e3
        print(f"gripper {gripper} aperture: {before:.3f} -> {after:.3f} mm (target {target:.3f})")
    final = max(abs(finals["A"] - open_a.target), abs(finals["B"] - close_b.target))
    print(f"largest aperture error after {ticks} ticks of {dt * 1e3:g} ms: {final * 1e3:.2e} mm")
    return fd_error, final


if __name__ == "__main__":
    main()
