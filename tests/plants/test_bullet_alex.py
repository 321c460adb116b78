"""The PyBullet plant in 3-D on Alex (issue 15): loading, couplings, a free object, stage 2."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from wbqp.cli import main
from wbqp.control import Controller
from wbqp.model.robot import Robot
from wbqp.model.rotations import exp3
from wbqp.model.surfaces import Cylinder, RoundedBox, Sphere, Spheroid
from wbqp.plants.bullet import BulletPlant, bullet_options, make_plant
from wbqp.plants.bullet_object import GRAVITY, nearest_points, solid_inertia
from wbqp.plants.bullet_robot import NEGLIGIBLE_MASS
from wbqp.record import Record
from wbqp.scenario import Scenario, load_scenario

from .observers import DesiredPoseError

pytest.importorskip("pybullet")

ANCHORS = {f"{side}_{finger}_anchor" for side in ("Left", "Right")
           for finger in ("thumb", "index", "middle", "ring", "pinky")}  # fmt: skip


def _variant(**changes: dict) -> Scenario:
    """alex_bimanual_hold on PyBullet with some sections changed."""
    scenario = load_scenario("alex_bimanual_hold")
    data = scenario.copied_data()
    for section, values in changes.items():
        data[section].update(values)
    return Scenario(scenario.name, scenario.path, data).for_plant("bullet")


@pytest.fixture(scope="module")
def alex() -> Robot:
    return Robot.load("alex_psyonic_hands", load_collision=False)


@pytest.fixture(scope="module")
def apart(alex):
    """Alex at its default posture, the sphere 1 m in front of it (no pad touches)."""
    scenario = _variant(object={"position": [1.5, 0.0, 0.3]})
    with BulletPlant(scenario, robot=alex, **bullet_options(scenario)) as plant:
        yield plant


def _gravity_torques(robot: Robot, q: np.ndarray) -> np.ndarray:
    """``S^T g`` of the controller's model: what holds the robot still in its coordinates."""
    q_model = robot.model_configuration(q)
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q_model)
    return robot.actuation.selection.T @ g


