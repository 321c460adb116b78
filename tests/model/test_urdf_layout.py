"""Every URDF joint in URDF order: Alex's 29 coordinates to its URDF's 39 joints, and back."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbqp.errors import InvalidInput
from wbqp.model import erd
from wbqp.model.robot import Robot

RATIO, OFFSET = 1.05851325, 0.72349796  # the profile's finger coupling


@pytest.fixture(scope="module")
def alex() -> Robot:
    if not erd.is_installed():
        pytest.skip("needs example-robot-data")
    return Robot.load("alex_psyonic_hands", load_collision=False)


def test_alex_urdf_configuration_fills_in_the_coupled_and_locked_joints(alex):
    full = pin.buildModelFromUrdf(str(alex.urdf_path))
    names = tuple(str(full.names[j]) for j in range(1, full.njoints))
    assert alex.urdf_joint_names == names and len(names) == 39
    rng = np.random.default_rng(3)
    q = alex.default_posture() + rng.uniform(-0.05, 0.05, alex.nq)
    q_urdf = alex.urdf_configuration(q)
    assert q_urdf.shape == (39,) and alex.nq == 29
    at = {name: float(q_urdf[full.joints[j + 1].idx_q]) for j, name in enumerate(names)}
    assert at["NeckYaw"] == 0.0 and at["NeckPitch"] == 0.0  # the profile's locks
    for side in ("Left", "Right"):
        for finger in ("index", "middle", "ring", "pinky"):
            driver = at[f"{side}_{finger}_q1"]
            assert at[f"{side}_{finger}_q2"] == pytest.approx(RATIO * driver + OFFSET, abs=1e-15)
    for name, value in zip(alex.joint_names, q):  # the drivers keep their values
        assert at[name] == value
    # the URDF's own model at the full configuration puts every frame where the robot does
    data = full.createData()
    pin.framesForwardKinematics(full, data, q_urdf)
    alex.update(q)
    for tip in (*alex.fingertips, *alex.palms):
        np.testing.assert_allclose(
            data.oMf[full.getFrameId(tip)].translation, alex.frame_position(tip), atol=1e-12
        )


def test_configuration_from_urdf_inverts_it(alex):
    q = alex.default_posture()
    np.testing.assert_array_equal(alex.configuration_from_urdf(alex.urdf_configuration(q)), q)
    with pytest.raises(InvalidInput, match="length 39"):
        alex.configuration_from_urdf(q)
    with pytest.raises(InvalidInput, match="length 29"):
        alex.urdf_configuration(np.zeros(39))


def test_a_robot_without_locks_or_couplings_keeps_its_configuration(planar_robot):
    assert planar_robot.urdf_layout.is_identity
    q = np.linspace(-1.0, 1.0, planar_robot.nq)
    np.testing.assert_array_equal(planar_robot.urdf_configuration(q), q)
    assert planar_robot.urdf_joint_names == tuple(planar_robot.joint_names)


def test_the_layout_names_each_locked_joint_and_its_value(alex, planar_robot):
    assert alex.urdf_layout.locked_joints == {"NeckYaw": (0.0,), "NeckPitch": (0.0,)}
    full = alex.urdf_configuration(alex.default_posture())
    names = list(alex.urdf_joint_names)
    for name, value in alex.urdf_layout.locked_joints.items():
        assert full[names.index(name)] == value[0]
    assert planar_robot.urdf_layout.locked_joints == {}
