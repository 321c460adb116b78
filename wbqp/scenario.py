"""Scenario files (``scenarios/*.toml``): load and validate them.

A scenario is data: the robot (a bundled profile, an example-robot-data robot or a URDF
file, with its profile) and its start, the object (its surface, size, mass and pose), the
pads, one ``[[contacts]]`` table per fingertip that may touch the object, the task gains,
the constraint thresholds, the parameters of the paper's projection law, and the phase
script, an ordered ``[[phases]]`` array (hold, approach, reconfigure until the residuals
converge, force ramp, release, retreat, object trajectory) that
:class:`wbqp.control.phases.PhaseSupervisor` runs. Files are parsed with :mod:`tomllib` (no
code is evaluated) and validated against a schema declared once: each key of
:data:`SCHEMA`, :data:`OBJECT_SHAPES`, :data:`ARRAY_SCHEMA` and :data:`OPTIONAL_SCHEMA` is a
:class:`~wbqp._validate.Field` (kind, finite, range and sign, unit, default), the keys of
``[object]`` and of a phase depend on its ``shape`` and ``kind``
(:class:`~wbqp._validate.Table`), and :data:`RELATIONS` holds the conditions between keys
(the phase script names the contacts' tips in a state it can act on, its deadlines follow
each other within the run, no pad is compressed beyond its length, ...). An unknown key, a
wrong type, a value out of range, a failed relation or a missing field raises
:class:`~wbqp.errors.ScenarioError` naming the file, the key, the value and what is allowed.
The sections of :data:`SCHEMA` and :data:`ARRAY_SCHEMA` are required, key by key (but for
keys with a default); those of :data:`OPTIONAL_SCHEMA` (stage-2 gains, PyBullet plant,
stage 1's failure policy, faults) may be left out, in whole or in part: the keys present are
validated the same way, the missing ones take their defaults, and unknown keys are still
rejected. What only the robot knows (its fingertip names, the length of ``start_q``) is
checked when the controller is built, with the same kind of message.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import load_named_toml
from ._validate import REQUIRED, Field, FloatArray, Relation, Table, TableArray
from .errors import ScenarioError, UnknownScenario
from .faults.plan import SCHEMA as FAULTS_SCHEMA
from .model.rotations import rot_x, rot_y, rot_z
from .model.surfaces import Cylinder, RoundedBox, RoundedRectangle, Sphere, Spheroid, Surface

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
_LENGTH = _positive("m")
_TIPS = Field("strings", nonempty=True)  # fingertip frame names, at least one

OBJECT_SHAPES: dict[str, dict[str, Field]] = {
    # wbqp.model.surfaces.RoundedRectangle: an extruded rounded rectangle (the planar case)
    "rounded_rectangle": {
        "flat_half_x": _nonnegative("m"),
        "flat_half_y": _nonnegative("m"),
        "radius": _LENGTH,  # corner radius
        "height": _LENGTH,  # extrusion along object z
    },
    "sphere": {"radius": _LENGTH},
    "spheroid": {"radius": _LENGTH, "polar_radius": _LENGTH},  # equatorial, along object z
    "cylinder": {"radius": _LENGTH, "height": _LENGTH},  # lateral surface, axis object z
    "rounded_box": {
        "flat_half_x": _nonnegative("m"),
        "flat_half_y": _nonnegative("m"),
        "flat_half_z": _nonnegative("m"),
        "radius": _LENGTH,  # edge and corner radius
    },
}
"""The size keys of ``[object]`` for each ``shape`` (m): only those of its shape are allowed."""

SCHEMA: dict[str, dict[str, Field]] = {
    "scenario": {
        "name": Field("string", nonempty=True),
        "description": Field("string"),
        "duration": _positive("s"),
        "dt": Field("number", minimum=DT_RANGE_S[0], maximum=DT_RANGE_S[1], unit="s"),
        "integrator": Field("choice", choices=("euler", "rk4")),
    },
    "robot": {
        # exactly one of name (a bundled profile or an example-robot-data robot) and urdf
        # (a file, relative to the scenario's folder); see RELATIONS
        "name": Field("string", default=""),
        "urdf": Field("string", default=""),
        # a bundled profile's name or a profile file (relative to the scenario's folder);
        # "": the bundled profile of `name` if there is one (none for a urdf)
        "profile": Field("string", default=""),
        "start_q": Field("vector"),  # its length and limits are the robot's: checked at start
        "allow_outside_limits": Field("boolean", default=False),
    },
    "object": {  # and the size keys of its shape (OBJECT_SHAPES)
        "shape": Field("choice", choices=tuple(OBJECT_SHAPES)),
        "mass": _positive("kg"),
        "position": Field("vector", size=3, unit="m"),
        # rad: roll, pitch, yaw, R = Rz(yaw) Ry(pitch) Rx(roll) (the URDF convention)
        "orientation": Field("vector", size=3, unit="rad"),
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
        # (a, b): the ellipse around the object (its z axis dropped); (a, b, c) in 3-D
        "palm_semi_axes": Field("vector", exclusive_minimum=0.0, unit="m"),
        "link_clearance": _nonnegative("m"),
        "link_influence": _positive("m"),
        "contact_speed": _positive("m/s"),
        "contact_turn_rate": _positive("rad/s"),
        # every joint's speed bound (hard rows): the URDF's velocity limit where smaller,
        # 0 for the URDF's alone
        "joint_speed": _nonnegative("rad/s", default=0.0),
        # every joint's safe band shrunk by this much at both ends, inside the URDF's (and
        # joint_band_deg's) limits: a plant with hard joint stops (PyBullet) never meets them
        "joint_margin": _nonnegative("rad", default=0.0),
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
}
"""Every table a scenario file must have: ``{section: {key: Field}}`` (``[object]``: the
keys of every shape; its size keys are in :data:`OBJECT_SHAPES`).

