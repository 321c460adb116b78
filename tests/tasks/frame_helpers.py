"""Helpers of the frame-task tests: states without contacts, random poses, finite differences."""

from __future__ import annotations

import numpy as np

from wbqp.control import Controller
from wbqp.control.stack import TaskStack
from wbqp.model.grasp import Grasp
from wbqp.model.rotations import exp3
from wbqp.model.state import SystemState


def free_state(grasp, q):
    """A state of ``q`` for a grasp (its contacts' eta from the geometry, identity object)."""
    eta = grasp.initial_eta(np.asarray(q, dtype=float), np.eye(3), np.zeros(3))
    return SystemState.create(q, eta, np.full(len(grasp.contacts), 2e-5))


def random_configuration(robot, rng, margin=0.05):
    """A uniform configuration inside the joint limits (shrunk by ``margin`` rad)."""
    lower = np.maximum(robot.lower_limits, -np.pi) + margin
    upper = np.minimum(robot.upper_limits, np.pi) - margin
    return rng.uniform(lower, upper)


def rotation_away(R, rng, low=1.5, high=2.8):
    """``R`` turned by a random axis and an angle in ``[low, high]`` rad (a large error)."""
    axis = rng.normal(size=3)
    return R @ exp3(rng.uniform(low, high) * axis / np.linalg.norm(axis))


def move(grasp, state, j, h):
    """The state moved by ``h`` along column ``j`` of ``q~`` (joints through integrate)."""
    robot = grasp.robot
    nv = robot.nv
    if j < nv:
        step = np.zeros(nv)
        step[j] = h
        integrate = getattr(robot, "integrate", None)
        q = integrate(state.q, step) if integrate is not None else state.q + step
        return state.replace(q=np.asarray(q, dtype=float))
    x = grasp.pack(state)
    x[j] += h
    return grasp.unpack(state, x)


def finite_difference(fun, grasp, state, h=1e-6):
    """Central differences of ``fun(state)`` over the columns of ``q~``."""
    columns = [
        (
            np.atleast_1d(fun(move(grasp, state, j, h)))
            - np.atleast_1d(fun(move(grasp, state, j, -h)))
        )
        / (2 * h)
        for j in range(grasp.n)
    ]
    return np.column_stack(columns)


def assert_jacobian_matches(task, grasp, state, rtol=1e-7):
    """``edot = -J q~dot``: ``J = -de/dq~`` by central differences."""
    J = task.compute_jacobian(grasp, state)
    fd = -finite_difference(lambda s: task.compute_error(grasp, s), grasp, state)
    assert J.shape == fd.shape == (task.compute_error(grasp, state).shape[0], grasp.n)
    np.testing.assert_allclose(J, fd, rtol=0, atol=rtol * max(1.0, float(np.abs(fd).max())))


def run_closed_loop(robot, levels, q0, steps, dt=0.01, constraints=None):
    """A no-contact :class:`Controller` on ``levels`` (+ posture, joint limits); yields states."""
    from wbqp.constraints import JointLimits
    from wbqp.tasks import PostureTask

    stack = TaskStack(
        [*levels, PostureTask(q0)],
        [JointLimits(robot)] if constraints is None else constraints,
    )
    controller = Controller(Grasp(robot, []), stack, dt=dt)
    controller.reset(q0)
    for _ in range(steps):
        controller.step()
        yield controller.grasp, controller.state


def nearby_goal(robot, q0, rng, spread=0.4, margin=0.1):
    """A configuration within ``spread`` rad of ``q0`` per joint, inside the limits."""
    lower = robot.lower_limits + margin
    upper = robot.upper_limits - margin
    return np.clip(q0 + rng.uniform(-spread, spread, q0.shape), lower, upper)
