"""Scenario files (``scenarios/*.toml``): load, validate, and build a controller from them.

A scenario names the robot and its start, the object, the pads, the task gains, the
constraint thresholds, the parameters of the paper's projection law and the phase times.
Files are parsed with :mod:`tomllib` (no code is evaluated) and validated against a schema
declared once: each key of :data:`SCHEMA` and :data:`OPTIONAL_SCHEMA` is a
:class:`~wbqp._validate.Field` (kind, finite, range and sign, unit, default), and
:data:`RELATIONS` holds the conditions between keys (the phases fit in the run, a pad is not
compressed beyond its length, ...). An unknown key, a wrong type, a value out of range, a
failed relation or a missing field raises :class:`~wbqp.errors.ScenarioError` naming the
file, the key, the value and what is allowed. The sections of :data:`SCHEMA` are required,
key by key (but for keys with a default); those of :data:`OPTIONAL_SCHEMA` (stage-2 gains,
PyBullet plant) may be left out, in whole or in part: the keys present are validated the
same way, the missing ones take their defaults, and unknown keys are still rejected.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import load_named_toml
from ._validate import REQUIRED, Field, Relation
from .errors import ScenarioError, UnknownScenario
from .faults.plan import SCHEMA as FAULTS_SCHEMA

DT_RANGE_S = (1e-5, 0.1)
"""Control periods a scenario may ask for (s): below 10 us a run takes ~10^5 ticks per
simulated second; above 0.1 s the tasks' discrete loops are far from the continuous ones."""


def _positive(unit: str = "", default: Any = REQUIRED) -> Field:
    """A finite number > 0 in ``unit``."""
    return Field("number", exclusive_minimum=0.0, unit=unit, default=default)


def _nonnegative(unit: str = "", default: Any = REQUIRED) -> Field:
    """A finite number >= 0 in ``unit``."""
    return Field("number", minimum=0.0, unit=unit, default=default)


_GAIN = _nonnegative("1/s")

SCHEMA: dict[str, dict[str, Field]] = {
    "scenario": {
        "name": Field("string", nonempty=True),
        "description": Field("string"),
        "duration": _positive("s"),
        "dt": Field("number", minimum=DT_RANGE_S[0], maximum=DT_RANGE_S[1], unit="s"),
        "integrator": Field("choice", choices=("euler", "rk4")),
    },
    "robot": {
        "name": Field("string", nonempty=True),
        "start_q": Field("vector"),  # its length and limits are the robot's: checked at start
        "allow_outside_limits": Field("boolean", default=False),
    },
    "object": {
        "shape": Field("choice", choices=("rounded_rectangle",)),
        "flat_half_x": _nonnegative("m"),
        "flat_half_y": _nonnegative("m"),
        "radius": _positive("m"),
        "height": _positive("m"),
        "mass": _positive("kg"),
        "position": Field("vector", size=3, unit="m"),
        "yaw": Field("number", unit="rad"),
    },
    "pads": {
        "rest_length": _positive("m"),
        "stiffness": _positive("N/m"),
        "damping": _nonnegative("N s/m"),
    },
    "gains": {
        "object_pose": _GAIN,
        "fingertip": _GAIN,
        "force_residual": _GAIN,
        "moment_residual": _GAIN,
        "residual_form": Field("choice", choices=("vector", "scalar")),
        "moment_scale": _positive("m"),
        "manipulability": _GAIN,
        "palm": _GAIN,
        "posture": _GAIN,
    },
    "limits": {
        "joint_band_deg": Field("number", exclusive_minimum=0.0, maximum=180.0, unit="deg"),
        "joint_cost_k": _nonnegative(),
        "joint_cost_delta": _positive(),
        "finger_safety_distance": Field("number", exclusive_minimum=1e-3, unit="m"),
        "finger_cost_k": _nonnegative(),
        "manipulability_threshold_m2": _nonnegative("m^2"),
        "manipulability_margin": _nonnegative(),
        "palm_semi_axes": Field("vector", size=2, exclusive_minimum=0.0, unit="m"),
        "link_clearance": _nonnegative("m"),
        "link_influence": _positive("m"),
        "contact_speed": _positive("m/s"),
        "contact_turn_rate": _positive("rad/s"),
    },
    "projection": {
        "C_bar": _positive(),
        "C_low": _nonnegative(),
        "mu": _positive("1/s"),
        "k_grad": _nonnegative(),
        "variant": Field("choice", choices=("successive", "paper")),
        "weight_joint_limits": _nonnegative(),
        "weight_finger_distance": _nonnegative(),
        "weight_object_clearance": _nonnegative(),
    },
    "phases": {
        "approach_end": _positive("s"),
        "approach_depth": _nonnegative("m"),
        "reconfigure_end": _positive("s"),
        "ramp_duration": _positive("s"),
        "retreat_offset": Field("vector", size=2, unit="m"),
        "holding_force": _nonnegative("N"),
        "sliding_force": _nonnegative("N"),
        "release_force": _nonnegative("N"),
    },
}
"""Every section a scenario file must have: ``{section: {key: Field}}``.

Each :class:`~wbqp._validate.Field` declares the key's kind, range, unit and (for the few
keys that may be left out) default; :data:`RELATIONS` declares the conditions between keys.
"""

