"""PyBullet as the plant: rigid-body dynamics, elastic fingertip pads, force sensors.

:class:`BulletPlant` simulates the robot of a scenario in PyBullet (DIRECT mode) from the
same URDF as the Pinocchio model, plus the object: for the planar case (a
``rounded_rectangle``) a generated URDF of a body on a planar chain (prismatic x, prismatic
y, revolute z) with the scenario's mass and a rounded-box collision shape; any 3-D shape
(sphere, spheroid, cylinder, rounded box) is a free rigid body with 6 DOF under gravity, a
uniform solid of the scenario's mass (:mod:`wbqp.plants.bullet_object`), on which the pads'
wrench acts as an external force and torque about its centre of mass. PyBullet's default
velocity motors are disabled and every joint is torque controlled.

The robot (:mod:`wbqp.plants.bullet_robot`) is loaded from its installed URDF (PyBullet
finds example-robot-data's meshes from there, offline). Frames without ``<inertial>``
(Alex's ten ``*_anchor`` fingertip frames, which PyBullet would give 1 kg each, enough for
torque control to diverge) get a negligible mass (1e-6 kg) at load time; rotational
inertias PyBullet rejects as non-physical (Alex's palms) are zeroed in the plant's own
Pinocchio model as PyBullet zeroes them, so that the implicit steps integrate the mass
matrix PyBullet does. The plant's coordinates are every moving joint of the URDF: locked
joints (Alex's neck) are held by stiff springs, and each joint coupling ``q_c = r q_d + o``
(Alex's finger linkages) is enforced by the linkage's stiffness, a spring-damper on the
coupling error between the coupled joint and its driver, integrated implicitly with the
rest; stage 2's torques act on the controller's (actuated) coordinates, a finger's on its
driver, and reach the coupled joint through the linkage, so the simulated fingers move as
the controller's coupled model says (tested: 0.5 mrad of coupling error under a 1.5 N pad
force). :meth:`BulletPlant.measure` and :meth:`BulletPlant.sense` report the controller's
coordinates.

The plant is physics only: stage 2 is a controller
(:class:`~wbqp.control.stage2.Stage2Controller`, eq. 13) that the simulation loop runs at
the physics rate from what the plant senses (:func:`~wbqp.control.stage2.run_tick`). Each
control tick (``dt``, the scenario's period: stage 1's, which :func:`make_plant` sets to
``[bullet] stage1_period``) is split into ``substeps`` physics steps. After each step
the plant

1. reads the joint and object states from PyBullet;
2. evaluates the elastic pad of every fingertip itself, on the scenario's contact tips (the
   pad frames' origins of the robot profile; PyBullet's own contact between the pads and
   the object is disabled, as its ``contactStiffness`` is not a true stiffness): the gap
   from the pad centre to the object surface along the surface normal, the compression
   ``dl = l - gap`` and the normal force ``f_n = max(0, k dl + d dl_dot)``, plus the
   friction of ``friction_model``: ``"viscous"``, a regularised Coulomb friction
   ``f_t = -mu f_n tanh(|v_t| / v_eps) v_t / |v_t|`` (the planar default), or
   ``"elastic"``, stick-slip: a tangential spring-damper (the pad's ``k``, ``d``) from the
   point where the pad gripped, capped at ``mu f_n`` (its anchor slides beyond), which
   holds a static load without creeping (the 3-D default: the viscous law let Alex's sphere
   creep down 4 mm/s under its weight, and with a small ``v_eps`` it chattered).

:meth:`BulletPlant.sense` reads the joints and force sensors there (and the contact normals
stage 2 uses); :meth:`BulletPlant.step` applies stage 2's motor torques plus the
generalized forces of the pad forces (``J^T f`` on the robot, the opposite wrench on the
object) and of the springs with ``TORQUE_CONTROL`` and steps. With
``integration="implicit"`` (the default) these forces are first made linearly implicit in
the stiff terms (:mod:`wbqp.plants.implicit`; the pads', their friction's, the springs' and
stage 2's from its ``derivatives()``): steps of 2 ms are then stable, where explicit ones
must stay at or below 0.25 ms. :meth:`BulletPlant.apply` runs one tick of the plant's own
:attr:`BulletPlant.stage2` (a convenience for scripts).

URDFs are loaded with their own inertias and exact cylinders (``URDF_USE_IMPLICIT_CYLINDER``):
PyBullet's default convex hulls put the object's rounded corners up to 1 mm beyond the
model's surface, enough for a finger link the controller keeps clear to push the object.
PyBullet keeps the URDF's joint limits as hard stops.

The force sensors report the pad model's normal force (optionally with a bias and Gaussian
noise). A non-finite state, or a pad compressed beyond its rest length (the rigid fingertip
inside the object), raises :class:`~wbqp.errors.SimulationDiverged`.

PyBullet is imported only in this module, and only when a :class:`BulletPlant` is built;
the build banner its C extension prints on import ("pybullet build time: ...") is dropped
(:func:`import_pybullet`).
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
import tempfile
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_scalar, as_vector
from ..control.force import (
    ForceGains,
    FrictionGraspForcePlanner,
    GraspForcePlanner,
    ParallelForceController,
    pad_offsets,
    shift_to_pads,
)
from ..control.stage2 import Reading, References, Stage2Controller
from ..errors import InvalidInput, ModelFileError, SimulationDiverged, UnknownPlant
from ..model.robot import Robot
from ..model.rotations import quaternion_from_matrix
from ..model.surfaces import RoundedRectangle, Surface
from ..scenario import OBJECT_SHAPES, OPTIONAL_SCHEMA, object_surface, rpy_matrix
from .bullet_object import FreeObject, cross_rows, nearest_points
from .bullet_robot import (
    COUPLING_DAMPING,
    COUPLING_STIFFNESS,
    LOCK_DAMPING,
    LOCK_STIFFNESS,
    BulletRobot,
    load_bullet_robot,
)
from .implicit import ElasticFriction, StiffForceJacobians, implicit_torques
from .kinematic import KinematicPlant, Measurement

__all__ = ["PLANTS", "BulletPlant", "PadContact", "PadModel", "bullet_options", "make_plant"]

PLANTS = ("kinematic", "bullet")
"""The plant names :func:`make_plant` knows."""

INTEGRATIONS: tuple[str, ...] = OPTIONAL_SCHEMA["bullet"]["integration"].choices
"""How :class:`BulletPlant` steps its stiff forces (``[bullet] integration``)."""

FRICTION_MODELS: tuple[str, ...] = OPTIONAL_SCHEMA["bullet"]["friction_model"].choices
"""The pads' friction laws (``[bullet] friction_model``): ``auto`` is ``viscous`` on the
planar chain, ``elastic`` on a free object."""

EXPLICIT_STEP_LIMIT = 2.5e-4
"""s: the longest explicit physics step the stiff pads and finger damping tolerate."""

_GRAVITY = (0.0, 0.0, -9.81)
_CHAIN_MASS = 1e-4  # kg, each of the two massless-in-spirit links of the planar chain
_CHAIN_INERTIA = 1e-9  # kg m^2


def import_pybullet() -> Any:
    """``import pybullet`` without the build banner its C extension prints.

    PyBullet's extension writes "pybullet build time: ..." from C when it is first imported
    (to file descriptor 2 in the 3.2 wheels). Descriptors 1 and 2 go to temporary files
    around the import, at the OS level (C's own buffers are flushed first); whatever else was
    written there is passed back to ``sys.stdout`` / ``sys.stderr``. An import that already
    happened (``sys.modules``) is returned as is.
    """
    module = sys.modules.get("pybullet")
    if module is not None:
        return module
    with _descriptor_captured(1) as out, _descriptor_captured(2) as err:
        import pybullet
    for text, stream in ((out, sys.stdout), (err, sys.stderr)):
        kept = [line for line in text[0].splitlines(True) if not line.startswith(_BANNER)]
        if kept:
            stream.write("".join(kept))
    return pybullet


_BANNER = "pybullet build time:"


@contextlib.contextmanager
def _descriptor_captured(fd: int) -> Iterator[list[str]]:
    """Send file descriptor ``fd`` to a temporary file; yield a list that receives its text."""
    captured = [""]
    try:
        (sys.stdout if fd == 1 else sys.stderr).flush()
        saved = os.dup(fd)
    except (OSError, ValueError, AttributeError):  # no usable descriptor: nothing to capture
        yield captured
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), fd)
        try:
            yield captured
        finally:
            _flush_c_streams()  # what C buffered goes to the file, not to the restored fd
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            captured[0] = sink.read().decode("utf-8", errors="replace")


def _flush_c_streams() -> None:
    """``fflush(NULL)`` of the C library (a no-op where it cannot be loaded)."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # pragma: no cover - platform dependent
        pass


def _urdf_flags(p: Any) -> int:
    """``loadURDF`` flags: the URDF's inertias (as Pinocchio reads them), exact cylinders.

    PyBullet's default turns each cylinder into a convex hull that bulges up to 1 mm.
    """
    return int(p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER)


class PlantFaults(Protocol):
    """Faults a plant lets in (from a :class:`wbqp.faults.FaultInjector`).

    See :attr:`BulletPlant.faults`.
    """

    def sense(self, t: float, forces: ArrayLike) -> FloatArray:
        """The force readings at time ``t`` (s) of the true ``forces``; NaN: no reading."""

    def lost(self, t: float) -> tuple[int, ...]:
        """Indices of the fingertips whose contact is lost at ``t`` (the tip slipped off)."""


@dataclass(frozen=True)
class PadModel:
    """The elastic pad of every fingertip (docs/case-study.md: the paper's values).

    Attributes:
        rest_length: ``l`` (m); a pad touches when the gap is below it.
        stiffness: ``k`` (N/m).
        damping: ``d`` (N s/m).
        friction: Coulomb coefficient ``mu`` per fingertip (near zero for sliding tips).
        friction_velocity: ``v_eps`` (m/s) of the ``tanh`` regularisation of friction.
    """

    rest_length: float
    stiffness: float
    damping: float
    friction: tuple[float, ...]
    friction_velocity: float = 1e-3

    def __post_init__(self) -> None:
        # any sequence of coefficients (a numpy array too) is kept as a tuple of floats, so
        # models compare by value (the plant reuses an evaluation while its model is equal)
        object.__setattr__(self, "friction", tuple(float(mu) for mu in self.friction))


@dataclass(frozen=True)
class PadContact:
    """The state of one pad after the last substep (world frame).

    Attributes:
        tip: Fingertip frame name.
        gap: Distance from the pad centre to the object surface along the normal (m).
        compression: ``dl = l - gap`` (m); positive when the pad touches.
        compression_rate: ``dl_dot`` (m/s).
        normal: Outward unit normal of the object at the nearest surface point (3,).
        point: Nearest surface point (3,) (m).
        normal_force: ``max(0, k dl + d dl_dot)`` when touching, else 0 (N).
        friction_force: Tangential force on the fingertip (3,) (N).
        in_contact: Whether the pad touches (``dl > 0``).
    """

    tip: str
    gap: float
    compression: float
    compression_rate: float
    normal: FloatArray
    point: FloatArray
    normal_force: float
    friction_force: FloatArray
    in_contact: bool


def bullet_options(scenario: Any) -> dict[str, Any]:
    """Keyword arguments of :class:`BulletPlant` from a scenario's optional sections.

    ``substeps`` divides the stage-1 tick of ``scenario.for_plant("bullet")`` (what
    :func:`make_plant` builds for); with another scenario's ``dt`` the physics step differs.
    ``[force_control]`` gives the stage-2 :class:`~wbqp.control.force.ForceGains`,
    ``[bullet]`` the substeps, friction (``friction_holding`` for tips 1, 2 that hold at the
    start, ``friction_sliding`` for the others; :meth:`BulletPlant.sync` switches them with
    the contact types), sensor noise, bias and seed, and whether the
    :class:`~wbqp.control.force.GraspForcePlanner` runs. Missing keys take the defaults of
    :data:`wbqp.scenario.OPTIONAL_SCHEMA` (also for a scenario built by hand without them).
    """
    data = getattr(scenario, "data", scenario)

    def section(name: str) -> dict[str, Any]:
        given = data.get(name, {}) if hasattr(data, "get") else {}
        return {k: given.get(k, f.default) for k, f in OPTIONAL_SCHEMA[name].items()}

    b = section("bullet")
    contacts = data.get("contacts", []) if hasattr(data, "get") else []
    holding = [not str(c.get("type", "")).endswith("sliding") for c in contacts]
    if not contacts:  # a scenario built by hand without contacts: the planar case's four
        holding = [True, True, False, False]
    friction = tuple(b["friction_holding"] if h else b["friction_sliding"] for h in holding)
    return {
        "substeps": int(b["substeps"]),
        "integration": str(b["integration"]),
        "gains": ForceGains.from_mapping(section("force_control")),
        "friction": friction,
        "friction_holding": float(b["friction_holding"]),
        "friction_sliding": float(b["friction_sliding"]),
        "friction_velocity": float(b["friction_velocity"]),
        "force_noise": float(b["force_noise"]),
        "force_bias": float(b["force_bias"]),
        "seed": int(b["seed"]),
        "grasp_force_planner": _grasp_force_planner(data, b),
        "friction_model": str(b["friction_model"]),
        "distal_link_contacts": bool(b["distal_link_contacts"]),
    }


def _grasp_force_planner(
    data: Any, b: Mapping[str, Any]
) -> GraspForcePlanner | FrictionGraspForcePlanner | None:
    """The ``[bullet] grasp_force_planner`` of a scenario (None: off).

    Planar (zero net planar wrench) on a ``rounded_rectangle``, else the 3-D one with
    friction cones (``planner_friction``: 0 takes ``friction_holding``;
    ``planner_max_change``: its trust region, 0: none), for the object's mass under gravity.
    """
    if not b["grasp_force_planner"]:
        return None
    obj = data.get("object", {}) if hasattr(data, "get") else {}
    if obj.get("shape", "rounded_rectangle") == "rounded_rectangle":
        return GraspForcePlanner()
    friction = float(b["planner_friction"]) or float(b["friction_holding"])
    change = float(b["planner_max_change"]) or math.inf
    return FrictionGraspForcePlanner(
        friction, float(obj.get("mass", 0.0)), _GRAVITY, max_change=change
    )


def make_plant(name: str, scenario: Any, **options: Any) -> KinematicPlant | BulletPlant:
    """Build a plant by name for a scenario.

    The bullet plant is built for ``scenario.for_plant("bullet")``: its tick is the
    scenario's ``[bullet] stage1_period``. Build the controller from the same scenario
    (:func:`~wbqp.simulate` checks that the two ticks agree).

    Args:
        name: ``"kinematic"`` or ``"bullet"``.
        scenario: A loaded :class:`~wbqp.scenario.Scenario`.
        **options: Keyword arguments of :class:`BulletPlant` (``"bullet"`` only); they
            override those of the scenario's ``[bullet]`` and ``[force_control]`` sections
            (:func:`bullet_options`).

    The scenario's model-mismatch faults (``[faults]``: object pose, pad stiffness, link
    lengths; :mod:`wbqp.faults.mismatch`) make the plant's world differ from the model the
    controller is built from.

    Raises:
        UnknownPlant: for any other name (the message lists the known ones).
    """
    from ..faults import FaultPlan, plant_robot, plant_scenario

    plan = FaultPlan.from_mapping(getattr(scenario, "data", {}).get("faults"))
    if name == "kinematic":
        if options:
            raise InvalidInput(f"the kinematic plant takes no options, got {sorted(options)}")
        return KinematicPlant(plant_scenario(scenario, plan))
    if name == "bullet":
        scenario = scenario.for_plant("bullet")
        settings = {**bullet_options(scenario), **options}
        if plan.link_length_error and "robot" not in settings:
            robot, urdf = plant_robot(scenario.load_robot(), plan)
            settings.update(robot=robot, urdf_path=urdf)
        return BulletPlant(plant_scenario(scenario, plan), **settings)
    raise UnknownPlant(name, PLANTS)


class BulletPlant:
    """A torque-controlled PyBullet plant with elastic fingertip pads and force sensors.

    Driven by :meth:`sense` and :meth:`step` (stage 2's torques); :meth:`apply` runs one
    stage-1 tick of its own :attr:`stage2`. On a robot with couplings or locked joints
    (Alex), PyBullet simulates every joint of the URDF: links without inertia get a
    negligible mass at load time, locked joints are held by springs and couplings by the
    linkage's stiffness (see the module and :mod:`wbqp.plants.bullet_robot`); torques,
    measurements and readings are in the controller's coordinates.

    Args:
        scenario: A loaded :class:`~wbqp.scenario.Scenario` (robot, object, pads, ``dt``).
        robot: The Pinocchio robot (default ``scenario.load_robot()``, its ``[robot]``).
        urdf_path: The robot URDF PyBullet loads (default ``robot.urdf_path``).
        q0: Initial joint positions (default the scenario's ``start_q``).
        substeps: Physics steps per control tick (PyBullet's time step is ``dt/substeps``).
        integration: ``"implicit"``: each step is linearly implicit in the stiff forces
            (pads, friction, stage 2's force feedback and damping;
            :mod:`wbqp.plants.implicit`), stable at the 2 ms tick. ``"explicit"``: the forces
            are held over each step; the pads are stiff (``sqrt(k / m_tip)`` ~ 2e3 rad/s),
            so keep ``dt/substeps`` at 0.25 ms or below.
        gains: Gains of :attr:`stage2` (default :class:`~wbqp.control.force.ForceGains`).
        friction: Pad Coulomb coefficient, one value or one per fingertip.
        friction_velocity: ``v_eps`` of the friction regularisation (m/s).
        force_noise: Standard deviation of the force sensors' Gaussian noise (N).
        force_bias: Bias of the force sensors (N), one value or one per fingertip.
        seed: Seed of the sensor noise.
        fixed_object: Weld the object to the world (no chain; for the one-finger test).
            The world then takes any net wrench, so stage 2 integrates every tip's whole
            force error (``ForceGains.internal_integral`` is switched off).
        object_mass: Override the scenario's object mass (kg).
        friction_holding, friction_sliding: Friction coefficients :meth:`sync` gives fixed
            and sliding (or inactive) contacts; default: no switching.
        grasp_force_planner: The grasp force planner of :attr:`stage2`: if given, each
            tick the desired forces of the holding tips (fixed active contacts, set by
            :meth:`sync`) come from it: zero net wrench on the object with the sensed forces
            of the other tips (:attr:`planned_forces`): a
            :class:`~wbqp.control.force.GraspForcePlanner` on a planar object, a
            :class:`~wbqp.control.force.FrictionGraspForcePlanner` (equilibrium under
            gravity inside friction cones) on a 3-D one.
        friction_model: ``"viscous"``, ``"elastic"`` (stick-slip; 3-D objects) or
            ``"auto"``: viscous on the planar chain, elastic on a free object (the module).
        coupling_stiffness: The linkage stiffness that enforces each joint coupling
            (N m/rad; :data:`~wbqp.plants.bullet_robot.COUPLING_STIFFNESS`).
        coupling_damping: Its damper (N m s/rad).
        lock_stiffness: The spring that holds each locked joint (N m/rad).
        lock_damping: Its damper (N m s/rad).
        distal_link_contacts: Rigid contact of the object with the distal links of the
            fingers without a pad. The pads' links never have one: the link of each contact
            tip (:attr:`fingertips`: the planar robot's pad spheres) and, for a tip link
            without a collision shape of its own (Alex's ``*_anchor`` frames, on their
            distal link's pad side), the link that carries it touch the object only through
            the elastic pad, as :class:`~wbqp.constraints.ObjectClearance` leaves exactly
            those links out of stage 1's clearance rows. True (the default): every
            other link, the distal links of the fingers without a contact (Alex's ring and
            pinky) included, keeps PyBullet's rigid contact, so a link stage 1 lets touch the
            object pushes it. False: the distal links of every fingertip of the robot have
            none (a link a wrong plan puts on the object then passes through it unseen:
            for diagnosis only). :attr:`pad_links` lists the links without contact.

    Raises:
        ModelFileError: if PyBullet cannot load the robot URDF, or the URDF's moving joints
            are neither the model's nor locked by its profile.
        InvalidInput: for a planar object turned about x or y, a grasp force planner or the
            elastic friction with the other kind of object, or invalid options.
    """

    name = "bullet"

    def __init__(
        self,
        scenario: Any,
        *,
        robot: Robot | None = None,
        urdf_path: str | Path | None = None,
        q0: ArrayLike | None = None,
        substeps: int = 1,
        integration: str = "implicit",
        gains: ForceGains | None = None,
        friction: float | Sequence[float] = 0.0,
        friction_velocity: float = 1e-3,
        force_noise: float = 0.0,
        force_bias: float | Sequence[float] = 0.0,
        seed: int | None = 0,
        fixed_object: bool = False,
        object_mass: float | None = None,
        friction_holding: float | None = None,
        friction_sliding: float | None = None,
        grasp_force_planner: GraspForcePlanner | FrictionGraspForcePlanner | None = None,
        friction_model: str = "auto",
        coupling_stiffness: float = COUPLING_STIFFNESS,
        coupling_damping: float = COUPLING_DAMPING,
        lock_stiffness: float = LOCK_STIFFNESS,
        lock_damping: float = LOCK_DAMPING,
        distal_link_contacts: bool = True,
    ):
        pybullet = import_pybullet()
        self._p = pybullet
        self._distal_link_contacts = bool(distal_link_contacts)
        self.scenario = scenario
        self.robot = robot if robot is not None else scenario.load_robot()
        contacts = scenario["contacts"] if "contacts" in getattr(scenario, "data", {}) else []
        self.fingertips: tuple[str, ...] = (
            tuple(str(c["tip"]) for c in contacts) if contacts else self.robot.fingertips
        )
        """The tips with a pad and a force sensor: the scenario's contacts, in their order."""
        for tip in self.fingertips:
            self.robot.frame_id(tip)
        n_tips = len(self.fingertips)
        if int(substeps) < 1:
            raise InvalidInput(f"substeps must be >= 1, got {substeps!r}")
        self.substeps = int(substeps)
        if integration not in INTEGRATIONS:
            raise InvalidInput(
                f"integration must be one of {', '.join(INTEGRATIONS)}, got {integration!r}"
            )
        self.integration = integration
        self.dt = float(scenario.dt)
        """Stage 1's period, one :meth:`apply` (s): the scenario's ``dt``."""
        self.time_step = self.dt / self.substeps
        """Physics and stage-2 step (s)."""
        if self.integration == "explicit" and self.time_step > EXPLICIT_STEP_LIMIT * (1 + 1e-9):
            warnings.warn(
                f"explicit physics steps of {self.time_step * 1e3:g} ms: the stiff pads and "
                f"finger damping need <= {EXPLICIT_STEP_LIMIT * 1e3:g} ms (raise substeps to "
                f"{math.ceil(self.dt / EXPLICIT_STEP_LIMIT - 1e-9)}, or integrate implicitly)",
                stacklevel=2,
            )
        pads = scenario["pads"]
        self.pads = PadModel(
            as_scalar("pads.rest_length", pads["rest_length"], positive=True),
            as_scalar("pads.stiffness", pads["stiffness"], positive=True),
            as_scalar("pads.damping", pads["damping"], nonnegative=True),
            tuple(float(x) for x in _per_tip("friction", friction, n_tips)),
            as_scalar("friction_velocity", friction_velocity, positive=True),
        )
        self.force_noise = as_scalar("force_noise", force_noise, nonnegative=True)
        self.force_bias = force_bias
        self._friction = np.array(self.pads.friction)
        self._friction_by_type = (
            None
            if friction_holding is None or friction_sliding is None
            else (
                as_scalar("friction_holding", friction_holding, nonnegative=True),
                as_scalar("friction_sliding", friction_sliding, nonnegative=True),
            )
        )
        self._rng = np.random.default_rng(seed)
        self.surface = _object_surface(scenario["object"])
        self.planar = isinstance(self.surface, RoundedRectangle)
        """Whether the object is planar (on a chain: x, y, yaw), else a free body (6 DOF)."""
        if isinstance(grasp_force_planner, GraspForcePlanner) and not self.planar:
            raise InvalidInput(
                "the grasp force planner balances planar wrenches: the PyBullet plant takes "
                f"it with a rounded_rectangle object, not a {scenario['object']['shape']} "
                "(a 3-D object takes a FrictionGraspForcePlanner)"
            )
        if isinstance(grasp_force_planner, FrictionGraspForcePlanner) and self.planar:
            raise InvalidInput(
                "a FrictionGraspForcePlanner balances 3-D wrenches: the planar object takes "
                "a GraspForcePlanner"
            )
        if friction_model not in FRICTION_MODELS:
            raise InvalidInput(
                f"friction_model must be one of {', '.join(FRICTION_MODELS)}, got "
                f"{friction_model!r}"
            )
        if friction_model == "auto":
            friction_model = "viscous" if self.planar else "elastic"
        if friction_model == "elastic" and self.planar:
            raise InvalidInput("the elastic friction model takes a 3-D object (a free body)")
        self.friction_model = friction_model
        """``"viscous"`` (regularised Coulomb) or ``"elastic"`` (stick-slip), see the class."""
        self._anchors = np.full((n_tips, 3), np.nan)  # elastic friction: object-frame anchors
        # ... as they were when the current state was read: every evaluation of one state
        # starts from these, so evaluating it again (new pads) gives the same friction
        self._state_anchors = self._anchors.copy()
        self.fixed_object = bool(fixed_object)
        if self.fixed_object:
            gains = replace(gains or ForceGains(), internal_integral=False)
        self.stage2 = Stage2Controller(
            self.robot,
            gains,
            self.fingertips,
            period=self.time_step,
            grasp_force_planner=grasp_force_planner,
        )
        """The stage 2 :meth:`apply` runs (and :func:`~wbqp.simulate`, unless given another):
        built from ``gains`` and ``grasp_force_planner`` on the plant's robot."""
        self._springs_options = {
            "coupling_stiffness": as_scalar("coupling_stiffness", coupling_stiffness,
                                            nonnegative=True),
            "coupling_damping": as_scalar("coupling_damping", coupling_damping, nonnegative=True),
            "lock_stiffness": as_scalar("lock_stiffness", lock_stiffness, nonnegative=True),
            "lock_damping": as_scalar("lock_damping", lock_damping, nonnegative=True),
        }  # fmt: skip
        self._object_mass = as_scalar(
            "object_mass",
            scenario["object"]["mass"] if object_mass is None else object_mass,
            positive=True,
        )
        obj = scenario["object"]
        self._object_origin = as_vector("object.position", obj["position"], 3)
        self._origin: list[float] = self._object_origin.tolist()
        roll, pitch, yaw = (float(v) for v in obj["orientation"])
        if self.planar and (roll or pitch):
            raise InvalidInput(
                "the PyBullet plant's planar object turns about z only (a planar chain): "
                f"object.orientation must be [0, 0, yaw], got {list(obj['orientation'])!r}"
            )
        self._object_yaw0 = yaw
        self._object_rotation0 = rpy_matrix(roll, pitch, yaw)
        self._free: FreeObject | None = None  # the 3-D object

        urdf = Path(urdf_path) if urdf_path is not None else self.robot.urdf_path
        if urdf is None:
            raise ModelFileError(f"robot {self.robot.name!r} has no URDF file for PyBullet")
        self.urdf_path = urdf
        self._cid = -1
        self._object_file: str | None = None
        self._cid = int(pybullet.connect(pybullet.DIRECT))
        try:
            self._build(urdf)
        except BaseException:
            self.close()
            raise

        nv = self._body.coordinates.nv
        self._q = np.zeros(nv)  # plant coordinates: every moving joint of the URDF
        self._qdot = np.zeros(nv)
        self._object_state = [0.0, 0.0, 0.0]  # x, y, yaw offsets of the chain
        self._object_rate = [0.0, 0.0, 0.0]
        self._time = 0.0
        self._tau = np.zeros(self.robot.nv)
        self._pad: _PadState | None = None
        self._evaluation: _Evaluation | None = None  # of the current state, None when stale
        self._reading: Reading | None = None
        self.faults: PlantFaults | None = None
        """Injected faults (None: none). A tip whose contact :meth:`PlantFaults.lost` names
        has no pad force (nor friction); a missing reading (NaN from
        :meth:`PlantFaults.sense`) is NaN in :meth:`sense` (stage 2 then switches that
        tip's force feedback off for the step) and the measurement keeps the tip's last
        reading; each such step is counted in :attr:`fault_counts`."""
        self.torque_limit = math.inf
        """Saturation of the motor torques :meth:`step` is given (N m, each joint); every step that
        saturates a joint is counted in :attr:`fault_counts` (``"torque_saturated"``)."""
        self.fault_counts: dict[str, int] = {"sensor_dropout": 0, "torque_saturated": 0}
        """Physics steps in which a reading was missing / a torque saturated."""
        self._readings = [0.0] * n_tips  # the last reading of every tip (N)
        # the scenario's start_q is approximate (the controller solves the exact contact
        # start, where the caller resets the plant): a pad pressed in there is not checked
        self._checking = q0 is not None
        try:
            self.reset(self.scenario.start_q if q0 is None else q0)
        finally:
            self._checking = True

    # ------------------------------------------------------------------------------ set-up

    def _build(self, urdf: Path) -> None:
        p, cid = self._p, self._cid
        p.setGravity(*_GRAVITY, physicsClientId=cid)
        p.setTimeStep(self.time_step, physicsClientId=cid)
        body = load_bullet_robot(p, cid, self.robot, urdf, _urdf_flags(p), **self._springs_options)
        self._body: BulletRobot = body
        """The robot in PyBullet: its plant model, coordinates, locks and couplings."""
        self._robot_id = body.body
        self._joints = body.joints  # PyBullet joint of each plant coordinate
        model = body.model
        self._model = model
        self._data = model.createData()  # the plant's own: kinematics, M, c
        self._frame_ids = (
            [self.robot.frame_id(t) for t in self.fingertips]
            if model is self.robot.model
            else [_frame_id(model, t) for t in self.fingertips]
        )
        self._tip_links = [body.links[t] for t in self.fingertips if t in body.links]
        self._pad_offsets = pad_offsets(self.robot, self.fingertips)
        _disable_motors_and_damping(p, cid, self._robot_id, self._joints)

        if self.planar:
            self._object_file = _write_object_urdf(
                self.scenario["object"],
                self._object_mass,
                self._object_yaw0,
                fixed=self.fixed_object,
            )
            try:
                self._object_id = int(
                    p.loadURDF(
                        self._object_file,
                        basePosition=self._object_origin.tolist(),
                        useFixedBase=True,
                        flags=_urdf_flags(p),
                        physicsClientId=cid,
                    )
                )
            except p.error as exc:  # pragma: no cover - generated file
                raise ModelFileError(f"PyBullet cannot load the object description: {exc}") from exc
            n_obj = p.getNumJoints(self._object_id, physicsClientId=cid)
            self._object_joints = [
                j
                for j in range(n_obj)
                if p.getJointInfo(self._object_id, j, physicsClientId=cid)[2] != p.JOINT_FIXED
            ]
            _disable_motors_and_damping(p, cid, self._object_id, self._object_joints)
            n_chain = len(self._object_joints)
        else:
            self._free = FreeObject(
                p, cid, self.surface, self._object_mass, self._object_rotation0,
                self._object_origin, fixed=self.fixed_object,
            )  # fmt: skip
            self._object_id = self._free.body
            self._object_joints = []
            n_obj = 0
            n_chain = self._free.dofs
        # the URDF's joint damping, which PyBullet applies itself (-d qdot in each step)
        self._joint_damping = body.joint_damping
        nv = body.coordinates.nv
        self._stiff = (
            StiffForceJacobians(nv, n_chain, self._joint_damping)
            if self.integration == "implicit"
            else None
        )
        self._mass = np.zeros((nv + n_chain, nv + n_chain))  # robot, object: no coupling
        if n_chain and self.planar:  # constant: the body's centre of mass is on the yaw axis
            chain = [0.0] * n_chain
            self._mass[nv:, nv:] = p.calculateMassMatrix(
                self._object_id, chain, physicsClientId=cid
            )
        self._bias = np.zeros(nv + n_chain)  # c(q, v); the planar chain's is zero
        self._lower = np.tri(nv, k=-1, dtype=bool)
        # The pads are ours: no PyBullet contact between the object and a contact tip's link
        # nor the link that carries it (its distal link, whose pad side the pad stands for);
        # every other link, the other fingers' distal links included, keeps its rigid contact.
        self.pad_links = self._pad_links(body)
        """PyBullet links without rigid contact with the object (the pads' and their carriers')."""
        for tip_link in self.pad_links:
            for obj_link in range(-1, n_obj):
                p.setCollisionFilterPair(
                    self._robot_id, self._object_id, tip_link, obj_link, 0, physicsClientId=cid
                )

    def _pad_links(self, body: Any) -> tuple[int, ...]:
        """The links whose rigid contact with the object is off (constructor's docstring)."""
        p, cid, robot_id = self._p, self._cid, self._robot_id
        carriers = self.fingertips if self._distal_link_contacts else self.robot.fingertips
        links = set(self._tip_links)
        for tip in carriers:
            link = body.links.get(tip, -1)
            # a tip link with a collision shape of its own is the pad (the planar robot's
            # spheres; its parent is a finger link like the others), else its parent carries it
            if link >= 0 and not p.getCollisionShapeData(robot_id, link, physicsClientId=cid):
                links.add(int(p.getJointInfo(robot_id, link, physicsClientId=cid)[16]))
        return tuple(sorted(links))

    def close(self) -> None:
        """Disconnect from PyBullet and delete the generated object file (idempotent)."""
        if self._cid >= 0:
            try:
                self._p.disconnect(physicsClientId=self._cid)
            except self._p.error:  # pragma: no cover - already gone
                pass
            self._cid = -1
        if self._object_file is not None:
            try:
                os.unlink(self._object_file)
            except OSError:  # pragma: no cover
                pass
            self._object_file = None

    def __enter__(self) -> BulletPlant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass

    @property
    def force_bias(self) -> FloatArray:
        """Bias of the force sensors (N), one per fingertip (a copy)."""
        return np.array(self._force_bias)

    @force_bias.setter
    def force_bias(self, value: float | Sequence[float]) -> None:
        """One value for every fingertip, or one per fingertip.

        Raises:
            InvalidInput: for a wrong length or a non-finite value.
        """
        self._force_bias: list[float] = _per_tip("force_bias", value, len(self.fingertips)).tolist()

    # ------------------------------------------------------------------------------- state

    def reset(
        self,
        q: ArrayLike,
        qdot: ArrayLike | None = None,
        time: float = 0.0,
    ) -> Measurement:
        """Put the robot at ``q`` (at rest unless ``qdot``), the object at its start pose.

        Also resets :attr:`stage2` (its integrators; ``q_d`` from ``q``). Returns the
        measurement there.

        Raises:
            InvalidInput: for a wrong shape or a non-finite value.
            SimulationDiverged: if a pad starts compressed beyond its rest length.
        """
        p, cid = self._p, self._require()
        q_arr = as_vector("q", q, self.robot.nq)
        v_arr = np.zeros(self.robot.nv) if qdot is None else as_vector("qdot", qdot, self.robot.nv)
        # the plant's coordinates: coupled joints on their curves, locked ones at their values
        q_plant, v_plant = self._body.configuration(q_arr), self._body.velocity(v_arr)
        for k, joint in enumerate(self._joints):
            p.resetJointState(
                self._robot_id, joint, float(q_plant[k]), float(v_plant[k]), physicsClientId=cid
            )
        for joint in self._object_joints:
            p.resetJointState(self._object_id, joint, 0.0, 0.0, physicsClientId=cid)
        if self._free is not None:
            self._free.reset()
        self._anchors[:] = np.nan
        self._state_anchors[:] = np.nan
        self.stage2.reset(q_arr)
        self._time = float(time)
        self._tau = np.zeros(self.robot.nv)
        self._evaluation = None
        self._read_state()
        self._evaluate()
        self.sense()
        return self.measure()

    @property
    def time(self) -> float:
        """Plant time (s)."""
        return self._time

    @property
    def contacts(self) -> list[PadContact]:
        """The pad states after the last substep, in fingertip order."""
        pad = self._pad
        if pad is None:
            return []
        return [
            PadContact(
                tip,
                float(pad.gap[k]),
                float(pad.compression[k]),
                float(pad.compression_rate[k]),
                np.array(pad.normal[k], dtype=float),
                np.array(pad.point[k], dtype=float),
                float(pad.normal_force[k]),
                np.array(pad.friction[k], dtype=float),
                bool(pad.touching[k]),
            )
            for k, tip in enumerate(self.fingertips)
        ]

    @property
    def torques(self) -> FloatArray:
        """Motor torques of the last :meth:`step` (nv,) (N m), after the saturation.

        Excluded: the pad forces and the implicit step's correction, which the plant adds
        before handing the torques to PyBullet.
        """
        return self._tau.copy()

    @property
    def controller(self) -> ParallelForceController:
        """The eq. 13 law of :attr:`stage2` (``stage2.force``)."""
        return self.stage2.force

    @property
    def planner(self) -> GraspForcePlanner | FrictionGraspForcePlanner | None:
        """The grasp force planner of :attr:`stage2` (None: none)."""
        return self.stage2.planner

    @property
    def planned_forces(self) -> FloatArray:
        """Desired forces of :attr:`stage2`'s last tick (the planner's, else the command's)."""
        return self.stage2.planned_forces

    @property
    def needs_derivatives(self) -> bool:
        """Whether :meth:`step` uses stage 2's derivatives (the implicit integration)."""
        return self._stiff is not None

    @property
    def reading(self) -> Reading:
        """The last :meth:`sense` result (the reset's, or that of the last tick's end)."""
        assert self._reading is not None  # reset in __init__ senses
        return self._reading

    def object_pose(self) -> tuple[FloatArray, float]:
        """The simulated object pose: position (3,) (m) and yaw (rad).

        The yaw of a 3-D object is that of its x axis, ``atan2(R_yx, R_xx)``
        (:meth:`object_transform` has its whole orientation).
        """
        if self._free is not None:
            R = self._free.rotation
            return self._free.position.copy(), math.atan2(R[1, 0], R[0, 0])
        x, y, yaw = self._object_state
        return self._object_origin + np.array([x, y, 0.0]), self._object_yaw0 + float(yaw)

    def object_transform(self) -> tuple[FloatArray, FloatArray]:
        """The simulated object pose ``(R, p)``: rotation (3, 3) and position (3,) (m)."""
        if self._free is not None:
            return self._free.rotation.copy(), self._free.position.copy()
        position, yaw = self.object_pose()
        return rpy_matrix(0.0, 0.0, yaw), position

    @property
    def coupling_errors(self) -> dict[str, float]:
        """How far each coupled or locked joint is from its coupling or lock (rad)."""
        springs = self._body.springs
        if springs is None:
            return {}
        return dict(zip(springs.names, springs.errors(self._q).tolist()))

    @property
    def plant_configuration(self) -> FloatArray:
        """Every moving joint of the URDF (:attr:`plant_joint_names` order), a copy."""
        return self._q.copy()

    @property
    def plant_joint_names(self) -> tuple[str, ...]:
        """The plant's coordinates: every moving joint of the URDF PyBullet simulates."""
        return self._body.coordinates.names

    def measure(self) -> Measurement:
        """Measured joints (the controller's coordinates), sensed forces and the object pose.

        With a grasp force planner, also the forces stage 2 was given (its plan).
        """
        coordinates = self._body.coordinates
        if self._free is not None:
            position = self._free.position.copy()
            quaternion = quaternion_from_matrix(self._free.rotation)
        else:
            position, yaw = self.object_pose()
            quaternion = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
        planned = self.stage2.planner is not None  # its forces replace the command's
        return Measurement(
            self._time,
            coordinates.reduce(self._q).copy(),
            coordinates.reduce(self._qdot).copy(),
            np.array(self._readings),
            position,
            quaternion,
            self.stage2.planned_forces.copy() if planned else None,
        )

    def set_friction(self, friction: ArrayLike) -> None:
        """Pad Coulomb coefficients, one value or one per fingertip."""
        values = _per_tip("friction", friction, len(self.fingertips))
        if (values < 0).any():
            raise InvalidInput(f"friction must be >= 0, got {values.tolist()}")
        self.pads = replace(self.pads, friction=tuple(float(x) for x in values))
        self._friction = values.copy()

    def sync(self, controller: Any) -> None:
        """Follow the controller's grasp (:func:`wbqp.simulate` calls it before each tick).

        A fixed active contact is *holding*: it gets ``friction_holding`` (when given) and
        every other tip ``friction_sliding``; :attr:`stage2` is synced too (its planner
        chooses the holding tips' desired forces).
        """
        self.stage2.sync(controller)
        if self._friction_by_type is not None:
            hold, slide = self._friction_by_type
            friction = [hold if h else slide for h in self.stage2._holding.tolist()]
            if tuple(friction) != self.pads.friction:  # else the pads stay as they are
                self.set_friction(friction)

    # ----------------------------------------------------------------------------- stepping

    def apply(self, command: References, stage2: Stage2Controller | None = None) -> None:
        """Run stage 2 on the command's references for one tick (``substeps`` steps).

        A convenience for scripts: :func:`~wbqp.control.stage2.run_tick` of ``stage2``
        (default :attr:`stage2`) on this plant, as :func:`~wbqp.simulate` runs it. Stage
        2's ``q_d`` moves linearly over the tick's steps from the last command's (or the
        reset's) to this one's, as stage 1's Euler step does; ``qdot_d`` and ``f_d`` hold.

        Args:
            command: A stage-1 :class:`~wbqp.control.clik.Command` (or anything with ``q``,
                ``qdot`` and ``forces``).
            stage2: The stage 2 to run (default :attr:`stage2`).

        Raises:
            InvalidInput: if the references have the wrong shape or a non-finite value.
            SimulationDiverged: if the state becomes non-finite or a pad is compressed
                beyond its rest length; the plant keeps the state of the failing substep.
        """
        from ..control.stage2 import run_tick

        self._require()
        run_tick(self.stage2 if stage2 is None else stage2, self, command)

    def sense(self) -> Reading:
        """What the sensors read at the current state (also kept as :attr:`reading`).

        The joint states, each pad's normal force with the sensor bias, noise and injected
        faults (NaN: a missing reading; :meth:`measure` keeps the tip's last reading), and
        the contact normals, points, which pads touch and the object pose (from the pad
        model), as stage 2 and its grasp force planner use them.
        """
        self._require()
        pad = self._current().pad
        position, yaw = self.object_pose()
        coordinates = self._body.coordinates
        rotation = None if self._free is None else self._free.rotation.copy()
        self._reading = Reading(
            self._time, coordinates.reduce(self._q), coordinates.reduce(self._qdot),
            self._sense(pad), pad.normal, pad.point, pad.touching, position, yaw, rotation,
        )  # fmt: skip
        return self._reading

    def step(
        self,
        tau: ArrayLike,
        dtau_dq: FloatArray | None = None,
        dtau_dv: FloatArray | None = None,
        dtau_dforce: FloatArray | None = None,
    ) -> None:
        """One physics step (``time_step``) with the motor torques ``tau`` held over it.

        The torques are saturated at :attr:`torque_limit`; the plant adds the pad forces
        and the springs of the locked and coupled joints (:mod:`wbqp.plants.bullet_robot`).
        ``tau`` and the derivatives are in the controller's coordinates (the robot's
        actuated joints); on a robot with couplings or locks they act on those joints of the
        plant. With ``integration="implicit"`` the step is linearly implicit in the stiff forces
        (:mod:`wbqp.plants.implicit`): the pads' and, when given, the torque law's
        (:meth:`~wbqp.control.stage2.Stage2Controller.derivatives`: ``dtau/dq``,
        ``dtau/dv`` at fixed sensed forces and ``dtau/df_m``, chained here through the
        pads' ``df_m/dq``, ``df_m/dv``).

        Args:
            tau: Motor torques (nv,) (N m).
            dtau_dq: ``dtau/dq`` (nv, nv) of the torque law, or None.
            dtau_dv: ``dtau/dv`` (nv, nv), or None.
            dtau_dforce: ``dtau/df_m`` (nv, N) on the sensed normal forces, or None.

        Raises:
            InvalidInput: for torques of the wrong shape.
            SimulationDiverged: if the state becomes non-finite or a pad is compressed
                beyond its rest length; the plant keeps the state of the failed step.
        """
        p, cid = self._p, self._require()
        tau_arr = np.asarray(tau, dtype=float)
        if tau_arr.shape != (self.robot.nv,):
            raise InvalidInput(f"tau must have shape ({self.robot.nv},), got {tau_arr.shape}")
        if self.torque_limit < math.inf and np.abs(tau_arr).max() > self.torque_limit:
            tau_arr = np.clip(tau_arr, -self.torque_limit, self.torque_limit)
            self.fault_counts["torque_saturated"] += 1
        self._tau = tau_arr
        evaluation = self._current()
        torque_mode, h = p.TORQUE_CONTROL, self.time_step
        robot_force, object_force = self._pad_generalized_forces(
            evaluation.pad, evaluation.jacobians
        )
        coordinates, springs = self._body.coordinates, self._body.springs
        total = coordinates.expand(tau_arr) + robot_force
        if springs is not None:
            total += springs.torques(self._q, self._qdot)
        if self._stiff is not None:
            if not coordinates.identity:
                dtau_dq = coordinates.expand_square(dtau_dq)
                dtau_dv = coordinates.expand_square(dtau_dv)
                dtau_dforce = coordinates.expand_rows(dtau_dforce)
            total, object_force = self._implicit(
                total, object_force, evaluation, h, dtau_dq, dtau_dv, dtau_dforce
            )
        p.setJointMotorControlArray(
            self._robot_id, self._joints, torque_mode, forces=total.tolist(), physicsClientId=cid
        )
        if self._object_joints:
            p.setJointMotorControlArray(
                self._object_id, self._object_joints, torque_mode, forces=object_force,
                physicsClientId=cid,
            )  # fmt: skip
        elif self._free is not None:
            self._free.apply(np.asarray(object_force, dtype=float))
        p.stepSimulation(physicsClientId=cid)
        self._time += h
        self._evaluation = None
        self._read_state()
        self._evaluate()

    # ----------------------------------------------------------------------------- internals

    def _implicit(
        self,
        robot_force: FloatArray,
        object_force: list[float],
        evaluation: _Evaluation,
        h: float,
        dtau_dq: FloatArray | None,
        dtau_dv: FloatArray | None,
        dtau_dforce: FloatArray | None,
    ) -> tuple[FloatArray, list[float]]:
        """The step's generalized forces made linearly implicit in the stiff forces.

        See :func:`~wbqp.plants.implicit.implicit_torques`; ``M(q)`` and ``c(q, v)`` from
        the plant's own Pinocchio model, the free object's from its Newton-Euler equations
        (:class:`~wbqp.plants.bullet_object.FreeObject`); the springs of the locked and
        coupled joints are stiff forces too.
        """
        stiff = self._stiff
        assert stiff is not None
        model, data, nv = self._model, self._data, self._body.coordinates.nv
        mass = self._mass
        pin.crba(model, data, self._q)
        mass[:nv, :nv] = np.where(self._lower, data.M.T, data.M)  # crba fills the upper half
        K, D = self._stiff_jacobians(evaluation, dtau_dq, dtau_dv, dtau_dforce)
        bias = self._bias  # c(q, v) and the joint damping: what PyBullet adds to the torques
        bias[:nv] = pin.nonLinearEffects(model, data, self._q, self._qdot)
        bias[:nv] += self._joint_damping * self._qdot
        n_chain = stiff.object_dofs
        free = self._free
        if free is not None and n_chain:
            mass[nv:, nv:] = free.mass_matrix()
            bias[nv:] = free.bias()
            velocity = np.concatenate([self._qdot, free.twist])
        else:
            velocity = np.concatenate([self._qdot, self._object_rate[:n_chain]])
        forces = np.concatenate([robot_force, object_force[:n_chain]])
        out = implicit_torques(h, mass, bias, forces, K, D, velocity)
        return out[:nv], out[nv:].tolist()

    def _stiff_jacobians(
        self,
        evaluation: _Evaluation,
        dtau_dq: FloatArray | None,
        dtau_dv: FloatArray | None,
        dtau_dforce: FloatArray | None,
    ) -> tuple[FloatArray, FloatArray]:
        """``K = dF/dx`` and ``D = dF/dv`` of the step's stiff forces (plant coordinates).

        The pads and their friction, the torque law's derivatives (plant coordinates) and
        the springs of the locked and coupled joints.
        """
        stiff = self._stiff
        assert stiff is not None
        pad = evaluation.pad
        K, D = stiff(
            evaluation.jacobians,
            self.pads,
            pad.normal,
            pad.normal_force,
            pad.relative_velocity,
            pad.offset,
            pad.gap,
            dtau_dq,
            dtau_dv,
            dtau_dforce,
            elastic=pad.elastic,
        )
        springs, nv = self._body.springs, self._body.coordinates.nv
        if springs is not None:
            K[:nv, :nv] += springs.stiffness
            D[:nv, :nv] += springs.damping
        return K, D

    def _require(self) -> int:
        if self._cid < 0:
            raise InvalidInput("the PyBullet plant is closed")
        return self._cid

    def _read_state(self) -> None:
        p, cid = self._p, self._cid
        states = p.getJointStates(self._robot_id, self._joints, physicsClientId=cid)
        q, qdot = [s[0] for s in states], [s[1] for s in states]
        self._q, self._qdot = np.array(q), np.array(qdot)
        values = q + qdot
        if self._object_joints:
            obj = p.getJointStates(self._object_id, self._object_joints, physicsClientId=cid)
            self._object_state = [s[0] for s in obj]
            self._object_rate = [s[1] for s in obj]
            values += self._object_state
        elif self._free is not None:
            values += self._free.read()
        if not all(map(math.isfinite, values)):
            raise SimulationDiverged(f"non-finite plant state at t = {self._time:.4f} s")
        self._state_anchors = self._anchors.copy()  # the anchors the last step left

    def _evaluate(self) -> _Evaluation:
        """Fingertip kinematics and pads at the state just read, checked; kept until a step."""
        model, data, q = self._model, self._data, self._q
        pin.computeJointJacobians(model, data, q)
        frames = self._frame_ids
        positions = np.array([pin.updateFramePlacement(model, data, f).translation for f in frames])
        jacobians = np.array(
            [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in frames]
        )
        if self._pad_offsets:  # the pads' centres: the profile's pad frames
            shift_to_pads(self._pad_offsets, data, frames, positions, jacobians)
        velocities = jacobians[:, :3, :] @ self._qdot
        position_list = positions.tolist()
        pad = self._pad_contacts(position_list, velocities.tolist())
        if self.faults is not None:
            pad = self._without_contact(pad, self.faults.lost(self._time))
        self._pad = pad
        self._check(pad)
        self._evaluation = _Evaluation(jacobians, position_list, pad, self.pads, self.surface)
        return self._evaluation

    def _current(self) -> _Evaluation:
        """:meth:`_evaluate` of the current state, reused while its pads and surface hold."""
        kept = self._evaluation
        if (
            kept is None
            or kept.surface is not self.surface
            or (kept.pads is not self.pads and kept.pads != self.pads)
        ):
            return self._evaluate()
        return kept

    def _check(self, pad: _PadState) -> None:
        if not self._checking:
            return
        rest = self.pads.rest_length
        for tip, dl in zip(self.fingertips, pad.compression):
            if not dl <= rest:  # NaN counts as beyond
                raise SimulationDiverged(
                    f"pad of {tip} compressed by {dl * 1e3:.2f} mm, beyond its rest length "
                    f"{rest * 1e3:.2f} mm, at t = {self._time:.4f} s"
                )

    def _sense(self, pad: _PadState) -> list[float]:
        """The force readings (N): sensor bias, noise and injected faults.

        A missing reading (an injected dropout) is NaN. :meth:`measure` reports the last
        reading of each tip.
        """
        forces = [f + b for f, b in zip(pad.normal_force, self._force_bias)]
        if self.force_noise > 0.0:
            noise = self._rng.normal(0.0, self.force_noise, len(forces)).tolist()
            forces = [f + x for f, x in zip(forces, noise)]
        if self.faults is not None:
            readings = self.faults.sense(self._time, forces)
            missing = ~np.isfinite(readings)
            if missing.any():
                self.fault_counts["sensor_dropout"] += 1
                self._readings = np.where(missing, self._readings, readings).tolist()
                return np.where(missing, math.nan, readings).tolist()
            forces = readings.tolist()
        self._readings = forces
        return forces

    def _without_contact(self, pad: _PadState, lost: Sequence[int]) -> _PadState:
        """``pad`` with the tips ``lost`` off the surface: no compression, force or friction."""
        if not lost:
            return pad
        gap, dl, dl_dot = list(pad.gap), list(pad.compression), list(pad.compression_rate)
        f_n, touching = list(pad.normal_force), list(pad.touching)
        friction = [tuple(f) for f in pad.friction]
        rest = self.pads.rest_length
        for k in lost:
            gap[k], dl[k], dl_dot[k] = max(gap[k], rest), min(dl[k], 0.0), 0.0
            f_n[k], touching[k], friction[k] = 0.0, False, (0.0, 0.0, 0.0)
        elastic = pad.elastic
        if elastic is not None:
            off = np.zeros(len(touching), dtype=bool)
            off[list(lost)] = True
            self._anchors[off] = np.nan
            elastic = elastic._replace(stick=elastic.stick & ~off, slip=elastic.slip & ~off)
        return replace(
            pad, gap=gap, compression=dl, compression_rate=dl_dot, normal_force=f_n,
            friction=friction, touching=touching, elastic=elastic,
        )  # fmt: skip

    def _pad_contacts(
        self, positions: list[list[float]], velocities: list[list[float]]
    ) -> _PadState:
        """Evaluate every pad against the object surface (world frame, all tips at once)."""
        if isinstance(self.surface, RoundedRectangle):
            return self._pad_contacts_planar(positions, velocities)
        pads = self.pads
        free = self._free
        if free is not None:
            R, origin = free.rotation, free.position
            linear, angular = free.velocity, free.angular_velocity
        else:  # the planar chain (a surface seen through its chart alone)
            origin, yaw = self.object_pose()
            R = rpy_matrix(0.0, 0.0, yaw)
            vx, vy, wz = self._object_rate
            linear, angular = np.array([vx, vy, 0.0]), np.array([0.0, 0.0, wz])
        offset = np.array(positions) - origin
        local = offset @ R  # pad centres in the object frame
        gap, n_local, c_local = nearest_points(self.surface, local)
        normal = n_local @ R.T
        point = origin + c_local @ R.T
        # tip velocity minus the object's material velocity there, v + omega x r
        relative = np.array(velocities) - linear - cross_rows(angular, offset)
        normal_rate = np.einsum("ij,ij->i", normal, relative)
        dl = pads.rest_length - gap
        dl_dot = -normal_rate
        touching = dl > 0.0
        f_n = np.where(touching, np.maximum(0.0, pads.stiffness * dl + pads.damping * dl_dot), 0.0)
        friction = np.zeros_like(relative)
        mu = self._friction
        tangential = relative - normal_rate[:, None] * normal
        elastic = None
        if self.friction_model == "elastic":
            friction, elastic = self._elastic_friction(R, local, normal, tangential, f_n, mu)
        elif mu.any():
            speed = np.sqrt(np.einsum("ij,ij->i", tangential, tangential))
            safe = np.where(speed > 1e-12, speed, 1.0)
            scale = mu * f_n * np.tanh(speed / pads.friction_velocity) / safe
            friction = -np.where(speed > 1e-12, scale, 0.0)[:, None] * tangential
        return _PadState(
            gap.tolist(), dl.tolist(), dl_dot.tolist(), normal.tolist(), point.tolist(),
            f_n.tolist(), friction.tolist(), touching.tolist(), relative.tolist(),
            offset.tolist(), elastic,
        )  # fmt: skip

    def _elastic_friction(
        self,
        R: FloatArray,
        local: FloatArray,
        normal: FloatArray,
        tangential: FloatArray,
        f_n: FloatArray,
        mu: FloatArray,
    ) -> tuple[FloatArray, ElasticFriction]:
        """Stick-slip friction of every pad (``friction_model="elastic"``; see the class).

        A touching pad sticks to the point of the object where it touched (its anchor: the
        pad centre then, in the object frame): the tangential stretch ``delta = P R (x - a)``
        (``x`` the pad centre now, object frame; ``P = I - n n^T``) pulls it back with the
        trial force
        ``f = -k delta - d v_t`` (the pads' stiffness and damping, ``v_t`` the tangential
        relative velocity). Within the cone, ``|f| <= mu f_n``, that is the friction;
        beyond it the pad slips, the friction is ``mu f_n f / |f|`` and the anchor moves so
        that the spring alone holds it (``-k delta = f``). A pad that stops touching forgets
        its anchor. Starts from the anchors of the state's reading, so a second evaluation
        of the same state (new pads after :meth:`sync`) gives the same friction; the anchors
        it ends with are the next step's.
        """
        pads = self.pads
        k_t, d_t = pads.stiffness, pads.damping
        anchors = self._anchors = self._state_anchors.copy()
        on = (f_n > 0.0) & (mu > 0.0)
        fresh = on & np.isnan(anchors[:, 0])
        anchors[fresh] = local[fresh]
        anchors[~on] = np.nan
        stretch = np.where(on[:, None], (local - np.where(on[:, None], anchors, 0.0)) @ R.T, 0.0)
        stretch -= np.einsum("ij,ij->i", stretch, normal)[:, None] * normal
        trial = -k_t * stretch - d_t * tangential
        size = np.sqrt(np.einsum("ij,ij->i", trial, trial))
        limit = mu * f_n
        slip = on & (size > limit)
        scale = np.where(slip, limit / np.where(size > 0.0, size, 1.0), 1.0)
        friction = np.where(on[:, None], trial * scale[:, None], 0.0)
        if slip.any():  # the anchor follows: the spring holds the friction alone
            held = friction[slip] / -k_t  # the stretch that gives it, world frame
            anchors[slip] = local[slip] - held @ R
        direction = np.where(slip[:, None], trial / np.where(size > 0.0, size, 1.0)[:, None], 0.0)
        return friction, ElasticFriction(k_t, d_t, on & ~slip, slip, np.where(slip, scale, 0.0),
                                         direction)  # fmt: skip

    def _pad_contacts_planar(
        self, positions: list[list[float]], velocities: list[list[float]]
    ) -> _PadState:
        """:meth:`_pad_contacts` for a rounded rectangle, in scalar arithmetic (4 tips: faster)."""
        pads = self.pads
        surface = self.surface
        assert isinstance(surface, RoundedRectangle)
        nearest = surface.nearest_in_plane
        half_h = surface.height / 2
        rest, k_pad, d_pad, v_eps = (
            pads.rest_length, pads.stiffness, pads.damping, pads.friction_velocity
        )  # fmt: skip
        friction = pads.friction
        x0, y0, yaw = self._object_state
        yaw = self._object_yaw0 + yaw
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy, oz = self._origin[0] + x0, self._origin[1] + y0, self._origin[2]
        vx, vy, wz = self._object_rate
        gaps, dls, rates, forces, touch = [], [], [], [], []
        normals, points, frictions, relatives, offsets = [], [], [], [], []
        for p, v, mu in zip(positions, velocities, friction):
            dx, dy = p[0] - ox, p[1] - oy
            x, y = c * dx + s * dy, -s * dx + c * dy  # object frame
            gap, nx, ny = nearest(x, y)
            px, py = x - gap * nx, y - gap * ny
            pz = min(max(p[2] - oz, -half_h), half_h)
            wnx, wny = c * nx - s * ny, s * nx + c * ny  # world normal
            rx, ry, rz = v[0] - (vx - wz * dy), v[1] - (vy + wz * dx), v[2]
            normal_rate = wnx * rx + wny * ry
            dl = rest - gap
            touching = dl > 0.0
            f_n = max(0.0, k_pad * dl - d_pad * normal_rate) if touching else 0.0
            fx = fy = fz = 0.0
            if touching and mu > 0.0 and f_n > 0.0:
                tx, ty, tz = rx - normal_rate * wnx, ry - normal_rate * wny, rz
                speed = math.sqrt(tx * tx + ty * ty + tz * tz)
                if speed > 1e-12:
                    scale = -mu * f_n * math.tanh(speed / v_eps) / speed
                    fx, fy, fz = scale * tx, scale * ty, scale * tz
            gaps.append(gap)
            dls.append(dl)
            rates.append(-normal_rate)
            forces.append(f_n)
            touch.append(touching)
            normals.append((wnx, wny, 0.0))
            points.append((ox + c * px - s * py, oy + s * px + c * py, oz + pz))
            frictions.append((fx, fy, fz))
            relatives.append((rx, ry, rz))
            offsets.append((dx, dy, p[2] - oz))
        return _PadState(
            gaps, dls, rates, normals, points, forces, frictions, touch, relatives, offsets
        )

    def _pad_generalized_forces(
        self, pad: _PadState, jacobians: FloatArray
    ) -> tuple[FloatArray, list[float]]:
        """Generalized forces of the pad forces on the robot (nv,) and the object (3 or 6,).

        On each fingertip the force ``f_n n + f_t`` and the moment of the friction about the
        pad centre (friction acts at the surface point, ``-gap n`` from the centre); on the
        object the opposite force at the surface point: on the planar chain's (x, y, yaw),
        on a free object the wrench ``[f; m]`` about its centre of mass (world frame). Per
        tip on Python floats (planar), then one product with the stacked twist Jacobians.
        """
        if self._free is not None:
            return self._pad_wrenches_3d(pad, jacobians)
        x, y, _ = self._object_state
        ox, oy = self._origin[0] + x, self._origin[1] + y
        wrenches: list[float] = []  # [force; moment] on every fingertip, (6 N,)
        fx_sum = fy_sum = mz_sum = 0.0
        for f_n, gap, (nx, ny, nz), (tx, ty, tz), (px, py, _) in zip(
            pad.normal_force, pad.gap, pad.normal, pad.friction, pad.point
        ):
            fx, fy, fz = f_n * nx + tx, f_n * ny + ty, f_n * nz + tz
            ax, ay, az = -gap * nx, -gap * ny, -gap * nz
            wrenches += (fx, fy, fz, ay * tz - az * ty, az * tx - ax * tz, ax * ty - ay * tx)
            fx_sum += fx
            fy_sum += fy
            mz_sum += (px - ox) * fy - (py - oy) * fx
        robot_force = np.array(wrenches) @ jacobians.reshape(-1, jacobians.shape[-1])
        return robot_force, [-fx_sum, -fy_sum, -mz_sum]

    def _pad_wrenches_3d(
        self, pad: _PadState, jacobians: FloatArray
    ) -> tuple[FloatArray, list[float]]:
        """:meth:`_pad_generalized_forces` on a free object, in array arithmetic."""
        free = self._free
        assert free is not None
        normal = np.asarray(pad.normal, dtype=float)
        friction = np.asarray(pad.friction, dtype=float)
        force = np.asarray(pad.normal_force, dtype=float)[:, None] * normal + friction
        arm = -np.asarray(pad.gap, dtype=float)[:, None] * normal  # pad centre -> surface
        wrenches = np.concatenate([force, cross_rows(arm, friction)], axis=1)
        robot_force = wrenches.reshape(-1) @ jacobians.reshape(-1, jacobians.shape[-1])
        lever = np.asarray(pad.point, dtype=float) - free.position
        on_object = np.concatenate([-force.sum(axis=0), -cross_rows(lever, force).sum(axis=0)])
        return robot_force, on_object.tolist()


@dataclass(frozen=True)
class _PadState:
    """All pads at once: lists over the fingertips (vectors as x, y, z); see :class:`PadContact`."""

    gap: list[float]
    compression: list[float]
    compression_rate: list[float]
    normal: Sequence[Sequence[float]]
    point: Sequence[Sequence[float]]
    normal_force: list[float]
    friction: Sequence[Sequence[float]]
    touching: list[bool]
    relative_velocity: Sequence[Sequence[float]]  # tip minus object material velocity there
    offset: Sequence[Sequence[float]]  # pad centre minus the object origin
    elastic: ElasticFriction | None = None  # the stick-slip state (friction_model "elastic")


class _Evaluation(NamedTuple):
    """Fingertip kinematics and pads at the plant's current state, and what they assumed."""

    jacobians: FloatArray  # fingertip twist Jacobians (N, 6, nv), LOCAL_WORLD_ALIGNED
    positions: list[list[float]]  # fingertip positions
    pad: _PadState
    pads: PadModel
    surface: Surface


# ---------------------------------------------------------------------------------- helpers


def _per_tip(name: str, value: ArrayLike, n: int) -> FloatArray:
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full(n, float(array))
    array = as_vector(name, array, n)
    return array


BULLET_SHAPES: tuple[str, ...] = tuple(OBJECT_SHAPES)
"""Object shapes the PyBullet plant simulates: ``rounded_rectangle`` on the planar chain,
every other as a free 6-DOF body (:mod:`wbqp.plants.bullet_object`)."""


def _object_surface(obj: Mapping[str, Any]) -> Surface:
    if obj["shape"] not in BULLET_SHAPES:
        raise InvalidInput(
            f"the PyBullet plant supports {', '.join(BULLET_SHAPES)} objects, got {obj!r}"
        )
    return object_surface(obj)


def _frame_id(model: pin.Model, name: str) -> int:
    """A frame's index in ``model`` (Pinocchio returns ``nframes`` for an unknown name)."""
    index = int(model.getFrameId(name))
    if index >= int(model.nframes):
        raise ModelFileError(f"the plant's model has no frame {name!r}")
    return index


def _disable_motors_and_damping(p: Any, cid: int, body: int, joints: list[int]) -> None:
    """Turn off the default velocity motors and Bullet's artificial link damping."""
    if joints:
        p.setJointMotorControlArray(
            body, joints, p.VELOCITY_CONTROL, forces=[0.0] * len(joints), physicsClientId=cid
        )
    for link in [-1, *range(p.getNumJoints(body, physicsClientId=cid))]:
        p.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)


