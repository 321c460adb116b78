"""Scenario files (``scenarios/*.toml``): load, validate, and build a controller from them.

A scenario names the robot and its start, the object, the pads, the task gains, the
constraint thresholds, the parameters of the paper's projection law and the phase times.
Files are parsed with :mod:`tomllib` (no code is evaluated) and validated against a schema:
an unknown key, a wrong type or a missing field raises :class:`~wbqp.errors.ScenarioError`
naming the file and the key. The sections of :data:`SCHEMA` are required, key by key; those
of :data:`OPTIONAL_SCHEMA` (stage-2 gains, PyBullet plant) may be left out, in whole or in
part: the keys present are validated the same way, the missing ones take the defaults listed
there, and unknown keys are still rejected.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import load_named_toml
from .errors import ScenarioError, UnknownScenario

Number = (int, float)

SCHEMA: dict[str, dict[str, Any]] = {
    "scenario": {
        "name": str,
        "description": str,
        "duration": Number,
        "dt": Number,
        "integrator": ("euler", "rk4"),
    },
    "robot": {"name": str, "start_q": list},
    "object": {
        "shape": ("rounded_rectangle",),
        "flat_half_x": Number,
        "flat_half_y": Number,
        "radius": Number,
        "height": Number,
        "mass": Number,
        "position": list,
        "yaw": Number,
    },
    "pads": {"rest_length": Number, "stiffness": Number, "damping": Number},
    "gains": {
        "object_pose": Number,
        "fingertip": Number,
        "force_residual": Number,
        "moment_residual": Number,
        "residual_form": ("vector", "scalar"),
        "moment_scale": Number,
        "manipulability": Number,
        "palm": Number,
        "posture": Number,
    },
    "limits": {
        "joint_band_deg": Number,
        "joint_cost_k": Number,
        "joint_cost_delta": Number,
        "finger_safety_distance": Number,
        "finger_cost_k": Number,
        "manipulability_threshold_m2": Number,
        "manipulability_margin": Number,
        "palm_semi_axes": list,
        "link_clearance": Number,
        "link_influence": Number,
        "contact_speed": Number,
        "contact_turn_rate": Number,
    },
    "projection": {
        "C_bar": Number,
        "C_low": Number,
        "mu": Number,
        "k_grad": Number,
        "variant": ("successive", "paper"),
        "weight_joint_limits": Number,
        "weight_finger_distance": Number,
        "weight_object_clearance": Number,
    },
    "phases": {
        "approach_end": Number,
        "approach_depth": Number,
        "reconfigure_end": Number,
        "ramp_duration": Number,
        "retreat_offset": list,
        "holding_force": Number,
        "sliding_force": Number,
        "release_force": Number,
    },
}
"""Every section and key a scenario file must have, with its type (or allowed values)."""

OPTIONAL_SCHEMA: dict[str, dict[str, tuple[Any, Any]]] = {
    # stage 2 (wbqp.control.force.ForceGains, eq. 13): used by the PyBullet plant
    "force_control": {
        "position": (Number, 200.0),  # k_P, fingertip position stiffness, N/m
        "force": (Number, 0.5),  # k_F, proportional normal-force gain
        "integral": (Number, 40.0),  # k_I, integral normal-force gain, 1/s
        "damping": (Number, 0.06),  # k_d, finger joint damping, N m s/rad
        "integral_limit": (Number, 5.0),  # bound on |k_I int df_n|, N
        "arm_stiffness": (Number, 1600.0),  # arm computed torque, 1/s^2
        "arm_damping": (Number, 80.0),  # 1/s
        "arm_force_feedforward": (bool, True),  # J_a^T of the fingers' force terms
        "internal_integral": (bool, True),  # integrate only the internal force errors
    },
    # the PyBullet plant (wbqp.plants.bullet.BulletPlant)
    "bullet": {
        "integration": (("implicit", "explicit"), "implicit"),  # of the stiff forces
        "stage1_period": (Number, 0.01),  # s, stage 1's period on PyBullet (0: the scenario's dt)
        "substeps": (int, 5),  # physics steps per stage-1 tick (explicit: step <= 0.25 ms)
        "friction_holding": (Number, 0.5),  # pad Coulomb coefficient of fixed contacts
        "friction_sliding": (Number, 0.0),  # ... of sliding (and inactive) contacts
        "friction_velocity": (Number, 5e-3),  # m/s, tanh regularisation (1e-3 chatters)
        "force_noise": (Number, 0.0),  # N, standard deviation of the sensors' noise
        "force_bias": (Number, 0.0),  # N, bias of the force sensors
        "seed": (int, 0),  # of the sensor noise
        "grasp_force_planner": (bool, False),  # holding tips' forces from the planner
        "object_feedback": (Number, 5.0),  # 1/s, stage 1 on the measured object pose (0: off)
    },
}
"""Sections a scenario file may have: ``{section: {key: (type, default)}}``."""


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: one dictionary per section of the file.

    Attributes:
        name: The scenario's name.
        path: The file it was read from.
        data: ``{section: {key: value}}`` as in the file (validated), every section of
            :data:`OPTIONAL_SCHEMA` present with its missing keys at their defaults.
    """

    name: str
    path: Path
    data: Mapping[str, Mapping[str, Any]]

    def __getitem__(self, section: str) -> Mapping[str, Any]:
        return self.data[section]

    @property
    def duration(self) -> float:
        """Default run length (s)."""
        return float(self.data["scenario"]["duration"])

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return float(self.data["scenario"]["dt"])

    def for_plant(self, plant: str) -> Scenario:
        """The scenario as a run on ``plant`` uses it.

        On ``"bullet"`` stage 1 runs every ``[bullet] stage1_period`` seconds when that is
        set (> 0): the copy's ``dt`` is that period (the physics and stage 2 step
        ``stage1_period / substeps``). Otherwise, and for other plants, ``self``.
        """
        default = OPTIONAL_SCHEMA["bullet"]["stage1_period"][1]
        bullet = self.data.get("bullet", {})
        period = float(bullet.get("stage1_period", default)) if plant == "bullet" else 0.0
        if period <= 0.0 or period == self.dt:
            return self
        data = {section: dict(values) for section, values in self.data.items()}
        data["scenario"]["dt"] = period
        return replace(self, data=data)

    @property
    def start_q(self) -> np.ndarray:
        """Approximate start configuration (rad); the exact contact one is solved at start-up."""
        return np.array(self.data["robot"]["start_q"], dtype=float)


