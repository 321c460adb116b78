"""Linearly implicit physics steps of the PyBullet plant (wbqp.plants.implicit)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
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


def _exchange_start(scenario):
    """The exchange's bullet scenario, its controller, and a plant at the controller's start."""
    scenario = scenario.for_plant("bullet")
    controller = Controller.from_scenario(scenario)
    plant = make_plant("bullet", scenario)
    assert isinstance(plant, BulletPlant)
    plant.reset(controller.state.q)
    return scenario, controller, plant


@pytest.fixture(scope="module")
def loaded(scenario):
    """A plant 0.4 s into the exchange: four contacts, tips 1, 2 holding with friction."""
    scenario, controller, plant = _exchange_start(scenario)
    simulate(scenario, controller, plant, 0.4, progress=False)
    command = controller.step()
    yield plant, command
    plant.close()


def _forces(plant: BulletPlant, command, x: np.ndarray, v: np.ndarray):
    """All the step's generalized forces but PyBullet's own: stage 2's torques, the pads'
    generalized forces and the URDF's joint damping, at a robot-and-object state."""
    nv = plant.robot.nv
    plant._q, plant._qdot = x[:nv].copy(), v[:nv].copy()
    if x.size > nv:  # the object chain's coordinates (a fixed object has none)
        plant._object_state, plant._object_rate = x[nv:].tolist(), v[nv:].tolist()
    evaluation = plant._evaluate()
    stage2 = plant.stage2
    stage2.command(command)  # one step: q_d is the command's
    kept = list(stage2.force._integral)
    reading = plant.sense()
    tau = stage2.torques(reading.time, reading.q, reading.qdot, reading.forces, reading.normals)
    stage2.force._integral = kept
    robot, obj = plant._pad_generalized_forces(evaluation.pad, evaluation.jacobians)
    robot -= plant._joint_damping * plant._qdot
    return np.concatenate([tau + robot, obj[: x.size - nv]]), evaluation


