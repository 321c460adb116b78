"""Prioritized fingertip IK on Alex (example-robot-data's alex_psyonic_hands), in a few lines.

Level 1: the index and thumb tips of both hands go to targets 2 cm away; level 2: the other
six tips stay where they are; level 3: posture. Joint limits are hard at every level. The
robot comes with its profile: four coupled fingers per hand (q2 follows q1) and the neck
locked, so the controller works on 29 coordinates.

Run: python examples/alex_fingertip_ik.py
"""

from __future__ import annotations

import numpy as np

import wbqp
from wbqp.constraints import JointLimits
from wbqp.tasks import FingertipPositionTask, PostureTask


def main(ticks: int = 200, dt: float = 0.01) -> float:
    """Run the IK loop; return the worst level-1 tip error at the end (m)."""
    robot = wbqp.Robot.load("alex_psyonic_hands")
    q = robot.default_posture()
    main_tips = [t for t in robot.fingertips if "_index_" in t or "_thumb_" in t]
    other_tips = [t for t in robot.fingertips if t not in main_tips]
    offset = np.array([0.0, 0.0, 0.02])  # 2 cm up
    level1 = [FingertipPositionTask(t, robot.frame_position(t, q) + offset) for t in main_tips]
    level2 = [FingertipPositionTask(t, robot.frame_position(t, q)) for t in other_tips]
    ik = wbqp.IKSolver(robot, [level1, level2, PostureTask(q)], [JointLimits()], dt=dt)
    for _ in range(ticks):
        q = robot.integrate(q, ik.solve(q), dt)
    errors = [np.linalg.norm(task.target - robot.frame_position(task.tip, q)) for task in level1]
    print(f"{robot.name}: {robot.nv} coordinates, {len(robot.fingertips)} fingertips")
    print(f"level-1 tip errors after {ticks} ticks: max {max(errors) * 1e3:.4f} mm")
    assert ik.last_solution is not None
    print(f"level violations at the last tick: {np.array2string(ik.last_solution.violations)}")
    return max(errors)


if __name__ == "__main__":
    main()
