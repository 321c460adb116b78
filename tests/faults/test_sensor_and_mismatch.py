"""Sensor faults (noise, bias, dropout, lost contact) and the plant's mismatched world."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from wbqp.faults import FaultPlan, perturbed_urdf, plant_scenario
from wbqp.faults.sensor import SensorFaults
from wbqp.model.robot import Robot


def sensor(plan, lost=None, seed=0):
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
    return SensorFaults(plan, lost, rngs)


def test_readings_are_true_outside_the_window_and_faulty_inside():
    s = sensor(FaultPlan(start=1.0, duration=1.0, sensor_bias=0.5))
    forces = [1.0, 2.0]
    assert s.sense(0.5, forces).tolist() == forces
    assert s.sense(1.5, forces).tolist() == [1.5, 2.5]
    assert s.sense(2.0, forces).tolist() == forces


def test_noise_has_the_declared_deviation_and_repeats_with_the_seed():
    plan = FaultPlan(sensor_noise=0.2)
    a = np.array([sensor(plan).sense(0.0, np.zeros(4000))])
    b = np.array([sensor(plan).sense(0.0, np.zeros(4000))])
    assert np.array_equal(a, b)
    assert abs(a.std() - 0.2) < 0.01 and abs(a.mean()) < 0.01


def test_dropout_reports_missing_readings_as_nan_at_its_rate():
    s = sensor(FaultPlan(sensor_dropout=0.3))
    readings = s.sense(0.0, np.ones(5000))
    missing = np.isnan(readings)
    assert abs(missing.mean() - 0.3) < 0.02 and s.dropouts == missing.sum()
    assert (readings[~missing] == 1.0).all()


def test_a_lost_contact_reads_zero_and_is_reported_in_the_window_only():
    s = sensor(FaultPlan(start=1.0, duration=1.0, contact_loss="tip_2"), lost=1)
    assert s.sense(1.5, [1.0, 2.0, 3.0]).tolist() == [1.0, 0.0, 3.0]
    assert s.lost(1.5) == (1,) and s.lost(0.5) == () and s.lost(2.5) == ()


def test_the_plant_scenario_moves_the_object_and_scales_the_pads(exchange):
    plan = FaultPlan(object_pose_error=(1e-3, -2e-3, 0.01), pad_stiffness_error=0.3)
    world = plant_scenario(exchange, plan)
    assert np.allclose(
        np.subtract(world["object"]["position"], exchange["object"]["position"]),
        [1e-3, -2e-3, 0.0],
        atol=1e-15,
    )
    roll, pitch, yaw = exchange["object"]["orientation"]
    assert world["object"]["orientation"] == pytest.approx([roll, pitch, yaw + 0.01])
    assert exchange["object"]["orientation"] == [0.0, 0.0, 0.0]  # the model's is untouched
    assert world["pads"]["stiffness"] == pytest.approx(1.3 * exchange["pads"]["stiffness"])
    assert plant_scenario(exchange, FaultPlan()) is exchange


def _moving_origins(path):
    """``{joint: |origin xyz|}`` of the moving joints of a URDF."""
    root = ET.parse(path).getroot()
    return {
        j.get("name"): float(
            np.linalg.norm([float(v) for v in j.find("origin").get("xyz").split()])
        )
        for j in root.iter("joint")
        if j.get("type") in ("revolute", "continuous", "prismatic") and j.find("origin") is not None
    }


def test_perturbed_links_are_longer_or_shorter_by_the_error(tmp_path):
    nominal = Robot.load("planar_bimanual", load_collision=False)
    path = perturbed_urdf(nominal.urdf_path, 2e-3, seed=3, folder=tmp_path)
    before, after = _moving_origins(nominal.urdf_path), _moving_origins(path)
    changes = np.array([after[name] - length for name, length in before.items() if length > 0])
    assert changes.size >= 8
    assert np.allclose(np.abs(changes), 2e-3, atol=1e-12)
    assert set(np.sign(changes)) == {-1.0, 1.0}  # a sign per joint
    assert all(after[name] == 0.0 for name, length in before.items() if length == 0)
    # the copy loads, with the fingertips where the longer links put them
    other = Robot.from_urdf(path, nominal.fingertips, load_collision=False)
    nominal.update(np.zeros(nominal.nq))
    other.update(np.zeros(other.nq))
    gaps = [
        np.linalg.norm(other.frame_position(t) - nominal.frame_position(t))
        for t in nominal.fingertips
    ]
    assert 0.0 < max(gaps) <= 4 * 2e-3
    (tmp_path / "again").mkdir()
    again = perturbed_urdf(nominal.urdf_path, 2e-3, seed=3, folder=tmp_path / "again")
    assert again.read_bytes() == path.read_bytes()


def test_the_ideal_plant_reports_its_objects_orientation(exchange):
    from wbqp.plants import KinematicPlant

    world = plant_scenario(exchange, FaultPlan(object_pose_error=(0.0, 0.0, 0.2)))
    quaternion = KinematicPlant(world).measure().object_quaternion
    assert np.allclose(quaternion, [0.0, 0.0, np.sin(0.1), np.cos(0.1)], atol=1e-15)


def test_a_perturbed_copy_of_alex_finds_its_package_meshes_from_anywhere(tmp_path):
    """ALEX.md section 3: a copied URDF with ``package://`` meshes fails in PyBullet."""
    from wbqp.plants.bullet import import_pybullet

    nominal = Robot.load("alex_psyonic_hands", load_collision=False)
    path = perturbed_urdf(nominal.urdf_path, 1e-3, seed=1, folder=tmp_path)
    names = [m.get("filename") for m in ET.parse(path).getroot().iter("mesh")]
    assert len(names) == 88  # 44 visual and 44 collision meshes
    assert all(name.startswith("/") and Path(name).is_file() for name in names)
    p = import_pybullet()
    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
        assert p.getNumJoints(body, physicsClientId=client) == 62
    finally:
        p.disconnect(client)
