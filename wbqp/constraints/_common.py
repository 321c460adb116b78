"""Helpers shared by the constraints: barrier costs, damper gains, collision geometry.

Nothing here is public API. The distance helpers wrap coal (``import coal``) and Pinocchio
geometry objects so that every constraint queries distances and witness-point Jacobians the
same way.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from .._validate import FloatArray, as_scalar
from ..errors import InvalidInput, UnknownFrame
from ..model.robot import Robot

_INSTANCES = itertools.count()


def instance_key() -> str:
    """A serial number for one constraint's state-cache key (see :func:`memo_key`)."""
    return str(next(_INSTANCES))


def memo_key(constraint: object, serial: str) -> str:
    """The state-cache key of a constraint: ``constraint:<id>:<serial>``.

    ``id()`` alone is reused once an object is collected, so a new constraint could be
    served a dead one's cached distances (same grasp, same state); the serial, drawn once
    per instance by :func:`instance_key`, rules that out, and the ``id`` tells a copy
    (which keeps the serial) from its original.
    """
    return f"constraint:{id(constraint)}:{serial}"


def check_gain(name: str, gain: float) -> float:
    """A velocity-damper gain in ``(0, 1]`` (fraction of the gap closed per control period)."""
    value = as_scalar(name, gain, positive=True)
    if value > 1.0:
        raise InvalidInput(f"{name} must be in (0, 1], got {value}")
    return value


def check_dt(dt: float) -> float:
    """A control period ``dt > 0`` (s)."""
    return as_scalar("dt", dt, positive=True)


def inverse_distance_cost(
    d: FloatArray, safety: float | FloatArray, k: float, floor: float
) -> tuple[FloatArray, FloatArray]:
    """Cost ``c = k (d_s - d) / d^2`` for ``d <= d_s``, else 0, and ``dc/dd`` (eqs. 28-29).

    Below ``floor`` (m) the cost continues along its tangent at ``floor`` (finite, C1, still
    increasing as ``d`` decreases), so that contact or penetration (``d <= 0``) gives a large
    finite cost instead of a pole. ``dc/dd = k (d - 2 d_s) / d^3`` on ``[floor, d_s]``.

    Args:
        d: Distances (m), any shape.
        safety: ``d_s`` (m), > ``floor``; a scalar or one per distance.
        k: Gain of the cost (m).
        floor: Distance below which the cost is linearly extended (m), > 0.

    Returns:
        ``(c, dc/dd)`` with the shape of ``d``.
    """
    d = np.asarray(d, dtype=float)
    inside = d <= safety
    clamped = np.maximum(d, floor)
    value = k * (safety - clamped) / clamped**2
    slope = k * (clamped - 2.0 * safety) / clamped**3
    value = value + slope * (d - clamped)  # linear extension below the floor (zero above it)
    return np.where(inside, value, 0.0), np.where(inside, slope, 0.0)


def exponential_band_cost(
    excess: FloatArray, k: float, delta: float
) -> tuple[FloatArray, FloatArray]:
    """``c = k (exp(delta e^2) - 1)`` of a signed excess ``e`` beyond a band, and ``dc/de``.

    ``e`` is zero inside the band; the cost and its derivative vanish there (C1 at the limit,
    unlike the printed eq. 27 ``k exp(..) - 1`` that jumps to ``k - 1``).
    """
    excess = np.asarray(excess, dtype=float)
    growth = np.exp(delta * excess**2)
    return k * (growth - 1.0), 2.0 * k * delta * excess * growth


def band_excess(x: FloatArray, lower: FloatArray, upper: FloatArray) -> FloatArray:
    """Excess of ``x`` beyond ``[lower, upper]`` (``x - upper`` above, ``x - lower`` below)."""
    return np.where(x > upper, x - upper, np.where(x < lower, x - lower, 0.0))


# ---------------------------------------------------------------------- collision geometry