Each :class:`~wbqp._validate.Field` declares the key's kind, range, unit and (for the keys
that may be left out) default; :data:`RELATIONS` declares the conditions between keys.
"""

CONTACT_TYPES = ("fixed", "sliding", "planar_fixed", "planar_sliding")
"""``[[contacts]] type``: the values of :class:`wbqp.model.contact.ContactType`."""
_FIXED_TYPE = {"sliding": "fixed", "planar_sliding": "planar_fixed"}

PHASE_KINDS: dict[str, dict[str, Field]] = {
    # nothing changes for `duration`
    "hold": {"duration": _positive("s")},
    # the tips move to the surface under their fingertip tasks; each contact becomes active
    # (its type) with `force` when its pad touches; the phase ends when every tip touches
    "approach": {
        "tips": _TIPS,
        "depth": _nonnegative("m"),  # the target lies this far inside the pad's rest length
        "force": _nonnegative("N"),  # desired force of a tip once it touches
        "deadline": _positive("s"),  # run time by which every tip should touch (else an event)
    },
    # the residual tasks move the sliding contacts to force closure (never given as a
    # target); ends once eps_f and eps_m are both <= tolerance, or at the deadline
    "reconfigure": {
        "deadline": _positive("s"),  # run time at which it ends at the latest
        "tolerance": _nonnegative(default=0.0),  # 0: at the deadline only
    },
    # the tips' desired forces go smoothly (3 s^2 - 2 s^3) from their values to `forces`
    "ramp": {
        "tips": _TIPS,
        "forces": Field("vector", minimum=0.0, unit="N"),  # one per tip
        "duration": _positive("s"),
        "fix": Field("strings", default=[]),  # tips whose contacts stop sliding at the start
        # N: ends early once every tip whose force falls is at or below this (0: never)
        "stop_below": _nonnegative("N", default=0.0),
    },
    # the tips' contacts become inactive: they leave the object
    "release": {"tips": _TIPS},
    # the released tips move by `offsets` (world frame, m) under their fingertip tasks
    "retreat": {
        "tips": _TIPS,
        "offsets": Field("vectors", size=3, unit="m"),  # one per tip
        "duration": _nonnegative("s", default=0.0),  # before the next phase starts
    },
    # the object reference moves smoothly to the pose, in `duration`
    "trajectory": {
        "duration": _positive("s"),
        "position": Field("vector", size=3, unit="m"),
        "orientation": Field("vector", size=3, unit="rad"),  # roll, pitch, yaw
    },
}
"""The keys of a ``[[phases]]`` entry for each ``kind`` (besides ``kind`` and ``name``)."""

ARRAY_SCHEMA: dict[str, TableArray] = {
    "contacts": TableArray(
        Table(
            {
                "tip": Field("string", nonempty=True),  # a fingertip frame of the robot
                "type": Field("choice", choices=CONTACT_TYPES),
                "active": Field("boolean"),  # in contact at the start
                "force": _nonnegative("N", default=0.0),  # desired normal force at the start
            },
            relations=(
                Relation(
                    "active or force == 0",
                    ("active", "force"),
                    lambda active, force: active or force == 0,
                    "an inactive contact has no force",
                ),
            ),
        ),
        min_items=1,
    ),
    "phases": TableArray(
        Table(
            {
                "kind": Field("choice", choices=tuple(PHASE_KINDS)),
                "name": Field("string", default=""),  # in events and records ("": the kind)
            },
            tag="kind",
            variants=PHASE_KINDS,
            relations=(
                Relation(
                    "no tip named twice in tips",
                    ("tips",),
                    lambda tips: len(set(tips)) == len(tips),
                    "a phase acts on each tip once",
                ),
                Relation(
                    "len(forces) == len(tips)",
                    ("tips", "forces"),
                    lambda tips, forces: len(forces) == len(tips),
                    "one target force per tip",
                ),
                Relation(
                    "len(offsets) == len(tips)",
                    ("tips", "offsets"),
                    lambda tips, offsets: len(offsets) == len(tips),
                    "one offset per tip",
                ),
            ),
        ),
        min_items=1,
    ),
}
"""The arrays of tables a scenario file must have (``[[contacts]]``, ``[[phases]]``).