def test_alex_loads_offline_with_negligible_anchor_masses(apart, alex):
    plant, p = apart, apart._p
    body, cid = plant._body, plant._cid
    assert set(body.massless_links) == ANCHORS  # no <inertial>: PyBullet would give 1 kg
    for name in ANCHORS:
        assert p.getDynamicsInfo(body.body, body.links[name], physicsClientId=cid)[0] == (
            NEGLIGIBLE_MASS
        )
    # PyBullet zeroes the palms' non-physical inertias; the plant's model does too
    assert {"LeftPsyonicAbilityBaseLink", "Left_thumb_base"} <= set(body.zeroed_inertias)
    links = range(p.getNumJoints(body.body, physicsClientId=cid))
    mass = sum(p.getDynamicsInfo(body.body, j, physicsClientId=cid)[0] for j in links)
    assert mass == pytest.approx(sum(i.mass for i in body.model.inertias[1:]), abs=1e-9)
    assert mass == pytest.approx(43.64, abs=0.01)  # not 53.6: ten 1 kg anchors
    # every moving joint is simulated (the locked neck too), and the plant's model is
    # PyBullet's: mass matrix and gravity at a random configuration
    assert body.coordinates.nv == 39 and alex.nv == 29
    rng = np.random.default_rng(5)
    q = body.configuration(alex.default_posture() + rng.normal(scale=0.05, size=alex.nq))
    moving = [j for j in links if p.getJointInfo(body.body, j, physicsClientId=cid)[2] != 4]
    q_bullet = np.zeros(len(moving))
    q_bullet[[moving.index(j) for j in body.joints]] = q
    order = [moving.index(j) for j in body.joints]
    M_bullet = np.array(p.calculateMassMatrix(body.body, q_bullet.tolist(), physicsClientId=cid))
    M = pin.crba(body.model, body.model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    assert np.abs(M - M_bullet[np.ix_(order, order)]).max() < 1e-6 * np.abs(M).max()
    zeros = [0.0] * len(moving)
    g_bullet = p.calculateInverseDynamics(body.body, q_bullet.tolist(), zeros, zeros,
                                          physicsClientId=cid)  # fmt: skip
    g = pin.computeGeneralizedGravity(body.model, body.model.createData(), q)
    assert np.abs(g - np.array(g_bullet)[order]).max() < 1e-6


def test_the_coupling_holds_under_a_torque_as_the_controllers_model_says(apart, alex):
    """A torque on Left_index_q1: the linkage carries q2 along its curve, and q1 moves as
    the coupled model ``S^T M S qdd = tau - S^T (c + g + d qdot)`` predicts (integrated as
    the plant does: the joint damping implicit)."""
    plant = apart
    q0 = alex.default_posture()
    plant.reset(q0)
    k = alex.joint_index("Left_index_q1")
    push = np.zeros(alex.nv)
    push[k] = 0.01  # N m
    h, steps = plant.time_step, 15
    S = alex.actuation.selection
    data = alex.model.createData()
    damping = plant._body.joint_damping[plant._body.coordinates.actuated]
    damping_model = np.zeros(alex.model.nv)  # the URDF damping of the model's coordinates
    names = [str(n) for n in list(alex.model.names)[1:]]
    for j, name in enumerate(names):
        damping_model[j] = plant._body.joint_damping[plant.plant_joint_names.index(name)]
    q, v = q0.copy(), np.zeros(alex.nv)  # the rigidly coupled model
    worst = 0.0
    for _ in range(steps):
        tau = _gravity_torques(alex, plant.measure().q) + push
        plant.step(tau)
        worst = max(worst, max(abs(e) for e in plant.coupling_errors.values()))
        q_model, v_model = alex.model_configuration(q), S @ v
        M = pin.crba(alex.model, data, q_model)
        M = S.T @ (np.triu(M) + np.triu(M, 1).T) @ S
        bias = S.T @ pin.nonLinearEffects(alex.model, data, q_model, v_model)
        D = S.T @ (damping_model[:, None] * S)
        v = np.linalg.solve(M + h * D, M @ v + h * (_gravity_torques(alex, q) + push - bias))
        q = q + h * v
    assert damping.min() > 0.0
    moved = plant.measure().q[k] - q0[k]
    assert moved > 0.02  # rad in 30 ms
    assert abs(moved - (q[k] - q0[k])) < 0.03 * moved
    assert worst < 2e-3  # rad: the linkage's deflection (0.01 N m through its 100 N m/rad)
    errors = plant.coupling_errors
    assert abs(errors["Left_index_q2"]) < 2e-4 and abs(errors["NeckPitch"]) < 1e-3
    others = np.delete(np.arange(alex.nv), k)
    assert np.abs(plant.measure().q[others] - q0[others]).max() < 0.01


def test_a_free_object_falls_under_gravity(apart, alex):
    plant = apart
    q0 = alex.default_posture()
    plant.reset(q0)
    start = plant.measure()
    h, steps = plant.time_step, 50
    for _ in range(steps):
        plant.step(_gravity_torques(alex, plant.measure().q))
    m = plant.measure()
    drop = -GRAVITY[2] * h * h * steps * (steps + 1) / 2  # semi-implicit Euler
    assert np.allclose(
        m.object_position, start.object_position + np.array([0.0, 0.0, -drop]), atol=1e-9
    )
    assert np.allclose(m.object_quaternion, start.object_quaternion, atol=1e-12)
    assert np.allclose(plant._free.velocity, [0.0, 0.0, GRAVITY[2] * h * steps], atol=1e-9)
    assert np.all(m.forces == 0.0) and not any(c.in_contact for c in plant.contacts)
    assert drop > 0.04  # it fell 5 cm in 0.1 s


def test_solid_inertias_and_nearest_surface_points():
    assert np.allclose(solid_inertia(Sphere(0.1), 0.2), 0.0008)
    assert np.allclose(solid_inertia(Spheroid(0.035, 0.06), 1.0), [0.000965, 0.000965, 0.00049])
    rng = np.random.default_rng(2)
    for surface in (Sphere(0.1), Spheroid(0.035, 0.06), Cylinder(0.06, 0.25),
                    RoundedBox(0.02, 0.03, 0.04, 0.01)):  # fmt: skip
        directions = rng.normal(size=(20, 3))
        directions /= np.linalg.norm(directions, axis=1)[:, None]
        if isinstance(surface, Cylinder):
            directions[:, 2] *= 0.2  # the lateral surface
        _, _, on = nearest_points(surface, 10.0 * directions)
        points = on + rng.uniform(-0.004, 0.006, size=(20, 1)) * directions
        if isinstance(surface, Cylinder):
            points[:, 2] = np.clip(points[:, 2], -0.1, 0.1)  # beside its lateral surface
        gap, normal, nearest = nearest_points(surface, points)
        assert np.allclose(np.linalg.norm(normal, axis=1), 1.0)
        # the point is at its gap along the normal from its nearest surface point, which
        # is on the surface (the gap of a surface point is 0)
        assert np.allclose(nearest + gap[:, None] * normal, points, atol=1e-12)
        assert np.abs(nearest_points(surface, nearest)[0]).max() < 1e-12
        # the nearest point: no surface point nearby is closer (a dense sample around it)
        for p, c, g in zip(points[:5], nearest[:5], gap[:5]):
            jitter = c + rng.normal(scale=0.003, size=(400, 3))
            _, _, around = nearest_points(surface, jitter)
            assert np.linalg.norm(around - p, axis=1).min() >= abs(g) - 1e-9


@pytest.fixture(scope="module")
def holding():
    """The hold at its start, 50 ms of stage 2 on the first command, every pad gripping."""
    scenario = _variant()
    controller = Controller.from_scenario(scenario)
    with make_plant("bullet", scenario) as plant:
        plant.reset(controller.state.q)
        plant.set_friction(0.5)
        command = controller.step()
        for _ in range(5):
            plant.apply(command)
        yield plant, command


def _snapshot(plant: BulletPlant):
    free = plant._free
    return (plant._q.copy(), plant._qdot.copy(), free.position.copy(), free.rotation.copy(),
            free.velocity.copy(), free.angular_velocity.copy(), plant._anchors.copy())  # fmt: skip


def _restore(plant: BulletPlant, saved, dx=None, dv=None) -> None:
    q, qdot, p, R, v, w, anchors = saved
    nv = q.size
    dx = np.zeros(nv + 6) if dx is None else dx
    dv = np.zeros(nv + 6) if dv is None else dv
    free = plant._free
    plant._q, plant._qdot = q + dx[:nv], qdot + dv[:nv]
    free.position, free.rotation = p + dx[nv : nv + 3], exp3(dx[nv + 3 :]) @ R
    free.velocity, free.angular_velocity = v + dv[nv : nv + 3], w + dv[nv + 3 :]
    plant._anchors[:] = anchors
    plant._evaluation = None


def _forces(plant: BulletPlant, command, saved, dx=None, dv=None):
    """The step's generalized forces but PyBullet's own (plant coordinates, then the
    object's wrench) at a perturbed state: stage 2, pads, friction, springs, damping."""
    _restore(plant, saved, dx, dv)
    evaluation = plant._evaluate()
    stage2 = plant.stage2
    stage2.command(command)
    kept = list(stage2.force._integral)
    r = plant.sense()
    tau = stage2.torques(r.time, r.q, r.qdot, r.forces, r.normals)
    stage2.force._integral = kept
    robot, wrench = plant._pad_generalized_forces(evaluation.pad, evaluation.jacobians)
    body = plant._body
    robot = robot + body.coordinates.expand(tau) - plant._joint_damping * plant._qdot
    robot += body.springs.torques(plant._q, plant._qdot)
    return np.concatenate([robot, wrench]), evaluation


def _jacobians(plant: BulletPlant, command):
    saved = _snapshot(plant)
    try:
        _, evaluation = _forces(plant, command, saved)  # stage 2's last step: here
        coordinates = plant._body.coordinates
        dq, dv, df = plant.stage2.derivatives()
        K, D = plant._stiff_jacobians(evaluation, coordinates.expand_square(dq),
                                      coordinates.expand_square(dv),
                                      coordinates.expand_rows(df))  # fmt: skip
        # small steps: a slipping pad sits at its cone (its anchor follows), 1e-7 m of
        # stretch would already make it stick
        n, eps = K.shape[0], 1e-9
        K_fd, D_fd = np.zeros((n, n)), np.zeros((n, n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = eps
            K_fd[:, j] = (_forces(plant, command, saved, dx=e)[0]
                          - _forces(plant, command, saved, dx=-e)[0]) / (2 * eps)  # fmt: skip
            D_fd[:, j] = (_forces(plant, command, saved, dv=e)[0]
                          - _forces(plant, command, saved, dv=-e)[0]) / (2 * eps)  # fmt: skip
        return evaluation.pad, K, D, K_fd, D_fd
    finally:
        _restore(plant, saved)


@pytest.mark.parametrize("friction", ["stick", "slip"])
def test_stiff_force_jacobians_in_3d_match_finite_differences(holding, friction):
    """Six pads on the free sphere, coupled fingers, locked neck: every block of ``K``,
    ``D`` against central differences, the pads sticking or slipping."""
    plant, command = holding
    kept = plant.pads
    try:
        if friction == "slip":
            plant.set_friction(0.05)  # the stretch of 50 ms of holding exceeds its cone
        pad, K, D, K_fd, D_fd = _jacobians(plant, command)
    finally:
        plant.pads = kept
        plant._friction = np.array(kept.friction)
    elastic = pad.elastic
    assert all(pad.touching) and min(pad.normal_force) > 0.5
    assert (elastic.stick if friction == "stick" else elastic.slip).sum() >= 4
    nv = plant._body.coordinates.nv
    # left out: the normals turning (f_n dn/dq), stage 2's force integral step and the
    # turning of the friction's plane with the normal; all of the order of the forces
    blocks = {"robot": np.s_[:nv, :nv], "robot-object": np.s_[:nv, nv:],
              "object-robot": np.s_[nv:, :nv], "object": np.s_[nv:, nv:]}  # fmt: skip
    for name, block in blocks.items():
        for ours, reference, what in ((K, K_fd, "K"), (D, D_fd, "D")):
            scale = np.abs(reference[block]).max()
            error = np.abs(ours[block] - reference[block]).max()
            assert error < 5e-3 * scale, (name, what, error / scale)  # measured: 0.12 %
    assert np.abs(K_fd).max() > 1e4 and np.abs(D_fd).max() > 5  # stiff pads and friction


@pytest.mark.parametrize("solver", ["hqp", "projection"])
def test_cli_runs_the_hold_on_bullet(solver, tmp_path, capsys):
    out = tmp_path / "hold.npz"
    code = main(["run", "alex_bimanual_hold", "--plant", "bullet", "--solver", solver,
                 "--duration", "0.03", "--quiet", "--out", str(out)])  # fmt: skip
    text = capsys.readouterr().out
    record = Record.load(out)
    assert "on bullet" in text and len(record) == 3 and record.meta["plant"] == "bullet"
    # the sensed forces (not the references) and the simulated object (it sags: the fixed
    # pads' elastic friction takes the sphere's weight by stretching)
    assert not np.allclose(record["force"], record["force_ref"])
    assert record["force"][0].min() > 0.5
    pose = record["object_pose"]
    assert pose[-1, 2] < load_scenario("alex_bimanual_hold")["object"]["position"][2] - 1e-5
    assert code in (0, 2)  # 2: ObjectLost; 0: the 30 ms run ended first
    assert math.isclose(np.linalg.norm(pose[-1, 3:]), 1.0)


def test_stage_2_works_on_the_pad_frames_in_actuated_coordinates():
    """Stage 2's tip points are the profile's pad frames (here given an offset), and its
    Jacobians are theirs in the controller's coordinates (``J S``): finite differences."""
    from dataclasses import replace

    from wbqp.control.force import ParallelForceController
    from wbqp.model.profile import PadFrame

    robot = Robot.load("alex_psyonic_hands", load_collision=False)
    tips = ("Left_index_anchor", "Right_thumb_anchor")
    offset = np.array([0.002, -0.001, 0.003])
    pads = dict(robot.profile.pads)
    pads[tips[0]] = PadFrame(pads[tips[0]].rotation, offset)
    robot.profile = replace(robot.profile, pads=pads)
    controller = ParallelForceController(robot, fingertips=tips)
    q = robot.default_posture()
    kinematics = controller.kinematics(q, np.zeros(robot.nv))
    R, p = robot.frame_pose(tips[0], q)
    assert np.allclose(kinematics.positions[0], p + R @ offset, atol=1e-15)
    assert np.allclose(kinematics.positions[1], robot.frame_position(tips[1], q), atol=1e-15)
    assert np.allclose(controller.reference_positions(q), kinematics.positions, atol=1e-15)
    h = 1e-6
    for j in range(robot.nv):
        e = np.zeros(robot.nv)
        e[j] = h
        moved = (controller.reference_positions(q + e).copy()
                 - controller.reference_positions(q - e)) / (2 * h)  # fmt: skip
        assert np.allclose(kinematics.jacobians[:, :3, j], moved, atol=1e-8), j
    k = robot.joint_index("Left_index_q1")  # a coupled finger: one column, q1 and q2 moving
    assert np.linalg.norm(kinematics.jacobians[0, :3, k]) > 0.05


def test_the_hold_carries_the_sphere_on_bullet_with_hqp():
    """Issue 15's acceptance over the whole 3 s carry and one second more of hold (as
    ``wbqp run alex_bimanual_hold --plant bullet --duration 4``): the fixed tips' friction
    carries the sphere, stage 1 keeps ``joint_margin`` from PyBullet's joint stops (so no
    tip is pressed into one), the normal forces track 1 N."""
    from wbqp.constraints import JointLimits
    from wbqp.simulation import prepare_run, simulate

    scenario = load_scenario("alex_bimanual_hold").for_plant("bullet")
    controller, plant, feedback = prepare_run(scenario, "hqp", "proxqp", "bullet")
    robot = controller.grasp.robot
    (limits,) = [c for c in controller.stack.constraints if isinstance(c, JointLimits)]
    lower, upper, _ = limits.limits(robot)
    q0 = controller.state.q[robot.scalar_joints[0]]
    # the start-up contact solve ends inside the shrunk band: 15 mrad from every URDF limit
    # (Left_index_q1 sat on its lower limit without the margin)
    assert (q0 >= lower - 1e-9).all() and (q0 <= upper + 1e-9).all()
    compression = []
    measured = DesiredPoseError(feedback)
    with plant:
        record = simulate(
            scenario,
            controller,
            plant,
            duration=scenario.duration + 1.0,
            progress=False,
            on_measurement=measured,
            on_tick=lambda t, c: compression.append(max(p.compression for p in plant.contacts)),
        )
    assert "error" not in record.meta  # no ObjectLost: the run reached its end
    assert record["t"][-1] >= scenario.duration + 1.0 - 1.5 * scenario.dt
    assert record["contact_active"].all()
    error = record["force"] - record["force_ref"]
    rms = np.sqrt(np.mean(error**2, axis=0))
    assert rms.max() <= 0.1  # issue 15; measured 0.0159 N
    distance, angle = np.array(measured.errors).max(axis=0)
    assert distance <= 3e-3 and angle <= 0.03  # measured 0.70 mm, 0.0022 rad
    assert 0.0 < max(compression) < scenario["pads"]["rest_length"]  # measured 0.034 mm


def test_the_projection_law_presses_the_left_thumb_into_its_stop_and_the_record_shows_it():
    """Issue 15: the projection law's hold on PyBullet fails (``ObjectLost`` at 1.72 s of the
    3 s carry, 20 mm from the desired pose); its first 0.55 s show why. Its joint limits are
    a cost, not the hierarchy's hard band ``joint_margin`` inside PyBullet's stops: the left
    thumb's reference drifts to 0.010 rad above ``Left_thumb_q2``'s lower limit (0 rad),
    inside the margin (0.015 rad), while the joint runs 0.011 rad below it. At 0.47 s the
    joint reaches its stop; from that tick the thumb's normal force leaves its 1 N reference
    (3.8 N, then 9 N at 0.50 s; 17 N at 1.0 s in the whole run) and the reference runs on past
    the limit (-0.2 rad at 1.5 s), until the right tips let go (1.5 s) and the sphere falls."""
    from wbqp.simulation import prepare_run, simulate

    scenario = load_scenario("alex_bimanual_hold").for_plant("bullet")
    controller, plant, feedback = prepare_run(scenario, "projection", "proxqp", "bullet")
    with plant:
        record = simulate(scenario, controller, plant, duration=0.55, progress=False,
                          on_measurement=feedback)  # fmt: skip
    assert "error" not in record.meta  # not lost yet
    robot = controller.grasp.robot
    model = pin.buildModelFromUrdf(str(robot.urdf_path))
    joint = model.joints[model.getJointId("Left_thumb_q2")]
    lower = model.lowerPositionLimit[joint.idx_q]
    column = record.meta["joint_names"].index("Left_thumb_q2")
    q, q_ref, t = record["q"][:, column], record["q_ref"][:, column], record["t"]
    assert record.meta["contacts"][0] == "Left_thumb_anchor"
    thumb_error = np.abs(record["force"][:, 0] - record["force_ref"][:, 0])
    others_error = np.abs(record["force"][:, 1:] - record["force_ref"][:, 1:])
    at_stop = q <= lower + 1e-6
    stop = int(at_stop.argmax())
    assert at_stop.any() and 0.4 <= t[stop] <= 0.5  # measured 0.47 s
    assert at_stop[stop:].all()  # and it stays there
    margin = scenario["limits"]["joint_margin"]
    assert q_ref[stop] < lower + margin  # the reference inside the margin: no hard band
    assert thumb_error[: stop - 1].max() <= 0.2  # it tracked 1 N until the joint stopped
    assert thumb_error[stop] > 2.0 and thumb_error[-1] > 5.0  # measured 2.8 N, 9.9 N
    assert others_error.max() <= 0.3  # only the thumb: the other tips still track
    assert q_ref[-1] < lower  # the reference goes on past the stop
