"""What the PyBullet acceptance tests keep per tick (test helpers)."""

from __future__ import annotations

import numpy as np


class DesiredPoseError:
    """The object feedback (``on_measurement``), keeping its pose error at every tick."""

    def __init__(self, feedback):
        self.feedback = feedback
        self.errors: list[tuple[float, float]] = []

    def before_tick(self, t, controller):
        self.feedback.before_tick(t, controller)

    def __call__(self, measurement, controller):
        self.feedback(measurement, controller)
        error = self.feedback.error  # desired minus measured: (position, rotation vector)
        self.errors.append((np.linalg.norm(error[:3]), np.linalg.norm(error[3:])))