A phase's keys depend on its ``kind`` (:data:`PHASE_KINDS`); the phases run in file order.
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
        # ... but a holding (fixed) tip integrates its whole error: friction takes the net
        "holding_integral": Field("boolean", default=False),
        "arm_integral": _nonnegative("1/s^3", default=0.0),  # k_ia, arm computed torque's integral
        "arm_integral_limit": _nonnegative("rad", default=0.2),  # bound on |k_ia int e| / k_a
        "normal_position": _nonnegative(default=1.0),  # k_P's fraction along a pushing tip's normal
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
        # the 3-D planner's cone coefficient (0: friction_holding) and trust region (N, 0: none)
        "planner_friction": _nonnegative(default=0.0),
        "planner_max_change": _nonnegative("N", default=0.0),
        "object_feedback": _nonnegative("1/s", default=5.0),  # stage 1 on the measured object
        # the pads' friction law: "viscous" (regularised Coulomb), "elastic" (stick-slip);
        # "auto": viscous on the planar chain, elastic on a free (3-D) object
        "friction_model": Field("choice", choices=("auto", "viscous", "elastic"), default="auto"),
        # true: on PyBullet the contacts active at the start are fixed (the object hangs in
        # their friction; sliding pads are frictionless there); Scenario.for_plant
        "fix_start_contacts": Field("boolean", default=False),
        # m, stage 1's [limits] link_clearance on PyBullet (0: that value); Scenario.for_plant
        "link_clearance": _nonnegative("m", default=0.0),
        # false: no PyBullet contact of the object with the distal links (the pads stand for them)
        "distal_link_contacts": Field("boolean", default=True),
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

TABLES: dict[str, Table] = {
    **{section: Table(fields) for section, fields in SCHEMA.items()},
    "object": Table(SCHEMA["object"], tag="shape", variants=OBJECT_SHAPES),
    **{section: Table(fields) for section, fields in OPTIONAL_SCHEMA.items()},
}
"""Every table section as a :class:`~wbqp._validate.Table` (``[object]`` tagged by shape)."""


# -- the phase script, walked once without the robot ------------------------------------------


@dataclass(frozen=True)
class _Step:
    """One phase of the script, with the contacts as it finds them."""

    index: int
    phase: Mapping[str, Any]
    active: dict[str, bool]  # per contact tip, before the phase
    forces: dict[str, float]  # desired forces before the phase (N)


