"""The PyBullet plant: pads, force sensing, stage 2 on one finger, errors (issue 6)."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pybullet
import pytest

from wbqp.control.force import ForceGains
from wbqp.errors import (
    InvalidInput,
    ModelFileError,
    SimulationDiverged,
    UnknownPlant,
    WbqpError,
)
from wbqp.plants import KinematicPlant
from wbqp.plants.bullet import BulletPlant, PadModel, make_plant

from .conftest import F_D, K, L, Refs, place, tip_gap

TIP_1_FINGER = [3, 4]  # v indices of A_finger1_1, A_finger1_2


def hold(q_ref: np.ndarray, forces: tuple[float, ...] = (F_D, 0.0, 0.0, 0.0)) -> Refs:
    return Refs(q_ref, np.zeros(q_ref.size), np.array(forces))


def bullet_tip_position(plant: BulletPlant, link: int) -> np.ndarray:
    """The tip link's world position as PyBullet has it (not through Pinocchio)."""
    state = pybullet.getLinkState(plant._robot_id, link, physicsClientId=plant._cid)
    return np.array(state[4])


# ----------------------------------------------------------------------- acceptance (a)


@pytest.mark.parametrize(
    ("integration", "substeps", "settled"),
    # one 2 ms implicit step resolves the first impact coarsely (5.4 N for a moment): the
    # force integral it winds up takes longer to unwind than at 0.25 ms (2.25 N)
    [("implicit", 1, 0.2), ("explicit", 8, 0.1)],
)
def test_one_finger_force_converges_and_equals_k_dl(
    scenario, robot, one_finger, integration, substeps, settled
):
    q_start, q_ref = one_finger
    with BulletPlant(
        scenario, robot=robot, fixed_object=True, integration=integration, substeps=substeps
    ) as plant:
        plant.reset(q_start)
        assert plant.measure().forces[0] == 0.0  # starts 1 mm short
        n_ticks = int(0.4 / plant.dt)
        forces = np.empty(n_ticks)
        start = time.perf_counter()
        for i in range(n_ticks):
            plant.apply(hold(q_ref))
            forces[i] = plant.measure().forces[0]
        wall = time.perf_counter() - start
        print(f"one-finger: {wall / (n_ticks * plant.dt):.2f} s wall per simulated s")

        # converges: within 1 % of f_d after `settled` s, and settled
        after = forces[int(settled / plant.dt) :]
        assert np.abs(after - F_D).max() < 0.01 * F_D
        assert abs(forces[-1] - F_D) < 1e-3
        assert np.all(forces[-50:] > 0.0)

        # the sensed force is k dl, dl measured independently (PyBullet's tip link, the
        # surface's signed distance): within 5 %
        tip_link = plant._tip_links[0]
        p_bullet = bullet_tip_position(plant, tip_link)
        assert np.allclose(p_bullet, robot.frame_position("tip_1", plant.measure().q), atol=1e-9)
        gap, normal = tip_gap(robot, scenario, plant.measure().q, "tip_1")
        k_dl = K * (L - gap)
        assert abs(plant.measure().forces[0] - k_dl) < 0.05 * k_dl
        assert abs(plant.measure().forces[0] - k_dl) < 1e-6  # in fact exactly, at rest
        assert np.allclose(plant.contacts[0].normal, normal, atol=1e-6)

        # the force reached the dynamics: the finger's motor torques balance J^T (f n)
        J = robot.frame_jacobian("tip_1", plant.measure().q)[:3, TIP_1_FINGER]
        tau = plant.torques[TIP_1_FINGER]
        a = J.T @ normal
        f_balance = -(a @ tau) / (a @ a)
        assert abs(f_balance - F_D) < 0.05 * F_D
        # the other pads do not touch
        assert [c.in_contact for c in plant.contacts] == [True, False, False, False]


def test_one_finger_with_coarser_substeps(scenario, robot, one_finger):
    q_start, q_ref = one_finger
    with BulletPlant(scenario, robot=robot, fixed_object=True, substeps=4) as plant:
        plant.reset(q_start)
        for _ in range(int(0.25 / plant.dt)):
            plant.apply(hold(q_ref))
        assert abs(plant.measure().forces[0] - F_D) < 0.01 * F_D


def test_one_finger_pushes_a_free_object_along_the_normal(scenario, robot, one_finger):
    _, q_ref = one_finger
    with BulletPlant(scenario, robot=robot) as plant:
        plant.reset(q_ref)
        n = plant.contacts[0].normal.copy()  # tip 1 on the upper flat: n = +y
        assert np.allclose(n, [0.0, 1.0, 0.0], atol=1e-9)
        for _ in range(10):
            plant.apply(hold(q_ref))
        m = plant.measure()
        # pushed away from the finger (-n), like a 0.2 kg mass under ~2 N: ~0.2 mm in 20 ms
        displacement = m.object_position - np.asarray(scenario["object"]["position"])
        assert displacement @ n < -5e-5
        assert abs(displacement[0]) < 1e-5 and abs(displacement[2]) < 1e-12


# ------------------------------------------------------------------------- pad and sensor


def test_pad_force_is_k_dl_plus_d_dl_dot_and_sensor_bias(scenario, robot, one_finger):
    _, q_ref = one_finger
    qdot = np.zeros(14)
    qdot[TIP_1_FINGER] = [0.0, 0.2]  # distal joint turning
    with BulletPlant(scenario, robot=robot, fixed_object=True, force_bias=0.1) as plant:
        m = plant.reset(q_ref, qdot)
        c = plant.contacts[0]
        J = robot.frame_jacobian("tip_1", q_ref)[:3]
        dl_dot = -(c.normal @ (J @ qdot))
        assert abs(c.compression - F_D / K) < 1e-9
        assert abs(c.compression_rate - dl_dot) < 1e-12
        assert abs(c.normal_force - (K * c.compression + 5.0 * dl_dot)) < 1e-9
        assert np.allclose(m.forces, [c.normal_force + 0.1, 0.1, 0.1, 0.1])


