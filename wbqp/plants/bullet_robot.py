"""The robot in PyBullet: loading, its dynamics model, locked and coupled joints as springs.

:func:`load_bullet_robot` loads a :class:`~wbqp.model.robot.Robot`'s URDF into a PyBullet
client with a fixed base and returns a :class:`BulletRobot`: the body, the PyBullet joint of
each *plant coordinate* (every moving joint of the URDF, in the order of the plant's own
Pinocchio model), the links by name, and what was done to make PyBullet simulate what the
controller's model describes:

* **Frames without inertia.** A URDF link without ``<inertial>`` (Alex's ten ``*_anchor``
  fingertip frames) is massless for Pinocchio, but PyBullet gives it 1 kg and a unit
  inertia (Alex weighs 53.6 kg instead of 47.7, and torque control diverges). Each such
  link gets :data:`NEGLIGIBLE_MASS` and :data:`NEGLIGIBLE_INERTIA` at load time
  (``changeDynamics``; :attr:`BulletRobot.massless_links`).
* **The plant's dynamics model.** PyBullet zeroes a rotational inertia it finds
  non-physical (principal moments breaking the triangle inequality: Alex's palms). The
  plant's linearly implicit steps (:mod:`wbqp.plants.implicit`) need the mass matrix
  PyBullet integrates, so :attr:`BulletRobot.model` is a Pinocchio model of what PyBullet
  simulates: the URDF with those inertias zeroed (:attr:`BulletRobot.zeroed_inertias`,
  read back from PyBullet) and the massless links at the negligible mass, every moving
  joint kept. Without any of these (the planar robot) it is the robot's own model.
* **Locked joints** (a profile's ``[locked_joints]``: Alex's neck) stay in PyBullet; a stiff
  spring-damper (:data:`LOCK_STIFFNESS`, :data:`LOCK_DAMPING`) holds each at its value.
* **Joint couplings** ``q_c = r q_d + o`` (Alex's finger linkages) are enforced by the
  linkage's stiffness: a spring-damper on the coupling error ``e = q_c - r q_d - o``
  (:data:`COUPLING_STIFFNESS`, :data:`COUPLING_DAMPING`), torque ``-(k e + d de/dt)`` on
  the coupled joint and ``+r (k e + d de/dt)`` on its driver (the generalized force of the
  energy ``k e^2 / 2``, so a motor torque on the driver reaches the coupled joint as the
  linkage passes it on). Under 0.05 N m on the coupled joint (a 1.5 N pad force on Alex's
  distal link) it leaves 0.5 mrad of error.

Both kinds of spring are linear in the plant coordinates (:class:`JointSprings`), so the
plant integrates them exactly in its linearly implicit step; they are not PyBullet
constraints (whose iterative solution the implicit step could not account for).

:class:`PlantCoordinates` maps between the plant coordinates and the controller's (the
robot's actuated coordinates, :mod:`wbqp.model.coupling`): a controller coordinate is the
plant coordinate of the same joint; stage 2's torques act on the actuated joints only.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .._validate import FloatArray
from ..errors import InvalidInput, ModelFileError

__all__ = [
    "COUPLING_DAMPING",
    "COUPLING_STIFFNESS",
    "LOCK_DAMPING",
    "LOCK_STIFFNESS",
    "NEGLIGIBLE_INERTIA",
    "NEGLIGIBLE_MASS",
    "BulletRobot",
    "JointSprings",
    "PlantCoordinates",
    "load_bullet_robot",
]

NEGLIGIBLE_MASS = 1e-6
"""kg: the mass PyBullet gets for a link without ``<inertial>`` (its default is 1 kg)."""

NEGLIGIBLE_INERTIA = 1e-12
"""kg m^2: each principal moment of such a link."""

LOCK_STIFFNESS = 1.0e4
"""N m/rad: the spring that holds a locked joint at its value (Alex's head: 0.1 mrad)."""

LOCK_DAMPING = 20.0
"""N m s/rad: its damper (about critical on Alex's head)."""

COUPLING_STIFFNESS = 100.0
"""N m/rad: the linkage stiffness that enforces a joint coupling."""

COUPLING_DAMPING = 0.04
"""N m s/rad: its damper (about critical on Alex's distal finger links)."""


@dataclass(frozen=True)
class JointSprings:
    """Linear spring-dampers on the plant coordinates: ``tau = K q + D v + b``.

    Spring ``i`` acts on the combination ``u_i^T q`` with rest value ``o_i``:
    ``tau = -u_i (k_i (u_i^T q - o_i) + d_i u_i^T v)``, so ``K = -sum k_i u_i u_i^T``,
    ``D = -sum d_i u_i u_i^T`` and ``b = sum k_i o_i u_i``.

    Attributes:
        names: One label per spring (the locked or coupled joint).
        directions: The ``u_i`` (m, n).
        rests: The ``o_i`` (m,) (rad).
        stiffness: ``K = dtau/dq`` (n, n), N m/rad.
        damping: ``D = dtau/dv`` (n, n), N m s/rad.
        offset: ``b`` (n,), N m.
    """

    names: tuple[str, ...]
    directions: FloatArray
    rests: FloatArray
    stiffness: FloatArray
    damping: FloatArray
    offset: FloatArray

    @classmethod
    def build(
        cls, n: int, springs: Sequence[tuple[str, FloatArray, float, float, float]]
    ) -> JointSprings:
        """Springs from ``(name, u, rest, k, d)`` entries over ``n`` coordinates."""
        U = np.array([u for _, u, _, _, _ in springs], dtype=float).reshape(-1, n)
        rests = np.array([o for _, _, o, _, _ in springs], dtype=float)
        k = np.array([s[3] for s in springs], dtype=float)
        d = np.array([s[4] for s in springs], dtype=float)
        return cls(
            tuple(s[0] for s in springs), U, rests, -(U.T * k) @ U, -(U.T * d) @ U,
            U.T @ (k * rests),
        )  # fmt: skip

    def torques(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """``K q + D v + b`` (n,), N m."""
        return self.stiffness @ q + self.damping @ v + self.offset

    def errors(self, q: FloatArray) -> FloatArray:
        """Each spring's ``u_i^T q - o_i`` (m,) (rad): how far from its lock or coupling."""
        return self.directions @ q - self.rests


class PlantCoordinates:
    """The plant coordinates (every moving URDF joint) and the controller's.

    Args:
        plant_names: The plant's joints, in plant-coordinate order.
        controller_names: The controller's joints (the robot's ``joint_names``), in order.

    Attributes:
        nv: Number of plant coordinates.
        actuated: For each controller coordinate, its plant coordinate (int array).
        identity: Whether the two coincide (no lock, no coupling: the planar robot).

    Raises:
        ModelFileError: if a controller joint is not a plant joint.
    """

    def __init__(self, plant_names: Sequence[str], controller_names: Sequence[str]):
        index = {name: k for k, name in enumerate(plant_names)}
        missing = [n for n in controller_names if n not in index]
        if missing:
            raise ModelFileError(
                f"the controller's joints {missing} are not moving joints of the URDF "
                f"PyBullet loaded (it has {list(plant_names)})"
            )
        self.names: tuple[str, ...] = tuple(plant_names)
        self.nv = len(plant_names)
        self.actuated = np.array([index[n] for n in controller_names], dtype=np.intp)
        self.identity = list(controller_names) == list(plant_names)

    def reduce(self, x: FloatArray) -> FloatArray:
        """The controller's entries (nv_a,) of a plant vector (``x`` itself if identity)."""
        return x if self.identity else x[self.actuated]

    def expand(self, x: FloatArray) -> FloatArray:
        """A plant vector (nv,) with a controller vector's entries, zero elsewhere."""
        if self.identity:
            return x
        out = np.zeros(self.nv)
        out[self.actuated] = x
        return out

    def expand_square(self, A: FloatArray | None) -> FloatArray | None:
        """``E A E^T`` (nv, nv) of a (nv_a, nv_a) matrix; ``E`` selects the actuated joints."""
        if A is None or self.identity:
            return A
        out = np.zeros((self.nv, self.nv))
        out[np.ix_(self.actuated, self.actuated)] = A
        return out

    def expand_rows(self, B: FloatArray | None) -> FloatArray | None:
        """``E B`` (nv, m) of a (nv_a, m) matrix."""
        if B is None or self.identity:
            return B
        out = np.zeros((self.nv, B.shape[1]))
        out[self.actuated] = B
        return out


@dataclass
class BulletRobot:
    """A robot loaded into PyBullet (:func:`load_bullet_robot`; see the module).

    Attributes:
        body: The PyBullet body id.
        joints: The PyBullet joint index of each plant coordinate.
        links: PyBullet link index of every link of the URDF, by name (-1: the base).
        model: The Pinocchio model of what PyBullet simulates (plant coordinates).
        coordinates: Plant and controller coordinates.
        springs: The locks and couplings as springs (None: none).
        lock_values: The plant configuration's entries of the locked joints, by joint.
        couplings: ``(coupled, driver, ratio, offset)`` plant indices and values.
        massless_links: Links given :data:`NEGLIGIBLE_MASS` (no ``<inertial>`` in the URDF).
        zeroed_inertias: Links whose rotational inertia PyBullet zeroed (and the model too).
        joint_damping: The URDF's joint damping of each plant coordinate (N m s/rad), which
            PyBullet applies itself.
    """

    body: int
    joints: list[int]
    links: dict[str, int]
    model: pin.Model
    coordinates: PlantCoordinates
    springs: JointSprings | None
    lock_values: dict[int, float]
    couplings: tuple[tuple[int, int, float, float], ...]
    massless_links: tuple[str, ...]
    zeroed_inertias: tuple[str, ...]
    joint_damping: FloatArray

    def configuration(self, q: FloatArray) -> FloatArray:
        """The plant configuration (nv,) of a controller configuration (nv_a,).

        Coupled joints on their coupling curves, locked joints at their values.
        """
        coordinates = self.coordinates
        if coordinates.identity:
            return np.array(q, dtype=float)
        out = np.zeros(coordinates.nv)
        out[coordinates.actuated] = q
        for index, value in self.lock_values.items():
            out[index] = value
        for coupled, driver, ratio, offset in self.couplings:
            out[coupled] = ratio * out[driver] + offset
        return out

    def velocity(self, v: FloatArray) -> FloatArray:
        """The plant velocity (nv,) of a controller velocity (locked joints at rest)."""
        coordinates = self.coordinates
        if coordinates.identity:
            return np.array(v, dtype=float)
        out = np.zeros(coordinates.nv)
        out[coordinates.actuated] = v
        for coupled, driver, ratio, _ in self.couplings:
            out[coupled] = ratio * out[driver]
        return out


def load_bullet_robot(
    p: Any,
    cid: int,
    robot: Any,
    urdf: Path,
    flags: int,
    *,
    lock_stiffness: float = LOCK_STIFFNESS,
    lock_damping: float = LOCK_DAMPING,
    coupling_stiffness: float = COUPLING_STIFFNESS,
    coupling_damping: float = COUPLING_DAMPING,
) -> BulletRobot:
    """Load ``robot``'s URDF ``urdf`` into PyBullet client ``cid`` (fixed base; the module).

    PyBullet is given the installed file itself (it strips ``package://`` and finds the
    meshes in the file's parent folders; a copy elsewhere would not find them). What
    PyBullet prints while loading (its warnings about the links without inertia and the
    inertias it zeroes, both handled here) is dropped.

    Args:
        p: The ``pybullet`` module.
        cid: The physics client.
        robot: The :class:`~wbqp.model.robot.Robot` (its model, couplings and profile).
        urdf: The URDF file.
        flags: ``loadURDF`` flags.
        lock_stiffness: Spring of each locked joint (N m/rad).
        lock_damping: Its damper (N m s/rad).
        coupling_stiffness: Linkage spring of each coupling (N m/rad).
        coupling_damping: Its damper (N m s/rad).

    Raises:
        ModelFileError: if the file is missing or PyBullet cannot load it, or its moving
            joints are neither the model's nor locked by the robot's profile.
        InvalidInput: for a robot with a floating base or a multi-coordinate joint.
    """
    from .bullet import _descriptor_captured

    if not urdf.is_file():
        raise ModelFileError(f"robot description not found: {urdf}")
    if robot.has_floating_base:
        raise InvalidInput(f"the PyBullet plant takes fixed-base robots, {robot.name!r} floats")
    try:
        with _descriptor_captured(1), _descriptor_captured(2):
            body = int(p.loadURDF(str(urdf), useFixedBase=True, flags=flags, physicsClientId=cid))
    except p.error as exc:
        raise ModelFileError(f"PyBullet cannot load robot description {urdf}: {exc}") from exc
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ModelFileError(f"cannot read {urdf}: {exc}") from exc
    child_of = {j.get("name"): j.find("child").get("link") for j in root.iter("joint")}  # type: ignore[union-attr]
    moving: dict[str, int] = {}
    links: dict[str, int] = {}
    for j in range(p.getNumJoints(body, physicsClientId=cid)):
        info = p.getJointInfo(body, j, physicsClientId=cid)
        name = info[1].decode()
        links[str(child_of.get(name) or info[12].decode())] = j
        if info[2] != p.JOINT_FIXED:
            moving[name] = j
    for link in root.iter("link"):
        links.setdefault(str(link.get("name")), -1)  # the root link: the base

    massless = tuple(
        str(link.get("name")) for link in root.iter("link") if link.find("inertial") is None
    )
    for name in massless:
        p.changeDynamics(body, links[name], mass=NEGLIGIBLE_MASS,
                         localInertiaDiagonal=[NEGLIGIBLE_INERTIA] * 3,
                         physicsClientId=cid)  # fmt: skip
    zeroed = tuple(
        name for name in _rotational_inertias(root)
        if not any(p.getDynamicsInfo(body, links[name], physicsClientId=cid)[2])
    )  # fmt: skip

    model_names = [str(robot.model.names[j]) for j in range(1, int(robot.model.njoints))]
    for j in range(1, int(robot.model.njoints)):
        if int(robot.model.joints[j].nq) != 1 or int(robot.model.joints[j].nv) != 1:
            raise InvalidInput(
                f"the PyBullet plant takes 1-DOF joints, {model_names[j - 1]!r} is not one"
            )
    locks = _lock_values(robot, [n for n in moving if n not in model_names])
    couplings = tuple(robot.couplings)
    if not (massless or zeroed or locks or couplings) and set(moving) == set(model_names):
        model = robot.model  # PyBullet simulates the robot's own model
    else:
        model = _dynamics_model(root, massless, zeroed, urdf)
    plant_names = [str(model.names[j]) for j in range(1, int(model.njoints))]
    if sorted(plant_names) != sorted(moving):
        raise ModelFileError(
            f"{urdf}: PyBullet's moving joints {sorted(moving)} do not match the model's "
            f"{plant_names}"
        )
    coordinates = PlantCoordinates(plant_names, robot.joint_names)
    index = {name: k for k, name in enumerate(plant_names)}
    nv = len(plant_names)
    entries: list[tuple[str, FloatArray, float, float, float]] = []
    lock_values: dict[int, float] = {}
    for name, value in locks.items():
        u = np.zeros(nv)
        u[index[name]] = 1.0
        lock_values[index[name]] = value
        entries.append((name, u, value, lock_stiffness, lock_damping))
    coupled: list[tuple[int, int, float, float]] = []
    for c in couplings:
        u = np.zeros(nv)
        u[index[c.joint]] = 1.0
        u[index[c.driver]] = -c.ratio
        coupled.append((index[c.joint], index[c.driver], float(c.ratio), float(c.offset)))
        entries.append((c.joint, u, c.offset, coupling_stiffness, coupling_damping))
    springs = JointSprings.build(nv, entries) if entries else None
    joints = [moving[name] for name in plant_names]
    damping = np.array([p.getJointInfo(body, j, physicsClientId=cid)[6] for j in joints])
    return BulletRobot(
        body, joints, links, model, coordinates, springs, lock_values, tuple(coupled),
        massless, zeroed, damping,
    )  # fmt: skip


def _rotational_inertias(root: ET.Element) -> list[str]:
    """The links whose ``<inertial>`` has a non-zero rotational inertia."""
    names = []
    for link in root.iter("link"):
        inertia = link.find("inertial/inertia")
        if inertia is None:
            continue
        values = [_number(inertia.get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]
        if any(values):
            names.append(str(link.get("name")))
    return names


def _number(text: str | None) -> float:
    try:
        value = float(text) if text is not None else 0.0
    except ValueError:
        return 0.0
    return value if math.isfinite(value) else 0.0


def _lock_values(robot: Any, names: Sequence[str]) -> dict[str, float]:
    """The value each locked joint ``names`` is held at (the model's locks: its URDF layout).

    The layout holds every joint the loader locked, those a profile names and those a
    locked driver locks with it.
    """
    layout = getattr(robot, "urdf_layout", None)
    locked: Mapping[str, Sequence[float]] = layout.locked_joints if layout is not None else {}
    missing = [n for n in names if n not in locked]
    if missing:
        raise ModelFileError(
            f"the URDF's moving joints {missing} are neither joints of the robot's model nor "
            "locked by its profile"
        )
    return {name: float(locked[name][0]) for name in names}


def _dynamics_model(
    root: ET.Element, massless: Sequence[str], zeroed: Sequence[str], urdf: Path
) -> pin.Model:
    """Pinocchio's model of the URDF as PyBullet simulates it (every moving joint kept)."""
    root = _copy(root)
    for link in root.iter("link"):
        name = link.get("name")
        if name in massless:
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
            ET.SubElement(inertial, "mass", value=repr(NEGLIGIBLE_MASS))
            moment = repr(NEGLIGIBLE_INERTIA)
            ET.SubElement(inertial, "inertia", ixx=moment, ixy="0", ixz="0", iyy=moment,
                          iyz="0", izz=moment)  # fmt: skip
        elif name in zeroed:
            inertia = link.find("inertial/inertia")
            assert inertia is not None
            for key in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"):
                inertia.set(key, "0")
    text = ET.tostring(root, encoding="unicode")
    try:
        return pin.buildModelFromXML(text)
    except (ValueError, RuntimeError) as exc:  # pragma: no cover - PyBullet loaded it
        raise ModelFileError(f"cannot build the plant's model of {urdf}: {exc}") from exc


def _copy(root: ET.Element) -> ET.Element:
    return ET.fromstring(ET.tostring(root))