def _walk(contacts: list[Mapping[str, Any]], phases: list[Mapping[str, Any]]) -> list[_Step]:
    """The script's phases with the contacts' activity and desired forces before each.

    Tips the script names that no contact has are skipped (the script relation refuses
    them before any other relation reads the walk).
    """
    active = {c["tip"]: bool(c["active"]) for c in contacts}
    forces = {c["tip"]: float(c["force"]) for c in contacts}
    steps = []
    for i, phase in enumerate(phases):
        steps.append(_Step(i, phase, dict(active), dict(forces)))
        tips = [t for t in phase.get("tips", ()) if t in active]
        if phase["kind"] == "approach":
            for tip in tips:
                active[tip], forces[tip] = True, float(phase["force"])
        elif phase["kind"] == "ramp":
            for tip, force in zip(phase["tips"], phase["forces"]):
                if tip in forces:
                    forces[tip] = float(force)
        elif phase["kind"] == "release":
            for tip in tips:
                active[tip] = False
    return steps


def _script_problem(contacts: list[Mapping[str, Any]], phases: list[Mapping[str, Any]]) -> str:
    """Where the script names a tip no contact has, or one in a state its phase cannot take."""
    known = [c["tip"] for c in contacts]
    need = {
        "approach": ("tips", False, "inactive (approach takes contacts not yet touching)"),
        "ramp": ("tips", True, "active (a force needs a contact)"),
        "release": ("tips", True, "active (only a contact can be released)"),
        "retreat": ("tips", False, "inactive (released: a tip in contact cannot move off)"),
    }
    for step in _walk(contacts, phases):
        kind, where = step.phase["kind"], f"phases[{step.index}]"
        for key in ("tips", "fix"):
            for tip in step.phase.get(key, ()):
                if tip not in known:
                    return (
                        f"{where}.{key} names {tip!r}, which no contact has "
                        f"(contacts: {', '.join(known)})"
                    )
        if kind in need:
            key, state, what = need[kind]
            for tip in step.phase[key]:
                if step.active[tip] != state:
                    return f"{where}.{key}: {tip!r} must be {what} there"
        for tip in step.phase.get("fix", ()):
            if not step.active[tip]:
                return f"{where}.fix: {tip!r} must be active (only a contact can be fixed)"
        if kind == "reconfigure" and not any(step.active.values()):
            return f"{where}: no contact is active there (the residuals need one)"
    return ""


def _schedule(phases: list[Mapping[str, Any]]) -> list[tuple[float, float]]:
    """Per phase: its nominal ``(start, end)`` times (s) in the script.

    An approach or reconfiguration ends at its deadline at the latest (the nominal end);
    a timed phase lasts its duration; a release takes no time.
    """
    out, t = [], 0.0
    for phase in phases:
        start = t
        t = float(phase["deadline"]) if "deadline" in phase else t + float(phase.get("duration", 0))
        out.append((start, t))
    return out


def _schedule_problem(phases: list[Mapping[str, Any]], duration: float) -> str:
    for i, (phase, (start, end)) in enumerate(zip(phases, _schedule(phases))):
        if "deadline" in phase:
            if not start < end < duration:
                return (
                    f"phases[{i}].deadline = {end:g} s ({phase['kind']}) is not in "
                    f"({start:g}, {duration:g}) s: after the phases before it, before the end "
                    "of the run"
                )
        elif end > duration:
            return (
                f"phases[{i}] ({phase['kind']}) ends at {end:g} s, after scenario.duration = "
                f"{duration:g} s"
            )
    return ""


def _lowered(step: _Step) -> list[tuple[str, float, float]]:
    """A ramp's tips whose force falls: ``(tip, start force, target)``."""
    return [
        (tip, step.forces[tip], float(target))
        for tip, target in zip(step.phase["tips"], step.phase["forces"])
        if float(target) < step.forces[tip]
    ]


def _stop_problem(contacts: list[Mapping[str, Any]], phases: list[Mapping[str, Any]]) -> str:
    for step in _walk(contacts, phases):
        if step.phase["kind"] != "ramp":
            continue
        stop = float(step.phase["stop_below"])
        for tip, start, _ in _lowered(step):
            if stop >= start:
                return (
                    f"phases[{step.index}].stop_below = {stop:g} N is not below {start:g} N, "
                    f"the force {tip} starts the ramp with"
                )
    return ""


def _set_forces(
    contacts: list[Mapping[str, Any]], phases: list[Mapping[str, Any]]
) -> Iterator[tuple[str, float]]:
    """Every desired force the script sets: ``(key, value)``."""
    for i, c in enumerate(contacts):
        yield f"contacts[{i}].force", float(c["force"])
    for i, phase in enumerate(phases):
        if phase["kind"] == "approach":
            yield f"phases[{i}].force", float(phase["force"])
        elif phase["kind"] == "ramp":
            for k, force in enumerate(phase["forces"]):
                yield f"phases[{i}].forces[{k}]", float(force)