def bundled_scenarios() -> dict[str, Path]:
    """Names and paths of the scenario files shipped with wbqp."""
    found: dict[str, Path] = {}
    for directory in _scenario_dirs():
        for path in sorted(directory.glob("*.toml")):
            found.setdefault(path.stem, path)
    return found


def _scenario_dirs() -> list[Path]:
    dirs = []
    try:
        dirs.append(Path(str(resources.files("wbqp.scenarios"))))
    except ModuleNotFoundError:  # pragma: no cover - source tree without the mapping
        pass
    dirs.append(Path(__file__).resolve().parent.parent / "scenarios")
    return [d for d in dirs if d.is_dir()]


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a bundled scenario by name, or a scenario file by path.

    Raises:
        UnknownScenario: if it is neither a bundled name nor an existing file.
        ScenarioError: if the file is not valid TOML or does not match :data:`SCHEMA`.
    """
    path, data = load_named_toml(name_or_path, bundled_scenarios(), UnknownScenario, ScenarioError)
    _validate(path, data)
    data = dict(data)
    for section, keys in OPTIONAL_SCHEMA.items():
        given = data.get(section, {})
        data[section] = {key: given.get(key, default) for key, (_, default) in keys.items()}
    return Scenario(str(data["scenario"]["name"]), path, data)


def _validate(path: Path, data: Mapping[str, Any]) -> None:
    known = [*SCHEMA, *OPTIONAL_SCHEMA]
    for section in data:
        if section not in known:
            raise ScenarioError(f"{path}: unknown section [{section}] (known: {', '.join(known)})")
    for section, keys in SCHEMA.items():
        if section not in data:
            raise ScenarioError(f"{path}: missing section [{section}]")
        values = data[section]
        if not isinstance(values, dict):
            raise ScenarioError(f"{path}: [{section}] must be a table")
        for key in values:
            if key not in keys:
                raise ScenarioError(
                    f"{path}: unknown key {section}.{key} (known: {', '.join(keys)})"
                )
        for key, kind in keys.items():
            if key not in values:
                raise ScenarioError(f"{path}: missing key {section}.{key}")
            _check_value(path, f"{section}.{key}", values[key], kind)
    for section, optional in OPTIONAL_SCHEMA.items():
        values = data.get(section, {})
        if not isinstance(values, dict):
            raise ScenarioError(f"{path}: [{section}] must be a table")
        for key in values:
            if key not in optional:
                raise ScenarioError(
                    f"{path}: unknown key {section}.{key} (known: {', '.join(optional)})"
                )
            _check_value(path, f"{section}.{key}", values[key], optional[key][0])
    _check_lengths(path, data)
    _check_optional_ranges(path, data)


def _check_value(path: Path, key: str, value: Any, kind: Any) -> None:
    if isinstance(kind, tuple) and all(isinstance(k, str) for k in kind):
        if value not in kind:
            raise ScenarioError(f"{path}: {key} = {value!r} (allowed: {', '.join(kind)})")
        return
    if kind is Number:
        if isinstance(value, bool) or not isinstance(value, Number) or not math.isfinite(value):
            raise ScenarioError(f"{path}: {key} must be a finite number, got {value!r}")
        return
    if kind is int and isinstance(value, bool):
        raise ScenarioError(f"{path}: {key} must be an int, got {value!r}")
    if not isinstance(value, kind):
        article = "an" if kind.__name__[0] in "aeiou" else "a"
        raise ScenarioError(f"{path}: {key} must be {article} {kind.__name__}, got {value!r}")
    if kind is list and not all(isinstance(v, Number) and not isinstance(v, bool) for v in value):
        raise ScenarioError(f"{path}: {key} must be a list of numbers, got {value!r}")


def _check_lengths(path: Path, data: Mapping[str, Any]) -> None:
    lengths = {"object.position": 3, "limits.palm_semi_axes": 2, "phases.retreat_offset": 2}
    for dotted, size in lengths.items():
        section, key = dotted.split(".")
        if len(data[section][key]) != size:
            raise ScenarioError(
                f"{path}: {dotted} must have {size} numbers, got {len(data[section][key])}"
            )
    positive = [
        "scenario.duration",
        "scenario.dt",
        "object.radius",
        "object.height",
        "pads.rest_length",
        "pads.stiffness",
        "gains.moment_scale",
        "limits.contact_speed",
        "limits.contact_turn_rate",
        "limits.link_influence",
    ]
    for dotted in positive:
        section, key = dotted.split(".")
        if data[section][key] <= 0:
            raise ScenarioError(f"{path}: {dotted} must be > 0, got {data[section][key]!r}")
    phases = data["phases"]
    if not 0 < phases["approach_end"] < phases["reconfigure_end"] < data["scenario"]["duration"]:
        raise ScenarioError(
            f"{path}: phases must satisfy 0 < approach_end < reconfigure_end < duration, got "
            f"{phases['approach_end']}, {phases['reconfigure_end']}, "
            f"{data['scenario']['duration']}"
        )


def _check_optional_ranges(path: Path, data: Mapping[str, Any]) -> None:
    gains = data.get("force_control", {})
    for key, value in gains.items():
        if OPTIONAL_SCHEMA["force_control"][key][0] is Number and value < 0:
            raise ScenarioError(f"{path}: force_control.{key} must be >= 0, got {value!r}")
    bullet = data.get("bullet", {})
    lower = {
        "substeps": (1, ">= 1"),
        "friction_holding": (0, ">= 0"),
        "friction_sliding": (0, ">= 0"),
        "force_noise": (0, ">= 0"),
        "seed": (0, ">= 0"),
        "object_feedback": (0, ">= 0"),
        "stage1_period": (0, ">= 0"),
    }
    for key, (bound, text) in lower.items():
        if key in bullet and bullet[key] < bound:
            raise ScenarioError(f"{path}: bullet.{key} must be {text}, got {bullet[key]!r}")
    if "friction_velocity" in bullet and bullet["friction_velocity"] <= 0:
        raise ScenarioError(
            f"{path}: bullet.friction_velocity must be > 0, got {bullet['friction_velocity']!r}"
        )