OPTIONAL_SCHEMA: dict[str, dict[str, Field]] = {
    # stage 2 (wbqp.control.force.ForceGains, eq. 13): used by the PyBullet plant
    "force_control": {
        "position": _nonnegative("N/m", default=200.0),  # k_P, fingertip position stiffness
        "force": _nonnegative(default=0.5),  # k_F, proportional normal-force gain
        "integral": _nonnegative("1/s", default=40.0),  # k_I, integral normal-force gain
        "damping": _nonnegative("N m s/rad", default=0.06),  # k_d, finger joint damping
        "integral_limit": _nonnegative("N", default=5.0),  # bound on |k_I int df_n|
        "arm_stiffness": _nonnegative("1/s^2", default=1600.0),  # arm computed torque
        "arm_damping": _nonnegative("1/s", default=80.0),
        "arm_force_feedforward": Field("boolean", default=True),  # J_a^T of the fingers' forces
        "internal_integral": Field("boolean", default=True),  # integrate internal errors only
    },
    # the PyBullet plant (wbqp.plants.bullet.BulletPlant)
    "bullet": {
        "integration": Field("choice", choices=("implicit", "explicit"), default="implicit"),
        # s, stage 1's period on PyBullet (0: the scenario's dt); see RELATIONS
        "stage1_period": _nonnegative("s", default=0.01),
        "substeps": Field("integer", minimum=1, default=5),  # physics steps per stage-1 tick
        "friction_holding": _nonnegative(default=0.5),  # pad Coulomb coefficient, fixed
        "friction_sliding": _nonnegative(default=0.0),  # ... sliding (and inactive) contacts
        "friction_velocity": _positive("m/s", default=5e-3),  # tanh regularisation
        "force_noise": _nonnegative("N", default=0.0),  # standard deviation of sensor noise
        "force_bias": Field("number", unit="N", default=0.0),  # bias of the force sensors
        "seed": Field("integer", minimum=0, default=0),  # of the sensor noise
        "grasp_force_planner": Field("boolean", default=False),  # holding tips' forces planned
        "object_feedback": _nonnegative("1/s", default=5.0),  # stage 1 on the measured object
    },
    # stage 1's response to a tick it cannot solve (wbqp.control.clik.Controller)
    "controller": {
        "on_failure": Field("choice", choices=("hold", "raise"), default="hold"),
        "max_hold_time": _positive("s", default=0.1),  # held longer: the run stops cleanly
    },
    # injected faults (wbqp.faults; every fault off by default)
    "faults": FAULTS_SCHEMA,
}
"""Sections a scenario file may leave out (in whole or in part): ``{section: {key: Field}}``,
every field with its default."""

# The discrete loop of an equality task, e+ = (1 - K dt) e, is stable for K dt below 2
# (explicit Euler) or below ~2.78 (classic RK4 on the negative real axis).
_STABLE_GAIN_DT = {"euler": 2.0, "rk4": 2.78}
_TASK_GAINS = tuple(
    f"gains.{k}" for k, f in SCHEMA["gains"].items() if f.kind == "number" and f.unit == "1/s"
)