@dataclass(frozen=True)
class LinkGeometry:
    """One collision geometry of the robot with what its witness-point Jacobian needs.

    Attributes:
        name: Geometry object name (``A_finger1_link_1_0``).
        link: Name of the parent frame (the URDF link, ``A_finger1_link_1``).
        index: Index in the collision model.
        joint: Parent joint id.
        shape: The coal shape used in distance queries.
        placement: Placement of the shape in the parent joint frame.
        finger: The fingertip whose finger carries the geometry (None: not a finger link).
    """

    name: str
    link: str
    index: int
    joint: int
    shape: Any
    placement: pin.SE3
    finger: str | None


def finger_joints(robot: Robot, tip: str) -> set[int]:
    """Velocity indices of the finger's own joints: the tip's chain minus its palm's chain."""
    chain = {int(i) for i in robot.chain_indices(tip)}
    palm = robot.palm_of(tip)
    if palm is not None:
        chain -= {int(i) for i in robot.chain_indices(palm)}
    return chain


def robot_geometries(robot: Robot, capsules: bool = False) -> list[LinkGeometry]:
    """Every collision geometry of the robot, tagged with its finger (if any).

    Args:
        robot: A robot with a collision model.
        capsules: Replace each cylinder by the capsule of the same radius and length (smooth
            everywhere, so its distance has a unique witness on the rounded ends).

    Raises:
        InvalidInput: if the robot has no collision model.
    """
    model = robot.collision_model
    if model is None:
        raise InvalidInput(f"robot {robot.name!r} has no collision model")
    fingers = {tip: finger_joints(robot, tip) for tip in robot.fingertips}
    out = []
    for index, geometry in enumerate(model.geometryObjects):
        joint = int(geometry.parentJoint)
        link = str(robot.model.frames[int(geometry.parentFrame)].name)
        shape = geometry.geometry
        if capsules and isinstance(shape, coal.Cylinder):
            shape = coal.Capsule(float(shape.radius), 2.0 * float(shape.halfLength))
        finger = None
        if joint > 0:
            v = int(robot._v_of_model[int(robot.model.joints[joint].idx_v)])
            finger = next((tip for tip, joints in fingers.items() if v in joints), None)
        out.append(
            LinkGeometry(
                str(geometry.name), link, index, joint, shape, geometry.placement.copy(), finger
            )
        )
    return out


def pad_geometry_names(robot: Robot, geometries: list[LinkGeometry]) -> set[str]:
    """Names of the pad geometries: those that touch the object at a fingertip.

    A geometry on a fingertip frame is a pad (the planar robot's pad spheres). A fingertip
    with no geometry of its own (Alex's ``*_anchor`` frames, points on the distal link's
    pad surface) has the geometries on its parent joint as its pad: the distal link, whose
    mesh carries the pad.
    """
    tips = set(robot.fingertips)
    pads = {g.name for g in geometries if g.link in tips}
    with_own = {g.link for g in geometries if g.link in tips}
    for tip in robot.fingertips:
        if tip not in with_own:
            joint = int(robot.model.frames[robot.frame_id(tip)].parentJoint)
            pads.update(g.name for g in geometries if g.joint == joint and g.finger == tip)
    return pads


def finger_link_geometries(
    robot: Robot, capsules: bool = False, pad_tips: Sequence[str] | None = None
) -> list[LinkGeometry]:
    """The geometries on fingers' own joints, pads (:func:`pad_geometry_names`) excluded.

    A pad is a fingertip frame's own geometry, or the distal link that carries a fingertip
    frame without one (Alex's ``*_anchor`` frames lie on their distal link's pad side).

    Args:
        robot: A robot with a collision model.
        capsules: Fitted capsules instead of the meshes.
        pad_tips: Only these fingertips' pads are left out (the tips that touch the object:
            a finger without a contact is a link like the others, distal link included);
            None: every fingertip's.

    Raises:
        UnknownFrame: if a tip of ``pad_tips`` is not a fingertip of the robot.
    """
    tips = set(robot.fingertips if pad_tips is None else pad_tips)
    unknown = sorted(tips - set(robot.fingertips))
    if unknown:
        raise UnknownFrame(unknown[0], list(robot.fingertips))
    every = robot_geometries(robot, capsules)
    pads = pad_geometry_names(robot, every)
    return [g for g in every if g.finger is not None and not (g.name in pads and g.finger in tips)]


