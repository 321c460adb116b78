"""Fixtures of the PyBullet plant tests: the scenario, the robot, one-finger configurations."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pytest

from wbqp.model.robot import Robot
from wbqp.scenario import Scenario, load_scenario

pytest.importorskip("pybullet")

L, K = 0.005, 5.0e4  # CASE_STUDY.md pads
F_D = 2.0  # N, the one-finger test's desired force


@dataclass(frozen=True)
class Refs:
    """The three fields of a stage-1 command the plant reads."""

    q: np.ndarray
    qdot: np.ndarray
    forces: np.ndarray


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    return load_scenario("object_exchange")


@pytest.fixture(scope="session")
def robot() -> Robot:
    return Robot.load("planar_bimanual")


def tip_gap(robot: Robot, scenario: Scenario, q: np.ndarray, tip: str) -> tuple[float, np.ndarray]:
    """Signed distance of a tip (pad centre) to the object boundary, and the outward normal.

    Independent of the plant's pad code: ``signed_distance_2d`` and a finite-difference normal.
    """
    surface = scenario.object_surface()
    p = robot.frame_position(tip, q)
    gap = surface.signed_distance_2d(p)
    h = 1e-7
    grad = np.array(
        [
            (surface.signed_distance_2d(p + h * e) - surface.signed_distance_2d(p - h * e))
            / (2 * h)
            for e in np.eye(3)
        ]
    )
    grad[2] = 0.0
    return float(gap), grad / np.linalg.norm(grad)


def place(
    robot: Robot, scenario: Scenario, q: np.ndarray, tip: str, gap: float, cols: Sequence[int]
) -> np.ndarray:
    """Move the given finger joints (minimal-norm Newton) until the tip is at ``gap``."""
    q = q.copy()
    cols = list(cols)
    for _ in range(30):
        g, n = tip_gap(robot, scenario, q, tip)
        a = n @ robot.frame_jacobian(tip, q)[:3, cols]
        q[cols] += a * (gap - g) / (a @ a)
    assert abs(tip_gap(robot, scenario, q, tip)[0] - gap) < 1e-9
    return q


@pytest.fixture(scope="session")
def one_finger(robot: Robot, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(q_start, q_ref): only tip 1 near the object; at the reference its pad is
    compressed by f_d / k; at the start it is 1 mm short of touching."""
    q = scenario.start_q.copy()
    q[7] += 0.4  # gripper B swung away
    q = place(robot, scenario, q, "tip_2", L + 0.01, [5, 6])  # finger 2 off the object
    q_ref = place(robot, scenario, q, "tip_1", L - F_D / K, [3, 4])
    q_start = place(robot, scenario, q, "tip_1", L + 0.001, [3, 4])
    return q_start, q_ref