def test_sensor_bias_can_change_between_ticks(scenario, robot, one_finger):
    _, q_ref = one_finger
    with BulletPlant(scenario, robot=robot, fixed_object=True) as plant:
        plant.reset(q_ref)
        refs = Refs(q_ref, np.zeros(14), np.array([F_D, 0.0, 0.0, 0.0]))
        plant.force_bias = 0.05  # one value for every tip: sensed from the next substep on
        plant.apply(refs)
        pads = [c.normal_force for c in plant.contacts]
        np.testing.assert_allclose(plant.measure().forces, np.add(pads, 0.05), atol=1e-15)
        plant.force_bias = [0.1, 0.0, 0.0, -0.1]  # one per tip
        plant.apply(refs)
        m = plant.measure()
        pads = [c.normal_force for c in plant.contacts]
        np.testing.assert_allclose(m.forces, np.add(pads, [0.1, 0.0, 0.0, -0.1]), atol=1e-15)
        np.testing.assert_array_equal(plant.force_bias, [0.1, 0.0, 0.0, -0.1])
        with pytest.raises(InvalidInput, match="force_bias"):
            plant.force_bias = [0.1, 0.2]


def test_pad_model_keeps_any_friction_sequence_as_floats(scenario, robot, one_finger):
    _, q_ref = one_finger
    pads = PadModel(0.005, 5e4, 5.0, np.array([0.5, 0.5, 0.0, 0.0]))
    assert pads.friction == (0.5, 0.5, 0.0, 0.0) and pads == replace(
        pads, friction=[0.5] * 2 + [0.0] * 2
    )
    with BulletPlant(scenario, robot=robot, fixed_object=True) as plant:
        plant.reset(q_ref)
        plant.pads = replace(plant.pads, friction=np.array(plant.pads.friction))
        plant.apply(Refs(q_ref, np.zeros(14), np.array([F_D, 0.0, 0.0, 0.0])))  # no error


def test_sensor_noise_is_seeded(scenario, robot, one_finger):
    _, q_ref = one_finger
    readings = []
    for _ in range(2):
        with BulletPlant(
            scenario, robot=robot, fixed_object=True, force_noise=0.05, seed=3
        ) as plant:
            plant.reset(q_ref)
            readings.append(plant.measure().forces)
    assert np.array_equal(readings[0], readings[1])
    assert 0.0 < np.abs(readings[0][1:]).max() < 0.5


# -------------------------------------------------------------------- acceptance (b): errors


def test_unknown_plant_name(scenario):
    with pytest.raises(UnknownPlant, match="bullet, kinematic") as info:
        make_plant("mujoco", scenario)
    assert isinstance(info.value, WbqpError)
    assert isinstance(make_plant("kinematic", scenario), KinematicPlant)


def test_urdf_pybullet_cannot_load(scenario, robot, tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'><joint></robot")
    with pytest.raises(ModelFileError, match=r"bad\.urdf"):
        BulletPlant(scenario, robot=robot, urdf_path=bad)
    with pytest.raises(ModelFileError, match="not found"):
        BulletPlant(scenario, robot=robot, urdf_path=tmp_path / "missing.urdf")


def test_penetration_beyond_the_pad_diverges(scenario, robot, one_finger):
    q_start, q_ref = one_finger
    inside = place(robot, scenario, q_start, "tip_1", -0.001, TIP_1_FINGER)
    with BulletPlant(scenario, robot=robot, fixed_object=True) as plant:
        with pytest.raises(SimulationDiverged, match="tip_1"):
            plant.reset(inside)
        # a force demand the pad cannot carry (k l = 250 N) drives the tip through it
        plant.reset(q_start)
        ticks = 0
        with pytest.raises(SimulationDiverged, match="rest length"):
            for ticks in range(1, 500):  # noqa: B007
                plant.apply(hold(q_ref, (300.0, 0.0, 0.0, 0.0)))
        assert 1 <= ticks < 499
        # stopped cleanly: the last state is readable, the plant can be reset and closed
        assert np.isfinite(plant.measure().q).all()
        plant.reset(q_start)
    with pytest.raises(InvalidInput, match="closed"):
        plant.apply(hold(q_ref))


def test_non_finite_state_diverges(scenario, robot, one_finger):
    q_start, q_ref = one_finger
    with BulletPlant(
        scenario, robot=robot, fixed_object=True, integration="explicit", substeps=8
    ) as plant:
        plant.reset(q_start)
        # far too stiff for the time step: explicit integration blows up on purpose
        plant.controller.gains = ForceGains(arm_stiffness=1e12, arm_damping=0.0)
        with pytest.raises(SimulationDiverged, match=r"non-finite|rest length"):
            for _ in range(500):
                plant.apply(hold(q_ref, (0.0, 0.0, 0.0, 0.0)))


def test_references_are_validated(scenario, robot, one_finger):
    _, q_ref = one_finger
    with BulletPlant(scenario, robot=robot, fixed_object=True) as plant:
        bad = q_ref.copy()
        bad[0] = np.nan
        with pytest.raises(InvalidInput):
            plant.apply(hold(bad))
        with pytest.raises(InvalidInput):
            plant.apply(Refs(q_ref, np.zeros(14), np.zeros(3)))