def select_geometries(robot: Robot, names: list[str] | tuple[str, ...]) -> list[LinkGeometry]:
    """Geometries named by geometry-object name or by link (frame) name.

    Raises:
        UnknownFrame: naming the first name that matches neither (lists the known names).
    """
    every = robot_geometries(robot)
    chosen: list[LinkGeometry] = []
    for name in names:
        matches = [g for g in every if name in (g.name, g.link)]
        if not matches:
            raise UnknownFrame(name, sorted({g.link for g in every} | {g.name for g in every}))
        chosen.extend(g for g in matches if g not in chosen)
    return chosen


def geometry_transform(robot: Robot, geometry: LinkGeometry) -> tuple[coal.Transform3s, pin.SE3]:
    """World placement of a geometry at the last update (as ``updateGeometryPlacements``)."""
    placement = robot.data.oMi[geometry.joint] * geometry.placement
    return coal.Transform3s(placement.rotation, placement.translation), placement


def point_jacobian(robot: Robot, geometry: LinkGeometry, point: FloatArray) -> FloatArray:
    """Positional Jacobian (3, nv) of a point rigidly attached to the geometry's parent joint.

    ``J_p(w) = J_v - S(w - o_j) J_omega`` from the joint's ``LOCAL_WORLD_ALIGNED`` Jacobian
    at its origin ``o_j``.
    """
    J = pin.getJointJacobian(robot.model, robot.data, geometry.joint, pin.LOCAL_WORLD_ALIGNED)
    r = point - robot.data.oMi[geometry.joint].translation
    return robot.actuated_columns(np.asarray(J[:3] - skew3(r) @ J[3:], dtype=float))


def directional_point_gradient(
    robot: Robot, geometry: LinkGeometry, point: FloatArray, direction: FloatArray
) -> FloatArray:
    """``direction^T J_p(w)`` (nv,) without forming ``J_p``: ``n^T J_v + (r x n)^T J_omega``."""
    J = pin.getJointJacobian(robot.model, robot.data, geometry.joint, pin.LOCAL_WORLD_ALIGNED)
    r = point - robot.data.oMi[geometry.joint].translation
    row = np.asarray(direction @ J[:3] + cross3(r, direction) @ J[3:], dtype=float)
    return robot.actuated_columns(row[None, :])[0]