def _write_object_urdf(obj: Mapping[str, Any], mass: float, yaw: float, *, fixed: bool) -> str:
    """Write the object's URDF to a temporary file (PyBullet loads files only); its path.

    Planar: a fixed root, prismatic x, prismatic y, continuous z, then the body (the yaw
    offset in the last joint's origin, so the chain's coordinates are world x, y and the yaw
    change). Fixed: the body welded to the root.
    """
    a, b, r, h = (float(obj[k]) for k in ("flat_half_x", "flat_half_y", "radius", "height"))
    sx, sy = 2 * (a + r), 2 * (b + r)
    ixx, iyy, izz = (
        mass / 12 * (sy**2 + h**2),
        mass / 12 * (sx**2 + h**2),
        mass / 12 * (sx**2 + sy**2),
    )
    shapes = [
        f'<origin xyz="0 0 0"/><geometry><box size="{2 * a} {sy} {h}"/></geometry>',
        f'<origin xyz="0 0 0"/><geometry><box size="{sx} {2 * b} {h}"/></geometry>',
    ]
    for cx in (-a, a):
        for cy in (-b, b):
            shapes.append(
                f'<origin xyz="{cx} {cy} 0"/>'
                f'<geometry><cylinder radius="{r}" length="{h}"/></geometry>'
            )
    collisions = "".join(f"<collision>{s}</collision>" for s in shapes)
    visuals = "".join(f"<visual>{s}</visual>" for s in shapes)
    body = (
        f'<link name="body"><inertial><origin xyz="0 0 0"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>'
        f"{visuals}{collisions}</link>"
    )
    small = (
        f'<inertial><origin xyz="0 0 0"/><mass value="{_CHAIN_MASS}"/><inertia '
        f'ixx="{_CHAIN_INERTIA}" ixy="0" ixz="0" iyy="{_CHAIN_INERTIA}" iyz="0" '
        f'izz="{_CHAIN_INERTIA}"/></inertial>'
    )
    root = f'<link name="root">{small}</link>'
    if fixed:
        joints = (
            f'<joint name="weld" type="fixed"><parent link="root"/><child link="body"/>'
            f'<origin xyz="0 0 0" rpy="0 0 {yaw}"/></joint>'
        )
        links = root + body
    else:
        links = root + f'<link name="slide_x">{small}</link><link name="slide_y">{small}</link>'
        links += body
        limit = '<limit lower="-10" upper="10" effort="1000" velocity="100"/>'
        joints = (
            f'<joint name="x" type="prismatic"><parent link="root"/><child link="slide_x"/>'
            f'<axis xyz="1 0 0"/>{limit}</joint>'
            f'<joint name="y" type="prismatic"><parent link="slide_x"/><child link="slide_y"/>'
            f'<axis xyz="0 1 0"/>{limit}</joint>'
            f'<joint name="yaw" type="continuous"><parent link="slide_y"/><child link="body"/>'
            f'<origin xyz="0 0 0" rpy="0 0 {yaw}"/><axis xyz="0 0 1"/></joint>'
        )
    text = f'<?xml version="1.0"?><robot name="object">{links}{joints}</robot>\n'
    handle, path = tempfile.mkstemp(prefix="wbqp_object_", suffix=".urdf")
    with os.fdopen(handle, "w") as stream:
        stream.write(text)
    return path
