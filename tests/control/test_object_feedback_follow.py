"""The object-pose feedback follows a reference the phase script moves (issue 15, item 3)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from wbqp.control.object_feedback import ObjectPoseFeedback
from wbqp.errors import ObjectLost
from wbqp.model.rotations import exp3, quaternion_from_matrix


class Reference:
    """The part of a controller the feedback uses: its state's object reference."""

    def __init__(self, rotation: np.ndarray, position: np.ndarray):
        self.dt = 0.01
        self.state = SimpleNamespace(object_rotation=rotation, object_position=position,
                                     object_velocity=np.zeros(6))  # fmt: skip
        self.sets = 0

    def set_object_reference(self, rotation, position, velocity=None):
        velocity = np.zeros(6) if velocity is None else np.asarray(velocity, dtype=float)
        self.state = SimpleNamespace(object_rotation=np.array(rotation, dtype=float),
                                     object_position=np.array(position, dtype=float),
                                     object_velocity=velocity)  # fmt: skip
        self.sets += 1


def measured(position, rotation=None):
    rotation = np.eye(3) if rotation is None else rotation
    return SimpleNamespace(object_position=np.asarray(position, dtype=float),
                           object_quaternion=quaternion_from_matrix(rotation))  # fmt: skip


def test_feedback_corrects_the_moving_reference_of_a_phase():
    start = np.array([0.45, 0.0, 0.30])
    controller = Reference(np.eye(3), start)
    feedback = ObjectPoseFeedback.at_reference(controller, gain=5.0)
    # nothing moved the reference: before the tick the feedback leaves it alone
    feedback.before_tick(0.0, controller)
    assert controller.sets == 0
    # the object sags 1 mm: the reference goes up by k dt e, the twist is k e
    feedback(measured(start - [0.0, 0.0, 1e-3]), controller)
    assert np.allclose(controller.state.object_position, start + np.array([0.0, 0.0, 5e-5]))
    assert np.allclose(controller.state.object_velocity, [0.0, 0.0, 5e-3, 0.0, 0.0, 0.0])
    feedback.before_tick(0.01, controller)  # its own reference: still untouched
    assert controller.sets == 1
    # a trajectory phase moves the reference 30 mm up and turns it, with its twist: the
    # feedback takes it as the desired pose and adds its correction and feedforward
    goal = start + np.array([0.0, 0.0, 0.03])
    turn = exp3(np.array([0.0, 0.2, 0.0]))
    twist = np.array([0.0, 0.0, 0.02, 0.0, 0.1, 0.0])
    controller.set_object_reference(turn, goal, twist)
    feedback.before_tick(0.02, controller)
    assert np.allclose(controller.state.object_position, goal + np.array([0.0, 0.0, 5e-5]))
    assert np.allclose(controller.state.object_rotation, turn)
    assert np.allclose(
        controller.state.object_velocity, twist + np.array([0.0, 0.0, 5e-3, 0.0, 0.0, 0.0])
    )
    # the object followed: 30 mm from the start is no loss, the error is from the goal
    feedback(measured(goal, turn), controller)
    assert np.allclose(feedback.error, 0.0, atol=1e-12)
    assert np.allclose(controller.state.object_velocity, twist)
    with pytest.raises(ObjectLost):  # ... but 30 mm from the goal is
        feedback(measured(start, turn), controller)


def test_a_fixed_reference_gives_the_planar_feedback():
    """Without a phase moving it, the feedback is the integral of the planar plant."""
    start = np.array([0.1, 0.2, 0.0])
    controller = Reference(np.eye(3), start)
    feedback = ObjectPoseFeedback.at_reference(controller, gain=2.0)
    for k in range(3):
        feedback.before_tick(k * 0.01, controller)
        feedback(measured(start + np.array([1e-3, 0.0, 0.0])), controller)
    assert controller.sets == 3  # only the feedback's own calls
    assert np.allclose(feedback.correction[:3], [-3 * 2.0 * 0.01 * 1e-3, 0.0, 0.0])
    assert np.allclose(feedback.desired_position, start)
    assert not feedback.desired_velocity.any()
