"""Shared fixtures: the bundled planar bimanual robot and the case-study joint vectors."""

from __future__ import annotations

import os

import numpy as np
import pytest

from wbqp.model.robot import Robot

# CASE_STUDY.md, per gripper: arm a1 a2 a3, finger one f1 f2, finger two f1 f2 [rad].
Q_A = np.array([0.587, -1.177, 0.306, 1.404, -1.658, -0.887, 1.597])
Q_B0 = np.array([-0.903, 1.391, -0.013, -1.094, 1.658, 0.757, -1.206])


@pytest.fixture(scope="module")
def planar_robot() -> Robot:
    """The bundled planar bimanual robot (one per test module)."""
    return Robot.load("planar_bimanual")


@pytest.fixture
def qA() -> np.ndarray:
    """Gripper A's start configuration (7,)."""
    return Q_A.copy()


@pytest.fixture
def qB0() -> np.ndarray:
    """Gripper B's start configuration (7,)."""
    return Q_B0.copy()


@pytest.fixture
def q_start(qA: np.ndarray, qB0: np.ndarray) -> np.ndarray:
    """The full 14-joint start configuration [qA; qB0]."""
    return np.concatenate([qA, qB0])


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the hierarchy's and the rows' numba kernels (or load them) before any test.

    The first compile of a fresh install takes about a minute and writes numba's on-disk
    cache: done here once, no test that starts fresh processes (which read that cache)
    compiles them again in each, in parallel.
    """
    from wbqp.hierarchy import compiled

    if compiled.AVAILABLE and os.environ.get("WBQP_COMPILED", "1").strip() != "0":
        compiled.warm_up()
        from wbqp.control import Controller

        Controller.from_scenario("object_exchange")  # and the row kernels, at its reset
