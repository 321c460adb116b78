"""The ideal plant: the joints follow the references exactly and the forces are the desired ones."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_vector
from ..control.clik import Command
from ..model.rotations import quaternion_from_matrix


@dataclass(frozen=True)
class Measurement:
    """What a plant reports after a step.

    Attributes:
        time: Plant time (s).
        q: Measured joint positions (nq,) (rad).
        qdot: Measured joint velocities (nv,) (rad/s).
        forces: Measured normal forces (N,) (N).
        object_position: Object position (3,) (m).
        object_quaternion: Object orientation (x, y, z, w).
        desired_forces: The normal forces (N,) (N) the plant's force loop was given for the
            step where they are not the command's: a grasp force planner's; None: the
            command's (stage 1's).
    """

    time: float
    q: FloatArray
    qdot: FloatArray
    forces: FloatArray
    object_position: FloatArray
    object_quaternion: FloatArray
    desired_forces: FloatArray | None = None


class KinematicPlant:
    """Joints at the commanded positions, forces equal to the desired ones, object on its reference.

    The grasp is ideal: the object is where stage 1's reference puts it. It starts at its
    start pose and, after each command, :meth:`measure` reports the command's reference pose
    (``command.state``), so a trajectory phase moves it (a held object reference keeps it
    still).

    Args:
        start: A :class:`~wbqp.scenario.Scenario` (its start, contacts and object pose), or
            the initial joint positions (nq,).
        n_contacts: Number of fingertip contacts (only with joint positions; default 4; a
            scenario has one per ``[[contacts]]`` entry).
        object_position: Object position (3,) (only with joint positions).
        object_quaternion: Object orientation ``(x, y, z, w)`` (only with joint positions).
    """

    name = "kinematic"

    def __init__(
        self,
        start: Any,
        n_contacts: int = 4,
        object_position: ArrayLike | None = None,
        object_quaternion: ArrayLike | None = None,
    ):
        from ..scenario import Scenario

        if isinstance(start, Scenario):
            q0, n_contacts = start.start_q, len(start["contacts"])
            R, object_position = start.object_pose()
            object_quaternion = quaternion_from_matrix(R)
        else:
            q0 = as_vector("q0", start)
        self._q = q0.copy()
        self._qdot = np.zeros_like(self._q)
        self._forces = np.zeros(int(n_contacts))
        self._time = 0.0
        self._object_position = (
            np.zeros(3)
            if object_position is None
            else as_vector("object_position", object_position, 3)
        )
        self._object_quaternion = (
            np.array([0.0, 0.0, 0.0, 1.0])
            if object_quaternion is None
            else as_vector("object_quaternion", object_quaternion, 4)
        )

    def apply(self, command: Command) -> None:
        """Take the references of a command as the new joint state."""
        self._q = command.q.copy()
        self._qdot = command.qdot.copy()
        self._forces = command.forces.copy()
        self._time = command.time
        self._object_position = np.array(command.state.object_position, dtype=float)
        self._object_quaternion = quaternion_from_matrix(command.state.object_rotation)

    def measure(self) -> Measurement:
        """The current (ideal) measurement."""
        return Measurement(
            self._time,
            self._q.copy(),
            self._qdot.copy(),
            self._forces.copy(),
            self._object_position.copy(),
            self._object_quaternion.copy(),
        )