def directional_point_gradients(
    robot: Robot, joints: list[int], points: list[FloatArray], directions: list[FloatArray]
) -> FloatArray:
    """:func:`directional_point_gradient` of several points at once, (k, nv).

    Row ``i`` is ``d_i^T J_p(w_i)`` for point ``w_i`` on joint ``joints[i]``: with the world
    joint twists ``(v0_j, omega_j)`` of ``robot.data.J`` (the velocity of the point at the
    world origin), ``d^T (v0_j + omega_j x w) = [d; w x d]^T [v0_j; omega_j]`` on the columns
    supporting the joint, zero elsewhere. The robot must be at the state (``robot.update``).
    """
    rows = []
    for w, d in zip(points, directions):
        (w0, w1, w2), (d0, d1, d2) = w.tolist(), d.tolist()
        rows.append((d0, d1, d2, w1 * d2 - w2 * d1, w2 * d0 - w0 * d2, w0 * d1 - w1 * d0))
    return robot.actuated_columns(
        np.asarray((np.array(rows) @ robot.data.J) * robot._support_masks()[joints])
    )


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product of two 3-vectors (``np.cross`` costs ~10x more on these)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def skew3(a: FloatArray) -> FloatArray:
    """Skew matrix ``S(a)`` with ``S(a) b = a x b``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class DistanceQuery:
    """A reusable coal signed-distance query (request and result allocated once)."""

    def __init__(self) -> None:
        self.request = coal.DistanceRequest()
        self.request.enable_signed_distance = True
        self.result = coal.DistanceResult()

    def __call__(
        self,
        shape_1: Any,
        transform_1: coal.Transform3s,
        shape_2: Any,
        transform_2: coal.Transform3s,
    ) -> tuple[float, FloatArray, FloatArray, FloatArray]:
        """Signed distance, witness points on shapes 1 and 2, and unit normal from 1 to 2.

        ``d`` grows at rate ``n . (v_2 - v_1)`` when the witness points move with velocities
        ``v_1``, ``v_2`` (also when the shapes overlap and ``d < 0``).
        """
        self.result.clear()
        d = coal.distance(shape_1, transform_1, shape_2, transform_2, self.request, self.result)
        p1, p2, normal = witnesses(self.result)
        return float(d), p1, p2, normal


def witnesses(result: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Witness points on shapes 1 and 2 of a coal ``DistanceResult`` and its unit normal.

    The normal points from shape 1 to shape 2; where coal leaves it undefined (zero or not
    finite), it is the direction between the witness points (``e_x`` if they coincide).
    """
    p1 = np.array(result.getNearestPoint1(), dtype=float)
    p2 = np.array(result.getNearestPoint2(), dtype=float)
    n0, n1, n2 = np.asarray(result.normal, dtype=float).tolist()
    length = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if not math.isfinite(length) or length < 1e-12:
        gap = p2 - p1
        length = float(np.linalg.norm(gap))
        normal = gap / length if length > 1e-12 else np.array([1.0, 0.0, 0.0])
    else:
        normal = np.array((n0 / length, n1 / length, n2 / length))
    return p1, p2, normal


class LazyDistance:
    """A distance at one state whose gradient over ``q~`` is computed on first access.

    Attributes:
        distance: ``d`` (m), signed where the shapes may overlap (negative then).
        normal: Unit vector along which ``d`` grows (world).
    """

    __slots__ = ("_gradient", "_make_gradient", "distance", "normal")

    def __init__(
        self,
        distance: float,
        normal: FloatArray,
        make_gradient: Callable[[bool], FloatArray] | None,
    ):
        # make_gradient(update) computes the gradient (None: a subclass's evaluate_gradient)
        self.distance = distance
        self.normal = normal
        self._make_gradient = make_gradient
        self._gradient: FloatArray | None = None

    @property
    def gradient(self) -> FloatArray:
        """``dd/dq~`` (n,) on the joint columns, 0 on ``eta``."""
        return self.evaluate_gradient()

    def evaluate_gradient(self, update: bool = True) -> FloatArray:
        """The gradient, computed once (``update=False``: the robot is at this state)."""
        if self._gradient is None:
            assert self._make_gradient is not None  # else the subclass overrides this
            self._gradient = self._make_gradient(update)
        return self._gradient


def link_pair_gradient(
    robot: Robot,
    q: FloatArray,
    n_ext: int,
    g1: LinkGeometry,
    w1: FloatArray,
    g2: LinkGeometry,
    w2: FloatArray,
    n: FloatArray,
    update: bool,
) -> FloatArray:
    """``d(distance)/dq~`` of two link geometries with witness points ``w1``, ``w2`` (n_ext,).

    The distance grows along ``n`` (from link 1 to link 2): the gradient is
    ``n . (J_2(w2) - J_1(w1))`` on the joint coordinates, zero on the contact variables.
    With ``update``, the robot's kinematics are first brought to ``q``.
    """
    if update:
        robot.update(q)
    gradient = np.zeros(n_ext)
    gradient[: robot.nv] = directional_point_gradient(
        robot, g2, w2, n
    ) - directional_point_gradient(robot, g1, w1, n)
    return gradient
