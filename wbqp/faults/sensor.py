"""Force-sensor faults and lost contacts: what a plant's sensors and pads let through."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray
from .plan import FaultPlan


class SensorFaults:
    """Noise, bias and dropout of the force readings; a lost contact, inside the window.

    Each random draw comes from its own generator (seeded from the plan's seed), so that
    switching one fault on does not change the draws of another. Outside the window the
    readings are the true forces.

    Args:
        plan: The run's faults.
        lost_tip: Index of the fingertip of ``plan.contact_loss`` (None: no contact lost).
        generators: Two generators: noise, dropout.
    """

    def __init__(
        self, plan: FaultPlan, lost_tip: int | None, generators: Sequence[np.random.Generator]
    ):
        self.plan = plan
        self.lost_tip = lost_tip
        self._noise, self._dropout = generators
        self.dropouts = 0
        """Readings reported missing so far."""

    @property
    def enabled(self) -> bool:
        """Whether any sensor fault or a lost contact is on."""
        p = self.plan
        faulty = p.sensor_noise or p.sensor_bias or p.sensor_dropout
        return bool(faulty or self.lost_tip is not None)

    def sense(self, t: float, forces: ArrayLike) -> FloatArray:
        """The readings at ``t`` (s) of the true normal ``forces`` (N); NaN: no reading.

        A lost contact reads zero (the tip is off the surface) on a plant that does not
        model the loss itself (the ideal plant): see :meth:`lost`.
        """
        readings = np.array(forces, dtype=float)
        p = self.plan
        if not p.active(t):
            return readings
        if self.lost_tip is not None:
            readings[self.lost_tip] = 0.0
        if p.sensor_bias:
            readings += p.sensor_bias
        if p.sensor_noise:
            readings += self._noise.normal(0.0, p.sensor_noise, readings.size)
        if p.sensor_dropout:
            missing = self._dropout.random(readings.size) < p.sensor_dropout
            self.dropouts += int(missing.sum())
            readings[missing] = np.nan
        return readings

    def lost(self, t: float) -> tuple[int, ...]:
        """The fingertips whose contact is lost at ``t`` (s)."""
        if self.lost_tip is None or not self.plan.active(t):
            return ()
        return (self.lost_tip,)