def _compression_problem(
    contacts: list[Mapping[str, Any]],
    phases: list[Mapping[str, Any]],
    stiffness: float,
    rest: float,
) -> str:
    for key, force in _set_forces(contacts, phases):
        if force / stiffness >= rest:
            return (
                f"{key} = {force:g} N compresses the pads by {force / stiffness:g} m "
                f">= pads.rest_length = {rest:g} m (pads.stiffness = {stiffness:g} N/m)"
            )
    return ""


def _depth_problem(phases: list[Mapping[str, Any]], rest: float) -> str:
    for i, phase in enumerate(phases):
        if phase["kind"] == "approach" and not phase["depth"] < rest:
            return f"phases[{i}].depth = {phase['depth']!r} m >= pads.rest_length = {rest:g} m"
    return ""


# The discrete loop of an equality task, e+ = (1 - K dt) e, is stable for K dt below 2
# (explicit Euler) or below ~2.78 (classic RK4 on the negative real axis).
_STABLE_GAIN_DT = {"euler": 2.0, "rk4": 2.78}
_TASK_GAINS = tuple(
    f"gains.{k}" for k, f in SCHEMA["gains"].items() if f.kind == "number" and f.unit == "1/s"
)


def _planar(contacts: list[Mapping[str, Any]]) -> list[bool]:
    return [str(c["type"]).startswith("planar_") for c in contacts]


