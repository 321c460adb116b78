"""The ideal plant: the joints follow the references exactly and the forces are the desired ones."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import FloatArray, as_vector
from ..control.clik import Command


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
    """

    time: float
    q: FloatArray
    qdot: FloatArray
    forces: FloatArray
    object_position: FloatArray
    object_quaternion: FloatArray


class KinematicPlant:
    """Joints at the commanded positions, forces equal to the desired ones, object still.

    Args:
        q0: Initial joint positions (nq,).
        n_contacts: Number of fingertip contacts (size of the force vector).
        object_position: Object position (3,), held still.
    """

    name = "kinematic"

    def __init__(self, q0: FloatArray, n_contacts: int, object_position: FloatArray | None = None):
        self._q = as_vector("q0", q0).copy()
        self._qdot = np.zeros_like(self._q)
        self._forces = np.zeros(int(n_contacts))
        self._time = 0.0
        self._object_position = (
            np.zeros(3) if object_position is None else np.array(object_position, dtype=float)
        )

    def apply(self, command: Command) -> None:
        """Take the references of a command as the new joint state."""
        self._q = command.q.copy()
        self._qdot = command.qdot.copy()
        self._forces = command.forces.copy()
        self._time = command.time

    def measure(self) -> Measurement:
        """The current (ideal) measurement."""
        return Measurement(
            self._time,
            self._q.copy(),
            self._qdot.copy(),
            self._forces.copy(),
            self._object_position.copy(),
            np.array([0.0, 0.0, 0.0, 1.0]),
        )
