"""The faults a run injects, as declared by a scenario's ``[faults]`` section.

Two families. *Transient* faults act inside the window ``[start, start + duration)``
(``duration = 0``: to the end of the run): force-sensor noise, bias and dropout, a lost
contact, forced backend failures, a NaN in one Jacobian row, infeasible hard constraints.
*Static* faults hold for the whole run, since they are a property of the plant: model
mismatch between the controller and the plant (link lengths, pad stiffness, object pose)
and torque saturation. Each fault is off at its default value; any number may be on.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from .._validate import Field

SCHEMA: dict[str, Field] = {
    "start": Field("number", minimum=0.0, unit="s", default=0.0),
    "duration": Field("number", minimum=0.0, unit="s", default=0.0),  # 0: to the end
    "seed": Field("integer", minimum=0, default=0),
    "sensor_noise": Field("number", minimum=0.0, unit="N", default=0.0),
    "sensor_bias": Field("number", unit="N", default=0.0),
    "sensor_dropout": Field("number", minimum=0.0, maximum=1.0, default=0.0),
    "contact_loss": Field("string", default=""),
    "backend_failure": Field("number", minimum=0.0, maximum=1.0, default=0.0),
    "jacobian_nan": Field("string", default=""),
    "infeasible_constraints": Field("boolean", default=False),
    "torque_limit": Field("number", minimum=0.0, unit="N m", default=0.0),
    "link_length_error": Field("number", minimum=0.0, maximum=0.01, unit="m", default=0.0),
    "pad_stiffness_error": Field("number", minimum=-0.9, maximum=10.0, default=0.0),
    "object_pose_error": Field("vector", size=3, default=[0.0, 0.0, 0.0]),
}
"""The keys of ``[faults]`` (the scenario schema's optional section), with their defaults.

* ``start``, ``duration`` (s): the window of the transient faults (``duration = 0``: to
  the end of the run).
* ``seed``: of every random draw of the faults (noise, dropouts, failing ticks, link signs).
* ``sensor_noise`` (N): standard deviation of Gaussian noise on every force reading.
* ``sensor_bias`` (N): added to every force reading.
* ``sensor_dropout``: probability that a tip's reading is missing at a tick (NaN).
* ``contact_loss``: a fingertip whose contact is lost (the tip slips off: no force).
* ``backend_failure``: probability that a tick's primary QP backend fails on every call.
* ``jacobian_nan``: a task whose first Jacobian row is NaN.
* ``infeasible_constraints``: two contradictory hard rows join the constraints.
* ``torque_limit`` (N m): stage-2 motor torques saturate at this magnitude (0: none;
  PyBullet plant only).
* ``link_length_error`` (m): the plant's link lengths differ from the controller's model by
  this much, with a random sign per joint (PyBullet plant only).
* ``pad_stiffness_error``: the plant's pads are ``1 + e`` times as stiff as the model's
  (PyBullet plant only).
* ``object_pose_error``: ``(dx, dy, dyaw)`` (m, m, rad) of the plant's object from the
  controller's estimate.
"""

TRANSIENT = (
    "sensor_noise",
    "sensor_bias",
    "sensor_dropout",
    "contact_loss",
    "backend_failure",
    "jacobian_nan",
    "infeasible_constraints",
)
"""Faults that act inside the window."""

STATIC = ("torque_limit", "link_length_error", "pad_stiffness_error", "object_pose_error")
"""Faults that hold for the whole run."""

KINDS = TRANSIENT + STATIC
"""Every fault a run can inject (the keys of :data:`SCHEMA` that switch one on)."""

PLANT_ONLY = ("torque_limit", "link_length_error", "pad_stiffness_error")
"""Faults of the physics: no effect on the ideal (kinematic) plant."""


@dataclass(frozen=True)
class FaultPlan:
    """The faults of one run (every field at its default: no fault).

    Attributes: the keys of :data:`SCHEMA`.
    """

    start: float = 0.0
    duration: float = 0.0
    seed: int = 0
    sensor_noise: float = 0.0
    sensor_bias: float = 0.0
    sensor_dropout: float = 0.0
    contact_loss: str = ""
    backend_failure: float = 0.0
    jacobian_nan: str = ""
    infeasible_constraints: bool = False
    torque_limit: float = 0.0
    link_length_error: float = 0.0
    pad_stiffness_error: float = 0.0
    object_pose_error: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None) -> FaultPlan:
        """The plan of a (validated) ``[faults]`` section; None or missing keys: defaults."""
        given = dict(values or {})
        for key, spec in SCHEMA.items():
            if key in given:
                spec.check(f"faults.{key}", given[key])
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(given) - known)
        if unknown:
            from ..errors import InvalidInput

            raise InvalidInput(f"unknown fault key(s) {unknown} (known: {', '.join(SCHEMA)})")
        if "object_pose_error" in given:
            given["object_pose_error"] = tuple(float(x) for x in given["object_pose_error"])
        return cls(**given)

    @property
    def enabled(self) -> tuple[str, ...]:
        """The faults switched on, in :data:`KINDS` order."""
        return tuple(k for k in KINDS if _is_on(getattr(self, k)))

    def active(self, t: float) -> bool:
        """Whether the transient faults act at time ``t`` (s)."""
        end = math.inf if self.duration == 0.0 else self.start + self.duration
        return self.start <= t < end

    def as_dict(self) -> dict[str, Any]:
        """The plan as JSON-friendly values (the record's ``meta["faults"]``)."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self)}
        out["object_pose_error"] = list(self.object_pose_error)
        out["enabled"] = list(self.enabled)
        return out


def _is_on(value: Any) -> bool:
    if isinstance(value, (tuple, list)):
        return any(float(v) != 0.0 for v in value)
    return bool(value)
