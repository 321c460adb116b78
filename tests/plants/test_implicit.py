"""Linearly implicit physics steps of the PyBullet plant (wbqp.plants.implicit)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbqp.constraints.object_clearance import ObjectClearance
from wbqp.control import Controller
from wbqp.control.force import ForceGains
from wbqp.errors import SimulationDiverged
from wbqp.plants.bullet import BulletPlant, make_plant
from wbqp.plants.implicit import implicit_torques
from wbqp.simulation import simulate

from .conftest import F_D, Refs


def test_implicit_torques_make_the_explicit_step_backward_euler():
    """With the returned forces, PyBullet's semi-implicit step ``M (v+ - v) = h (F' - c)``
    is backward Euler on the linear forces ``F + K (q+ - q) + D (v+ - v)``."""
    rng = np.random.default_rng(3)
    n, h = 7, 2e-3
    B = rng.normal(size=(n, n))
    M = B @ B.T + n * np.eye(n)
    K, D = -1e4 * np.eye(n) + rng.normal(size=(n, n)), -50 * np.eye(n) + rng.normal(size=(n, n))
    c, F, v = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    forces = implicit_torques(h, M, c, F, K, D, v)
    v_next = v + h * np.linalg.solve(M, forces - c)
    backward = M @ (v_next - v) - h * (F - c + K @ (h * v_next) + D @ (v_next - v))
    assert np.abs(backward).max() < 1e-12 * np.abs(F).max() / h


@pytest.fixture(scope="module")
def loaded(scenario):
    """A plant 0.4 s into the exchange: four contacts, tips 1, 2 holding with friction."""
    scenario = scenario.for_plant("bullet")
    controller = Controller.from_scenario(scenario)
    plant = make_plant("bullet", scenario)
    assert isinstance(plant, BulletPlant)
    plant.reset(controller.state.q)
    simulate(scenario, controller, plant, 0.4, progress=False)
    command = controller.step()
    yield plant, command
    plant.close()


def _forces(plant: BulletPlant, command, x: np.ndarray, v: np.ndarray):
    """Stage 2's torques plus the pads' generalized forces at a robot-and-object state."""
    nv = plant.robot.nv
    plant._q, plant._qdot = x[:nv].copy(), v[:nv].copy()
    plant._object_state, plant._object_rate = x[nv:].tolist(), v[nv:].tolist()
    evaluation = plant._evaluate()
    law = plant.controller._law(command.q, command.qdot, command.forces, plant.time_step)
    kept = list(plant.controller._integral)
    sensed = plant._sense(evaluation.pad)
    tau = law(plant._q, plant._qdot, sensed, evaluation.pad.normal, evaluation.tips,
              evaluation.positions)  # fmt: skip
    plant.controller._integral = kept
    robot, obj = plant._pad_generalized_forces(evaluation.pad, evaluation.tips.jacobians)
    return np.concatenate([tau + robot, obj]), evaluation


def test_stiff_force_jacobians_match_finite_differences(loaded):
    plant, command = loaded
    saved = (plant._q, plant._qdot, plant._object_state, plant._object_rate)
    x0 = np.concatenate([plant._q, plant._object_state])
    v0 = np.concatenate([plant._qdot, plant._object_rate])
    try:
        _, evaluation = _forces(plant, command, x0, v0)
        pad = evaluation.pad
        assert all(pad.touching) and min(pad.normal_force) > 0.01
        assert plant._stiff is not None
        data = plant.controller._data
        pin.crba(plant.robot.model, data, x0[: plant.robot.nv])
        upper = np.triu(data.M)
        K, D = plant._stiff(
            upper + np.triu(upper, 1).T,
            evaluation.tips.jacobians,
            pad.normal,
            pad.normal_force,
            plant.pads.friction,
            pad.relative_velocity,
            pad.offset,
            command.forces > 0,
        )
        n, eps = x0.size, 1e-7
        K_fd, D_fd = np.zeros((n, n)), np.zeros((n, n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = eps
            K_fd[:, j] = (_forces(plant, command, x0 + e, v0)[0]
                          - _forces(plant, command, x0 - e, v0)[0]) / (2 * eps)  # fmt: skip
            D_fd[:, j] = (_forces(plant, command, x0, v0 + e)[0]
                          - _forces(plant, command, x0, v0 - e)[0]) / (2 * eps)  # fmt: skip
    finally:
        plant._q, plant._qdot, plant._object_state, plant._object_rate = saved
        plant._evaluation = None
    # what is left out (the normals turning, f_n times dn/dq; the friction moment about the
    # pad centre) is of the order of the forces, not of the stiffnesses: 0.2 % here
    assert np.abs(K - K_fd).max() < 2e-3 * np.abs(K_fd).max()
    assert np.abs(D - D_fd).max() < 5e-3 * np.abs(D_fd).max()
    assert np.abs(K_fd).max() > 1e4 and np.abs(D_fd).max() > 100  # stiff pads and friction


def test_the_jacobians_follow_new_gains(loaded):
    plant, _ = loaded
    assert plant._stiff is not None
    old = plant.controller.gains
    try:
        plant.controller.gains = ForceGains(damping=0.5)
        plant._stiff._follow_gains()
        finger = plant.controller.finger_joints[0]
        assert np.allclose(np.diag(plant._stiff._finger_damping)[finger], 0.5)
    finally:
        plant.controller.gains = old


def test_one_step_per_tick_is_stable_only_implicit(scenario, robot, one_finger):
    """The pads and finger damping are too stiff for one explicit 2 ms step."""
    q_start, q_ref = one_finger
    command = Refs(q_ref, np.zeros(q_ref.size), np.array([F_D, 0.0, 0.0, 0.0]))
    with BulletPlant(scenario, robot=robot, fixed_object=True, substeps=1) as plant:
        plant.reset(q_start)
        for _ in range(100):
            plant.apply(command)
        assert abs(plant.measure().forces[0] - F_D) < 0.05 * F_D
    with BulletPlant(
        scenario, robot=robot, fixed_object=True, substeps=1, integration="explicit"
    ) as plant:
        plant.reset(q_start)
        with pytest.raises(SimulationDiverged):
            for _ in range(100):
                plant.apply(command)


def test_implicit_converges_to_explicit_as_the_step_shrinks(scenario, robot, one_finger):
    """At 8 steps per tick the implicit and explicit plants agree (both near the limit)."""
    q_start, q_ref = one_finger
    command = Refs(q_ref, np.zeros(q_ref.size), np.array([F_D, 0.0, 0.0, 0.0]))
    traces = []
    for integration in ("implicit", "explicit"):
        with BulletPlant(
            scenario, robot=robot, fixed_object=True, substeps=8, integration=integration
        ) as plant:
            plant.reset(q_start)
            trace = []
            for _ in range(50):
                plant.apply(command)
                trace.append(plant.measure().forces[0])
            traces.append(np.array(trace))
    # the impact (first 10 ms) is sensitive to the step; after it they agree to 2 %
    assert np.abs(traces[0][5:] - traces[1][5:]).max() < 0.02 * F_D
    assert np.abs(traces[0][-10:] - F_D).max() < 0.01 * F_D


def test_pybullet_object_is_the_models_surface(loaded, scenario):
    """Distances to PyBullet's object are the surface's (exact cylinders at the corners:
    PyBullet's default convex hulls bulge by up to 1 mm, and once let a finger link push
    the object)."""
    plant, _ = loaded
    p, cid = plant._p, plant._cid
    plant.reset(plant.measure().q)  # the object back at its start pose
    origin, yaw = plant.object_pose()
    assert yaw == 0.0  # the surface's frame is the world's, shifted to the origin
    probe = p.createCollisionShape(p.GEOM_SPHERE, radius=4e-3, physicsClientId=cid)
    body = p.createMultiBody(0, probe, basePosition=[9.0, 9.0, 9.0], physicsClientId=cid)
    try:
        for angle in np.linspace(0.0, 2 * np.pi, 24, endpoint=False):
            direction = np.array([np.cos(angle), np.sin(angle)])
            # the point 7 mm outside the surface along this ray (a 4 mm probe, 3 mm away)
            r = 0.0
            for _ in range(60):  # bisection on the surface's signed distance
                r_next = r + 0.01
                if plant.surface.signed_distance_2d([*(r_next * direction), 0.0]) > 7e-3:
                    break
                r = r_next
            lo, hi = r, r + 0.01
            for _ in range(60):
                mid = (lo + hi) / 2
                inside = plant.surface.signed_distance_2d([*(mid * direction), 0.0]) < 7e-3
                lo, hi = (mid, hi) if inside else (lo, mid)
            point = origin + np.array([*(lo * direction), 0.0])
            p.resetBasePositionAndOrientation(body, point.tolist(), [0, 0, 0, 1],
                                              physicsClientId=cid)  # fmt: skip
            found = p.getClosestPoints(body, plant._object_id, 0.05, physicsClientId=cid)
            assert abs(min(c[8] for c in found) + 4e-3 - 7e-3) < 5e-5, angle
    finally:
        p.removeBody(body, physicsClientId=cid)


def test_pybullet_never_sees_a_finger_link_closer_than_the_model(loaded):
    """PyBullet's finger-link distances to the object are coal's, or larger (Bullet rounds
    a cylinder's rim by its margin: up to 0.4 mm here), so a link the model keeps clear
    does not touch in PyBullet."""
    plant, _ = loaded
    p, cid = plant._p, plant._cid
    controller = Controller.from_scenario(plant.scenario)
    clearance = next(c for c in controller.stack.constraints if isinstance(c, ObjectClearance))
    state = controller.state
    links = {
        p.getJointInfo(plant._robot_id, j, physicsClientId=cid)[12].decode(): j
        for j in range(p.getNumJoints(plant._robot_id, physicsClientId=cid))
    }
    plant.reset(state.q)  # the object at its start pose, the robot at the controller's start
    found = clearance.clearances(controller.grasp, state)
    assert len(found) == 8
    for item in found:
        link = links[item.link.rsplit("_", 1)[0]]  # geometry "<link>_<k>"
        points = p.getClosestPoints(
            plant._robot_id, plant._object_id, 0.1, linkIndexA=link, physicsClientId=cid
        )
        excess = min(c[8] for c in points) - item.distance
        assert -5e-5 < excess < 5e-4, item.link
