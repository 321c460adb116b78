"""The outer loop of stage 1 on the measured object pose (wbqp.control.object_feedback)."""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.control.object_feedback import ObjectPoseFeedback, object_feedback_from_scenario
from wbqp.errors import InvalidInput, ObjectLost
from wbqp.model.rotations import exp3, log3, quaternion_from_matrix, rot_z


def test_exp3_inverts_log3():
    rng = np.random.default_rng(0)
    for _ in range(20):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, 3.0) / np.linalg.norm(w)
        R = exp3(w)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.allclose(log3(R), w, atol=1e-12)
    assert np.allclose(exp3(np.zeros(3)), np.eye(3))


def test_update_integrates_the_error_and_sets_the_reference():
    fb = ObjectPoseFeedback(5.0, np.eye(3), [0.1, 0.0, 0.0], dt=0.01)
    fb.update([0.1 - 0.002, 0.001, 0.0], quaternion_from_matrix(rot_z(0.01)))
    assert np.allclose(fb.error, [0.002, -0.001, 0.0, 0.0, 0.0, -0.01], atol=1e-15)
    assert np.allclose(fb.correction, 5.0 * 0.01 * fb.error)
    R, p, xdot = fb.reference()
    assert np.allclose(p, [0.1 + 5e-2 * 0.002, -5e-2 * 0.001, 0.0])
    assert np.allclose(R, rot_z(-5e-2 * 0.01), atol=1e-15)
    assert np.allclose(xdot, 5.0 * fb.error)


def test_closes_the_loop_on_a_constant_offset():
    # a plant that puts the object at stage 1's reference plus an unknown offset
    offset_p, offset_yaw = np.array([0.003, -0.002, 0.0]), 0.02
    R_d, p_d = rot_z(0.3), np.array([0.0, 0.1, 0.0])
    fb = ObjectPoseFeedback(10.0, R_d, p_d, dt=0.002)
    R, p = R_d, p_d
    for _ in range(1500):  # 3 s, 30 time constants
        R_m, p_m = rot_z(offset_yaw) @ R, p + offset_p
        fb.update(p_m, quaternion_from_matrix(R_m))
        R, p, _ = fb.reference()
    assert np.allclose(p + offset_p, p_d, atol=1e-9)
    assert np.allclose(rot_z(offset_yaw) @ R, R_d, atol=1e-9)


def test_bad_arguments():
    with pytest.raises(InvalidInput, match="gain"):
        ObjectPoseFeedback(-1.0, np.eye(3), np.zeros(3), 0.002)
    with pytest.raises(InvalidInput, match="desired_rotation"):
        ObjectPoseFeedback(1.0, np.eye(2), np.zeros(3), 0.002)
    with pytest.raises(InvalidInput, match="dt"):
        ObjectPoseFeedback(1.0, np.eye(3), np.zeros(3), 0.0)


class _Controller:
    dt = 0.002

    class state:  # noqa: N801 - a stand-in for SystemState
        object_rotation = np.eye(3)
        object_position = np.zeros(3)


def test_from_scenario_gain_and_off():
    fb = object_feedback_from_scenario({"bullet": {"object_feedback": 3.0}}, _Controller())
    assert fb is not None and fb.gain == 3.0 and fb.dt == 0.002
    off = {"bullet": {"object_feedback": 0.0}}
    assert object_feedback_from_scenario(off, _Controller()) is None
    assert object_feedback_from_scenario({}, _Controller()) is not None  # the default is on


def test_a_lost_object_raises_and_leaves_the_correction():
    fb = ObjectPoseFeedback(5.0, np.eye(3), np.zeros(3), 0.002, lost_distance=0.01)
    fb.update([0.001, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    before = fb.correction.copy()
    with pytest.raises(ObjectLost, match=r"object lost: 12\.0 mm .*bounds 10\.0 mm"):
        fb.update([0.012, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    assert np.array_equal(fb.correction, before)
    with pytest.raises(ObjectLost, match=r"0\.400 rad"):
        fb.update(np.zeros(3), quaternion_from_matrix(rot_z(0.4)))