RELATIONS: tuple[Relation, ...] = (
    Relation(
        "0 < phases.approach_end < phases.reconfigure_end < scenario.duration",
        ("phases.approach_end", "phases.reconfigure_end", "scenario.duration"),
        lambda a, r, d: 0 < a < r < d,
        "the phases follow each other within the run",
    ),
    Relation(
        "phases.reconfigure_end + phases.ramp_duration <= scenario.duration",
        ("phases.reconfigure_end", "phases.ramp_duration", "scenario.duration"),
        lambda r, ramp, d: r + ramp <= d,
        "the force hand-over must finish within the run",
    ),
    Relation(
        "phases.release_force < phases.holding_force",
        ("phases.release_force", "phases.holding_force"),
        lambda release, hold: release < hold,
        "otherwise tips 1, 2 let go the moment the hand-over starts",
    ),
    Relation(
        "max(phases.holding_force, phases.sliding_force) / pads.stiffness < pads.rest_length",
        ("phases.holding_force", "phases.sliding_force", "pads.stiffness", "pads.rest_length"),
        lambda hold, slide, k, rest: max(hold, slide) / k < rest,
        "a pad cannot be compressed by more than its length",
    ),
    Relation(
        "phases.approach_depth < pads.rest_length",
        ("phases.approach_depth", "pads.rest_length"),
        lambda depth, rest: depth < rest,
        "the approach target would lie inside the object",
    ),
    Relation(
        "limits.link_clearance + limits.link_influence > 1e-4",
        ("limits.link_clearance", "limits.link_influence"),
        lambda clearance, influence: clearance + influence > 1e-4,
        "the clearance cost's floor is 0.1 mm",
    ),
    Relation(
        "projection.C_low <= projection.C_bar",
        ("projection.C_low", "projection.C_bar"),
        lambda low, high: low <= high,
        "the supervisor's hysteresis: re-insert below C_low, remove above C_bar",
    ),
    Relation(
        "max(task gains) * scenario.dt < 2 (euler) or 2.78 (rk4)",
        ("scenario.integrator", "scenario.dt", *_TASK_GAINS),
        lambda integrator, dt, *gains: max(gains) * dt < _STABLE_GAIN_DT[integrator],
        "the discrete task loop e+ = (1 - K dt) e diverges beyond",
    ),
    Relation(
        "bullet.stage1_period == 0 or 1e-05 <= bullet.stage1_period <= 0.1",
        ("bullet.stage1_period",),
        lambda period: period == 0 or DT_RANGE_S[0] <= period <= DT_RANGE_S[1],
        "0 runs stage 1 every dt; otherwise the range of scenario.dt, in s",
    ),
)
"""Conditions between the keys of a scenario (checked once every key is valid)."""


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
        default = OPTIONAL_SCHEMA["bullet"]["stage1_period"].default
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
        ScenarioError: if the file is not UTF-8 TOML, or a key is unknown, missing, of the
            wrong type or outside its range (:data:`SCHEMA`), or a :data:`RELATIONS`
            condition fails; the message names the file, the key, the value and what is
            allowed.
    """
    path, data = load_named_toml(name_or_path, bundled_scenarios(), UnknownScenario, ScenarioError)
    _validate(path, data)
    filled: dict[str, dict[str, Any]] = {}
    for section, fields in {**SCHEMA, **OPTIONAL_SCHEMA}.items():
        given = data.get(section, {})
        filled[section] = {
            key: given[key] if key in given else field.default for key, field in fields.items()
        }
    return Scenario(str(filled["scenario"]["name"]), path, filled)


def _validate(path: Path, data: Mapping[str, Any]) -> None:
    """Check ``data`` against :data:`SCHEMA`, :data:`OPTIONAL_SCHEMA` and :data:`RELATIONS`."""
    schema = {**SCHEMA, **OPTIONAL_SCHEMA}
    for section in data:
        if section not in schema:
            raise ScenarioError(f"{path}: unknown section [{section}] (known: {', '.join(schema)})")
    values: dict[str, Any] = {}
    for section, fields in schema.items():
        if section not in data:
            if section in SCHEMA:
                raise ScenarioError(f"{path}: missing section [{section}]")
            given: Mapping[str, Any] = {}
        else:
            given = data[section]
            if not isinstance(given, dict):
                raise ScenarioError(f"{path}: [{section}] must be a table")
        for key in given:
            if key not in fields:
                raise ScenarioError(
                    f"{path}: unknown key {section}.{key} (known: {', '.join(fields)})"
                )
        for key, field in fields.items():
            dotted = f"{section}.{key}"
            if key not in given:
                if field.required:
                    raise ScenarioError(f"{path}: missing key {dotted}")
                values[dotted] = field.default
                continue
            problem = field.problem(dotted, given[key])
            if problem is not None:
                raise ScenarioError(f"{path}: {problem}")
            values[dotted] = given[key]
    for relation in RELATIONS:
        problem = relation.problem(values)
        if problem is not None:
            raise ScenarioError(f"{path}: {problem}")