RELATIONS: tuple[Relation, ...] = (
    Relation(
        "exactly one of robot.name and robot.urdf is given",
        ("robot.name", "robot.urdf"),
        lambda name, urdf: bool(name.strip()) != bool(urdf.strip()),
        "the robot is a bundled profile or example-robot-data name, or a URDF file",
    ),
    Relation(
        "the contacts' tips are distinct",
        ("contacts",),
        lambda contacts: len({c["tip"] for c in contacts}) == len(contacts),
        "one contact per fingertip",
        lambda contacts: "tips " + ", ".join(c["tip"] for c in contacts),
    ),
    Relation(
        "every contact type is planar (planar_fixed, planar_sliding) or none is",
        ("contacts",),
        lambda contacts: len(set(_planar(contacts))) == 1,
        "a grasp keeps the planar twist rows (x, y, yaw) or all six",
        lambda contacts: "types " + ", ".join(c["type"] for c in contacts),
    ),
    Relation(
        "limits.palm_semi_axes has 2 entries, or 3 with 3-D contacts",
        ("limits.palm_semi_axes", "contacts"),
        lambda axes, contacts: len(axes) == 2 or (len(axes) == 3 and not any(_planar(contacts))),
        "(a, b): the elliptic cylinder around the object's z axis; (a, b, c): an ellipsoid",
        lambda axes, contacts: (
            f"{len(axes)} entries, " + ("planar" if all(_planar(contacts)) else "3-D") + " contacts"
        ),
    ),
    Relation(
        "the phases name the contacts' tips, in a state they can act on",
        ("contacts", "phases"),
        lambda contacts, phases: not _script_problem(contacts, phases),
        "each phase acts on contacts, touching or not, as its kind needs",
        _script_problem,
    ),
    Relation(
        "the phases' deadlines follow each other and the phases end within scenario.duration",
        ("phases", "scenario.duration"),
        lambda phases, duration: not _schedule_problem(phases, duration),
        "deadlines are run times; durations add up after them",
        _schedule_problem,
    ),
    Relation(
        "a ramp's stop_below < the start force of every tip it lowers",
        ("contacts", "phases"),
        lambda contacts, phases: not _stop_problem(contacts, phases),
        "otherwise the ramp stops the moment it starts",
        _stop_problem,
    ),
    Relation(
        "every force the script sets / pads.stiffness < pads.rest_length",
        ("contacts", "phases", "pads.stiffness", "pads.rest_length"),
        lambda *values: not _compression_problem(*values),
        "a pad cannot be compressed by more than its length",
        _compression_problem,
    ),
    Relation(
        "every approach depth < pads.rest_length",
        ("phases", "pads.rest_length"),
        lambda phases, rest: not _depth_problem(phases, rest),
        "the approach target would lie inside the object",
        _depth_problem,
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
"""Conditions between the keys of a scenario (checked in order, once every key is valid).

A key is ``section.key``; ``contacts`` and ``phases`` stand for their whole arrays (every
entry with its defaults filled in).
"""


# -- the object and the robot, from a scenario's sections -----------------------------------


def rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (the URDF convention); exactly ``Rz(yaw)`` when flat."""
    R = rot_z(float(yaw))
    if pitch:
        R = R @ rot_y(float(pitch))
    if roll:
        R = R @ rot_x(float(roll))
    return R


def object_surface(obj: Mapping[str, Any]) -> Surface:
    """The surface of a scenario's ``[object]`` section (:data:`OBJECT_SHAPES`)."""
    shape = obj["shape"]
    if shape == "rounded_rectangle":
        return RoundedRectangle(
            obj["flat_half_x"], obj["flat_half_y"], obj["radius"], obj["height"]
        )
    if shape == "sphere":
        return Sphere(obj["radius"])
    if shape == "spheroid":
        return Spheroid(obj["radius"], obj["polar_radius"])
    if shape == "cylinder":
        return Cylinder(obj["radius"], obj["height"])
    if shape == "rounded_box":
        return RoundedBox(obj["flat_half_x"], obj["flat_half_y"], obj["flat_half_z"], obj["radius"])
    raise ScenarioError(f"object.shape = {shape!r} (allowed: {', '.join(OBJECT_SHAPES)})")


def object_pose(obj: Mapping[str, Any]) -> tuple[FloatArray, FloatArray]:
    """``(R, p)`` of a scenario's ``[object]`` section: its rotation and position (m)."""
    return rpy_matrix(*obj["orientation"]), np.array(obj["position"], dtype=float)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: one entry per section of the file.

    Attributes:
        name: The scenario's name.
        path: The file it was read from.
        data: ``{section: {key: value}}`` as in the file (validated), every section of
            :data:`OPTIONAL_SCHEMA` present with its missing keys at their defaults; the
            arrays of :data:`ARRAY_SCHEMA` as lists of such dictionaries.
    """

    name: str
    path: Path
    data: Mapping[str, Any]

    def __getitem__(self, section: str) -> Any:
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
        ``stage1_period / substeps``); with ``[bullet] fix_start_contacts`` the contacts
        active at the start are ``fixed`` (``planar_fixed``) in the copy; a ``[bullet]
        link_clearance`` > 0 replaces ``[limits] link_clearance`` in the copy. Otherwise, and for
        other plants, ``self``.
        """
        if plant != "bullet":
            return self
        schema = OPTIONAL_SCHEMA["bullet"]
        bullet = self.data.get("bullet", {})
        period = float(bullet.get("stage1_period", schema["stage1_period"].default))
        new_period = period > 0.0 and period != self.dt
        fix = bool(bullet.get("fix_start_contacts", schema["fix_start_contacts"].default))
        clearance = float(bullet.get("link_clearance", schema["link_clearance"].default))
        if not new_period and not fix and clearance == 0.0:
            return self
        data = self.copied_data()
        if new_period:
            data["scenario"]["dt"] = period
        if clearance > 0.0:
            data["limits"]["link_clearance"] = clearance
        if fix:
            for entry in data["contacts"]:
                if entry["active"]:
                    entry["type"] = _FIXED_TYPE.get(entry["type"], entry["type"])
        return replace(self, data=data)

    def copied_data(self) -> dict[str, Any]:
        """A copy of :attr:`data` to edit: every table and array entry copied (one level)."""
        return {
            section: [dict(entry) for entry in values] if isinstance(values, list) else dict(values)
            for section, values in self.data.items()
        }

    @property
    def start_q(self) -> np.ndarray:
        """Approximate start configuration (rad); the exact contact one is solved at start-up."""
        return np.array(self.data["robot"]["start_q"], dtype=float)

    @property
    def planar(self) -> bool:
        """Whether the contacts are planar (``planar_fixed``, ``planar_sliding``)."""
        return all(_planar(self.data["contacts"]))

    def object_surface(self) -> Surface:
        """The object's surface (:func:`object_surface` of ``[object]``)."""
        return object_surface(self.data["object"])

    def object_pose(self) -> tuple[FloatArray, FloatArray]:
        """The object's start pose ``(R, p)`` (:func:`object_pose` of ``[object]``)."""
        return object_pose(self.data["object"])

    def load_robot(self, **options: Any) -> Any:
        """The scenario's robot (a :class:`~wbqp.model.robot.Robot`), from ``[robot]``.

        ``name`` is loaded as :meth:`Robot.load <wbqp.model.robot.Robot.load>` loads it,
        ``urdf`` as a URDF file with the profile's fingertips, pads, palms, couplings and
        locks; ``profile`` (a bundled profile's name or a ``.toml`` file) replaces the
        bundled one of ``name``. Relative paths are relative to the scenario's folder.

        Args:
            **options: Keyword arguments of ``Robot.load`` (``load_collision=False``, ...).

        Raises:
            ScenarioError: for a URDF or profile file that does not exist, or a name that
                is neither a bundled profile nor an example-robot-data robot, naming the
                file, the key and the value.
        """
        from .errors import UnknownRobot
        from .model.loading import robot_from_urdf
        from .model.profile import bundled_profiles, load_profile
        from .model.robot import Robot

        robot = self.data["robot"]
        profile: Any = "auto"
        if robot["profile"]:
            profile = robot["profile"]
            if profile not in bundled_profiles():
                profile = self._file("robot.profile", profile, "a bundled profile's name or")
        if robot["urdf"]:
            urdf = self._file("robot.urdf", robot["urdf"], "")
            chosen = None if profile == "auto" else load_profile(profile)
            built, _ = robot_from_urdf(
                Robot,
                urdf,
                chosen.fingertips if chosen else (),
                chosen.palms if chosen else (),
                profile=chosen,
                free_flyer=chosen.free_flyer if chosen else False,
                locked_joints=chosen.locked_joints if chosen else None,
                couplings=chosen.couplings if chosen else None,
                **options,
            )
            return built
        try:
            return Robot.load(robot["name"], profile=profile, **options)
        except UnknownRobot as exc:
            raise ScenarioError(f"{self.path}: robot.name = {robot['name']!r}: {exc}") from exc

    def _file(self, key: str, value: str, what: str) -> Path:
        """The existing file ``value`` names (relative to the scenario's folder)."""
        file = Path(value)
        if not file.is_absolute():
            file = self.path.parent / file
        if not file.is_file():
            raise ScenarioError(
                f"{self.path}: {key} = {value!r}: no such file ({file}); allowed: {what} "
                "a file, absolute or relative to the scenario's folder"
            )
        return file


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
            wrong type or outside its range (:data:`SCHEMA`, :data:`OBJECT_SHAPES`,
            :data:`ARRAY_SCHEMA`, :data:`OPTIONAL_SCHEMA`), or a :data:`RELATIONS`
            condition fails; the message names the file, the key, the value and what is
            allowed.
    """
    path, data = load_named_toml(name_or_path, bundled_scenarios(), UnknownScenario, ScenarioError)
    filled = _validate(path, data)
    return Scenario(str(filled["scenario"]["name"]), path, filled)


def _validate(path: Path, data: Mapping[str, Any]) -> dict[str, Any]:
    """Check ``data`` against the schema and :data:`RELATIONS`; return it with defaults."""
    known = [*SCHEMA, *ARRAY_SCHEMA, *OPTIONAL_SCHEMA]
    for section in data:
        if section not in known:
            raise ScenarioError(f"{path}: unknown section [{section}] (known: {', '.join(known)})")
    filled: dict[str, Any] = {}
    values: dict[str, Any] = {}
    for section in known:
        spec: Table | TableArray = ARRAY_SCHEMA.get(section) or TABLES[section]
        if section not in data and section not in OPTIONAL_SCHEMA:
            what = f"[[{section}]]" if section in ARRAY_SCHEMA else f"[{section}]"
            raise ScenarioError(f"{path}: missing section {what}")
        given = data.get(section, {})
        problem = spec.problem(section, given)
        if problem is not None:
            raise ScenarioError(f"{path}: {problem}")
        filled[section] = spec.filled(given)
        if section in ARRAY_SCHEMA:
            values[section] = filled[section]
        else:
            values.update({f"{section}.{key}": v for key, v in filled[section].items()})
    for relation in RELATIONS:
        problem = relation.problem(values)
        if problem is not None:
            raise ScenarioError(f"{path}: {problem}")
    return filled