def _jacobians(plant: BulletPlant, command):
    """``(K, D)`` of the plant and by central differences, at the plant's state (kept)."""
    saved = (plant._q, plant._qdot, plant._object_state, plant._object_rate)
    n_chain = len(plant._object_joints)
    x0 = np.concatenate([plant._q, plant._object_state[:n_chain]])
    v0 = np.concatenate([plant._qdot, plant._object_rate[:n_chain]])
    try:
        _, evaluation = _forces(plant, command, x0, v0)  # stage 2's last step: at x0, v0
        pad = evaluation.pad
        assert plant._stiff is not None
        K, D = plant._stiff(
            evaluation.jacobians,
            plant.pads,
            pad.normal,
            pad.normal_force,
            pad.relative_velocity,
            pad.offset,
            pad.gap,
            *plant.stage2.derivatives(),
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
    return pad, K, D, K_fd, D_fd


def test_stiff_force_jacobians_match_finite_differences_in_contact(loaded):
    """Four contacts, tips 1, 2 holding with friction: each block against its own scale."""
    plant, command = loaded
    pad, K, D, K_fd, D_fd = _jacobians(plant, command)
    assert all(pad.touching) and min(pad.normal_force) > 0.01
    nv = plant.robot.nv
    blocks = {"robot": np.s_[:nv, :nv], "robot-object": np.s_[:nv, nv:],
              "object-robot": np.s_[nv:, :nv], "object": np.s_[nv:, nv:]}  # fmt: skip
    # left out: the normals turning (f_n dn/dq), the friction moment about the pad centre
    # (both of the order of the forces, not of the stiffnesses) and the force integral's
    # step (k_I h = 0.08 against k_F = 0.5, between the touching tips of one finger pair)
    tolerance = {"robot": 0.03, "robot-object": 2e-3, "object-robot": 2e-3, "object": 2e-3}
    for name, block in blocks.items():
        for ours, reference in ((K, K_fd), (D, D_fd)):
            scale = np.abs(reference[block]).max()
            assert np.abs(ours[block] - reference[block]).max() < tolerance[name] * scale, name
    assert np.abs(K_fd).max() > 1e4 and np.abs(D_fd).max() > 100  # stiff pads and friction


def test_gain_jacobians_are_exact_without_contact(scenario, robot, one_finger):
    """No pad touches, stage 2 on its references: K and D are stage 2's gains (k_P, finger
    damping, the arm's computed torque) and the joint damping, to round-off."""
    q_start, _ = one_finger
    with BulletPlant(scenario, robot=robot, fixed_object=True) as plant:
        qdot = np.linspace(-0.2, 0.2, robot.nv)
        plant.reset(q_start, qdot)
        command = Refs(q_start, qdot, np.zeros(4))  # no force demand: nothing pushes
        pad, K, D, K_fd, D_fd = _jacobians(plant, command)
        assert not any(pad.touching)
        assert np.abs(K - K_fd).max() < 1e-6 * np.abs(K_fd).max()
        assert np.abs(D - D_fd).max() < 1e-6 * np.abs(D_fd).max()
        finger = plant.controller.finger_joints[0]
        expected = plant.controller.gains.damping + plant._joint_damping[finger]
        assert np.allclose(-np.diag(D)[finger], expected, rtol=1e-9)
        assert np.abs(K[np.ix_(finger, finger)]).min() > 1.0  # k_P J^T J on the finger


def test_the_jacobians_follow_new_gains(scenario, robot, one_finger, loaded):
    q_start, _ = one_finger
    with BulletPlant(scenario, robot=robot, fixed_object=True) as plant:
        plant.reset(q_start)
        command = Refs(q_start, np.zeros(robot.nv), np.zeros(4))
        finger = plant.controller.finger_joints[0]
        before = _jacobians(plant, command)[2]
        plant.controller.gains = ForceGains(damping=0.5)
        after = _jacobians(plant, command)[2]
        change = np.diag(after - before)[finger]
        assert np.allclose(change, -(0.5 - ForceGains().damping), rtol=1e-12)
    plant, command = loaded  # in contact: the arm feedforward of the pads' force feedback
    arm = plant.controller.arm_joints
    old = plant.controller.gains
    try:
        with_feedforward = _jacobians(plant, command)[1]
        plant.controller.gains = replace(old, arm_force_feedforward=False)
        without = _jacobians(plant, command)
    finally:
        plant.controller.gains = old
    assert np.abs(with_feedforward[arm] - without[1][arm]).max() > 10.0
    assert np.abs(without[1] - without[3]).max() < 0.03 * np.abs(without[3]).max()


def test_one_step_per_tick_is_stable_only_implicit(scenario, robot, one_finger):
    """The pads and finger damping are too stiff for one explicit 2 ms step."""
    q_start, q_ref = one_finger
    command = Refs(q_ref, np.zeros(q_ref.size), np.array([F_D, 0.0, 0.0, 0.0]))
    with BulletPlant(scenario, robot=robot, fixed_object=True, substeps=1) as plant:
        plant.reset(q_start)
        for _ in range(100):
            plant.apply(command)
        assert abs(plant.measure().forces[0] - F_D) < 0.05 * F_D
    with pytest.warns(UserWarning, match=r"explicit physics steps of 2 ms.*substeps to 8"):
        plant = BulletPlant(
            scenario, robot=robot, fixed_object=True, substeps=1, integration="explicit"
        )
    with plant:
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


@pytest.fixture(scope="module")
def at_start(scenario):
    """A plant at the controller's start, and the controller."""
    _, controller, plant = _exchange_start(scenario)
    yield plant, controller
    plant.close()


def test_pybullet_object_is_the_models_surface(at_start):
    """Distances to PyBullet's object are the surface's (exact cylinders at the corners:
    PyBullet's default convex hulls bulge by up to 1 mm, and once let a finger link push
    the object)."""
    plant, _ = at_start
    p, cid = plant._p, plant._cid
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


def test_pybullet_never_sees_a_finger_link_closer_than_the_model(at_start):
    """PyBullet's finger-link distances to the object are coal's, or larger (Bullet rounds
    a cylinder's rim by its margin: up to 0.4 mm here), so a link the model keeps clear
    does not touch in PyBullet."""
    plant, controller = at_start
    p, cid = plant._p, plant._cid
    clearance = next(c for c in controller.stack.constraints if isinstance(c, ObjectClearance))
    state = controller.state
    links = {
        p.getJointInfo(plant._robot_id, j, physicsClientId=cid)[12].decode(): j
        for j in range(p.getNumJoints(plant._robot_id, physicsClientId=cid))
    }
    found = clearance.clearances(controller.grasp, state)
    assert len(found) == 8
    for item in found:
        link = links[item.link.rsplit("_", 1)[0]]  # geometry "<link>_<k>"
        points = p.getClosestPoints(
            plant._robot_id, plant._object_id, 0.1, linkIndexA=link, physicsClientId=cid
        )
        excess = min(c[8] for c in points) - item.distance
        assert -5e-5 < excess < 5e-4, item.link
