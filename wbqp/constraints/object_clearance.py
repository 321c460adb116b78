"""Finger links (the contacts' pads excluded) never penetrate the object: coal distances."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from .._validate import FloatArray, as_scalar
from ..errors import InvalidInput
from ..model.grasp import PLANAR_TWIST_ROWS, Grasp
from ..model.robot import Robot
from ..model.state import SystemState
from ..model.surfaces import Cylinder, RoundedRectangle, Sphere, Spheroid, Surface
from ..tasks.base import TaskRows
from ._common import (
    LinkGeometry,
    check_dt,
    check_gain,
    directional_point_gradient,
    directional_point_gradients,
    finger_link_geometries,
    geometry_transform,
    instance_key,
    inverse_distance_cost,
    memo_key,
    select_geometries,
    witnesses,
)
from .base import Constraint

PLANAR_EXTRUSION = 1.0
"""Half-height (m) of the core box of an extruded surface's coal shape in the planar case."""


def object_shape(surface: Surface, planar: bool = False) -> Any:
    """A coal shape of an object surface, in the object frame.

    - :class:`RoundedRectangle` (``a``, ``b``, ``r``, height ``h``): ``coal.Box(2a, 2b, hz)``
      with swept-sphere radius ``r``, the Minkowski sum of the core box and a ball of radius
      ``r``. Every cross-section ``|z| <= hz/2`` is exactly the rounded rectangle (the
      distances equal ``RoundedRectangle.signed_distance_2d`` there). ``planar=False``:
      ``hz = max(h - 2r, 0)``, so the shape spans ``|z| <= h/2`` (its top and bottom edges
      are rounded with radius ``r``, the true prism's are sharp). ``planar=True``: ``hz`` is
      ``2 PLANAR_EXTRUSION``: an (effectively) infinite prism, so that the signed distance to
      shapes in the plane ``z = 0`` is the exact in-plane one, also when they penetrate
      deeper than ``h/2`` (a 3-D penetration depth would escape along z).
    - :class:`Sphere`: ``coal.Sphere``; :class:`Spheroid`: ``coal.Ellipsoid``;
      :class:`Cylinder`: ``coal.Cylinder`` (all exact).

    Raises:
        InvalidInput: for another surface type (pass ``object_shape=`` to
            :class:`ObjectClearance` instead).
    """
    if isinstance(surface, RoundedRectangle):
        a, b, r, h = surface.flat_half_x, surface.flat_half_y, surface.radius, surface.height
        hz = 2.0 * PLANAR_EXTRUSION if planar else max(h - 2.0 * r, 0.0)
        box = coal.Box(2.0 * a, 2.0 * b, hz)
        box.setSweptSphereRadius(r)
        return box
    if isinstance(surface, Spheroid):
        return coal.Ellipsoid(surface.radius, surface.radius, surface.polar_radius)
    if isinstance(surface, Sphere):
        return coal.Sphere(surface.radius)
    if isinstance(surface, Cylinder):
        return coal.Cylinder(surface.radius, surface.height)
    raise InvalidInput(f"no coal shape for surface {type(surface).__name__}; pass object_shape=")


class LinkClearance:
    """Clearance of one link at one state; its gradient is computed on first access.

    A link farther from the object than the constraint's safety distance enters no row and
    no cost, so its witness point and normal are read from coal only when asked for: by a
    fresh query of that one pair at the same state, which gives the values of the stack's
    query (:class:`_Scene`).

    Attributes:
        link: Geometry object name.
        distance: Signed distance link-object (m), negative when penetrating.
    """

    __slots__ = ("_geometry", "_gradient", "_normal", "_scene", "_witness", "distance", "link")

    def __init__(
        self,
        geometry: LinkGeometry,
        distance: float,
        scene: _Scene,
        witness: FloatArray | None = None,
        normal: FloatArray | None = None,
    ):
        self.link = geometry.name
        self.distance = distance
        self._geometry = geometry
        self._scene = scene
        self._witness = witness  # None (and the normal too): not read yet
        self._normal = normal
        self._gradient: FloatArray | None = None

    @property
    def witness(self) -> FloatArray:
        """The witness point on the link (world, m)."""
        if self._witness is None:
            self._read()
        return self._witness  # type: ignore[return-value]

    @property
    def normal(self) -> FloatArray:
        """The unit normal from the object to the link (world)."""
        if self._normal is None:
            self._read()
        return self._normal  # type: ignore[return-value]

    def _read(self) -> None:
        self._witness, self._normal = self._scene.read(self._geometry)

    @property
    def gradient(self) -> FloatArray:
        """``dd/dq~`` (n,) on the joint columns, 0 on ``eta``."""
        return self.evaluate_gradient()

    def evaluate_gradient(self, update: bool = True) -> FloatArray:
        """The gradient, computed once (``update=False``: the robot is at this state)."""
        if self._gradient is None:
            read = self._witness is not None
            witness, normal = self.witness, self.normal  # a read moves the robot to q
            scene = self._scene
            self._gradient = _clearance_gradient(
                scene.robot, scene.q, scene.n_ext, self._geometry, witness, normal,
                update or not read,
            )  # fmt: skip
        return self._gradient

    def __repr__(self) -> str:
        return f"LinkClearance({self.link!r}, distance={self.distance:.6g})"


class _Scene:
    """What one :meth:`ObjectClearance.clearances` call measured at, shared by its links."""

    __slots__ = ("n_ext", "object_pose", "q", "request", "robot", "shape")

    def __init__(
        self,
        robot: Robot,
        q: FloatArray,
        n_ext: int,
        shape: Any,
        object_pose: pin.SE3,
        request: Callable[[], Any],
    ):
        self.robot, self.q, self.n_ext = robot, q, n_ext
        self.shape, self.object_pose, self.request = shape, object_pose, request

    def read(self, geometry: LinkGeometry) -> tuple[FloatArray, FloatArray]:
        """Witness and normal of one link, by a fresh query of the pair (object, link).

        The query of :meth:`ObjectClearance._distance_scene` (a fresh signed request, the
        same tolerance, the object first) at the same placements: the same values.
        """
        self.robot.update(self.q)
        link_placement = geometry_transform(self.robot, geometry)[0]
        pose = self.object_pose
        result = coal.DistanceResult()
        coal.distance(self.shape, coal.Transform3s(pose.rotation, pose.translation),
                      geometry.shape, link_placement, self.request(), result)  # fmt: skip
        return _link_witness(result)


class ObjectClearance(Constraint):
    """Finger links stay at least ``min_distance`` from the object at its desired pose.

    ``d`` is coal's signed distance between a link's collision shape (at the robot's
    placement, ``oMi * geometry.placement`` as ``pin.updateGeometryPlacements`` computes it)
    and the object's shape (:func:`object_shape`) at ``state.object_rotation/position``;
    ``n`` is the unit normal from the object to the link, ``w`` the witness point on the link.
    The object pose is a reference, independent of ``q~``, so
    ``dd/dq~ = n^T J_p(w)`` on the joint columns (the link frame's Jacobian shifted to ``w``);
    exact where the witness point is unique.

    Hard rows, one per link with ``d < min_distance + influence``:
    ``n^T J_p(w) qdot >= -gain (d - min_distance) / dt``.

    Cost (the form of eqs. 28-29 with ``d_s = min_distance + influence``):
    ``c = k (d_s - d) / d^2`` for ``d <= d_s``, else 0; continuous at ``d_s``; below
    ``cost_floor`` (and so for penetration) continued along its tangent (finite, C1).

    Args:
        min_distance: ``d_min`` (m), >= 0.
        influence: Distance beyond ``d_min`` where rows and cost start (m), > 0.
        gain: Damper gain in (0, 1].
        links: Geometry-object or link names; default: every finger link of the robot's
            collision model except the pads of ``pad_tips``
            (:func:`~wbqp.constraints._common.finger_link_geometries`).
        weight: ``gamma_c`` in ``C_Sigma`` (eq. 15).
        k: Cost gain (m).
        name: Name in the stack.
        object_shape: A coal shape of the object (object frame); default: from the grasp's
            surface (:func:`object_shape`, planar when the grasp keeps planar twist rows).
        cost_floor: Distance below which the cost is linearly extended (m), > 0.
        gjk_tolerance: coal's GJK tolerance of the queries (None: coal's default, 1e-6).
            GJK converges slowly on curved shapes: against a :class:`Spheroid`'s ellipsoid
            the default leaves the witness normal, and so the gradient, off by up to 1 %
            (Alex's finger capsules at the spheroid hand-over); 1e-10 brings that to 1e-4
            for the same cost. Smaller values are worse (GJK stops at its iteration limit).
        pad_tips: The fingertips whose pads touch the object: their pad geometry (a
            fingertip frame's own geometry, or the distal link that carries a fingertip frame
            without one, e.g. Alex's ``*_anchor``) is left out of the default ``links``.
            Default: the tips of the grasp's contacts (active or not); in :meth:`geometries`
            without a grasp, every fingertip of the robot. The distal links of the other
            fingers (Alex's ring and pinky, which never touch) are kept off the object like
            every other finger link.

    Raises:
        InvalidInput: on a negative distance or non-positive influence or tolerance.
        UnknownFrame: (at first use) on a link name that is not in the collision model.
    """

    def __init__(
        self,
        min_distance: float = 0.0,
        influence: float = 0.01,
        gain: float = 0.2,
        links: Sequence[str] | None = None,
        weight: float = 1.0,
        k: float = 1e-3,
        name: str = "object_clearance",
        object_shape: Any = None,
        cost_floor: float = 1e-4,
        gjk_tolerance: float | None = None,
        pad_tips: Sequence[str] | None = None,
    ):
        super().__init__(name, weight)
        self.min_distance = as_scalar(f"{name}.min_distance", min_distance, nonnegative=True)
        self.influence = as_scalar(f"{name}.influence", influence, positive=True)
        self.gain = check_gain(f"{name}.gain", gain)
        self.links = None if links is None else tuple(str(n) for n in links)
        self.pad_tips = None if pad_tips is None else tuple(str(t) for t in pad_tips)
        self.k = as_scalar(f"{name}.k", k, nonnegative=True)
        self.cost_floor = as_scalar(f"{name}.cost_floor", cost_floor, positive=True)
        if self.cost_floor >= self.min_distance + self.influence:
            raise InvalidInput(
                f"{name}.cost_floor must be below min_distance + influence, got {self.cost_floor}"
            )
        self.gjk_tolerance = (
            None
            if gjk_tolerance is None
            else as_scalar(f"{name}.gjk_tolerance", gjk_tolerance, positive=True)
        )
        self._user_shape = object_shape
        self._serial = instance_key()
        # (robot, pad tips) -> geometries: one entry per robot in use (the last one)
        self._geometries: tuple[Robot, tuple[str, ...] | None, tuple[LinkGeometry, ...]] | None = (
            None
        )
        # (id(surface), planar) -> (surface, shape): the surface is kept and compared, since an
        # id is reused once its object is freed
        self._shapes: dict[tuple[int, bool], tuple[Any, Any]] = {}
        self._scene: tuple[Any, Any, pin.GeometryModel, pin.GeometryData] | None = None

    @property
    def safety_distance(self) -> float:
        """``d_s = min_distance + influence`` (m) of the cost."""
        return self.min_distance + self.influence

    def geometries(self, robot: Robot, grasp: Grasp | None = None) -> tuple[LinkGeometry, ...]:
        """The link geometries checked against the object (resolved once per robot and tips).

        Args:
            robot: The robot.
            grasp: Its grasp: without ``pad_tips``, the pads left out are its contacts'
                (None: every fingertip's).
        """
        tips = self._pad_tips(grasp)
        cached = self._geometries
        if cached is None or cached[0] is not robot or cached[1] != tips:
            chosen = (
                finger_link_geometries(robot, pad_tips=tips)
                if self.links is None
                else select_geometries(robot, self.links)
            )
            cached = self._geometries = (robot, tips, tuple(chosen))
        return cached[2]

    def _pad_tips(self, grasp: Grasp | None) -> tuple[str, ...] | None:
        """The tips whose pads are left out (None: every fingertip of the robot)."""
        if self.pad_tips is not None:
            return self.pad_tips
        if grasp is None:
            return None
        return tuple(c.tip for c in grasp.contacts)

    def shape(self, grasp: Grasp) -> Any:
        """The object's coal shape (object frame)."""
        if self._user_shape is not None:
            return self._user_shape
        if not grasp.contacts:
            raise InvalidInput(f"{self.name}: the grasp has no contact, so no object surface")
        surface = grasp.contacts[0].surface
        planar = tuple(grasp.twist_rows) == PLANAR_TWIST_ROWS
        key = (id(surface), planar)
        cached = self._shapes.get(key)
        if cached is not None and cached[0] is surface:
            return cached[1]
        shape = object_shape(surface, planar)
        self._shapes[key] = (surface, shape)
        return shape

    def clearances(self, grasp: Grasp, state: SystemState) -> tuple[LinkClearance, ...]:
        """Distance, gradient and witness of every link (cached in ``state``)."""
        return state.memo(
            memo_key(self, self._serial), grasp, lambda: self._clearances(grasp, state)
        )

    def least_distance(self, grasp: Grasp, state: SystemState) -> float:
        """The smallest signed distance of a link to the object (m); NaN without links.

        The least of :meth:`clearances`' distances: from them when the state holds them,
        else from the same coal query alone (no witness points, gradients or clearance
        objects: what a record row asks for at a state no row was built at).
        """
        cached = state.cached(memo_key(self, self._serial), grasp)
        if cached is not None:
            return min((c.distance for c in cached), default=math.nan)
        geometries, results = self._query(grasp, state)[:2]
        return min((float(results[k].min_distance) for k in range(len(geometries))),
                   default=math.nan)  # fmt: skip

    def _query(self, grasp: Grasp, state: SystemState) -> tuple[Any, Any, Any, Any]:
        """Coal's distance of every (object, link) pair at ``state``.

        Returns the geometries, coal's results (in their order; overwritten by the next
        query), the object's shape and its placement.
        """
        robot = grasp.robot
        robot.update(state.q)
        geometries = self.geometries(robot, grasp)
        shape = self.shape(grasp)
        model, data = self._distance_scene(robot, geometries, shape)
        # the object is geometry 0, on the universe joint: its placement is the object pose
        object_pose = pin.SE3(state.object_rotation, state.object_position)
        model.geometryObjects[0].placement = object_pose
        pin.updateGeometryPlacements(robot.model, robot.data, model, data)
        pin.computeDistances(model, data)  # coal's signed distance of every (object, link)
        return geometries, data.distanceResults, shape, object_pose

    def _clearances(self, grasp: Grasp, state: SystemState) -> tuple[LinkClearance, ...]:
        robot = grasp.robot
        geometries, results, shape, object_pose = self._query(grasp, state)
        scene = _Scene(robot, state.q, grasp.n, shape, object_pose, self._request)
        safety = self.safety_distance
        out = []
        for k, g in enumerate(geometries):  # indexing: cheaper than iterating the vector
            result = results[k]
            distance = float(result.min_distance)
            if distance < safety:  # in a row and the cost: its witness and normal now
                out.append(LinkClearance(g, distance, scene, *_link_witness(result)))
            else:  # read when asked for (the next computeDistances overwrites the results)
                out.append(LinkClearance(g, distance, scene))
        # The gradients stay lazy: a state whose cost alone is asked for (the sequencer's
        # predicted and re-insertion states) never needs them; rows and cost gradients
        # compute them on first access (updating the robot to state.q if it has moved).
        return tuple(out)

    def _request(self) -> Any:
        """A signed distance request (coal's defaults; :attr:`gjk_tolerance` if set)."""
        request = coal.DistanceRequest()
        request.enable_signed_distance = True
        if self.gjk_tolerance is not None:
            request.gjk_tolerance = self.gjk_tolerance
        return request

    def _distance_scene(
        self, robot: Robot, geometries: tuple[LinkGeometry, ...], shape: Any
    ) -> tuple[pin.GeometryModel, pin.GeometryData]:
        """The object and the links as one Pinocchio geometry model (built once per shape).

        Geometry 0 is the object on the universe joint, then one geometry per link on its
        parent joint, with one collision pair (object, link) each: ``computeDistances``
        evaluates every clearance in one call, at the placements ``oMi * placement`` that
        :func:`~wbqp.constraints._common.geometry_transform` gives.
        """
        if self._scene is not None and self._scene[0] is geometries and self._scene[1] is shape:
            return self._scene[2], self._scene[3]
        model = pin.GeometryModel()
        model.addGeometryObject(pin.GeometryObject("object", 0, 0, pin.SE3.Identity(), shape))
        for g in geometries:
            index = model.addGeometryObject(
                pin.GeometryObject(g.name, g.joint, 0, g.placement, g.shape)
            )
            model.addCollisionPair(pin.CollisionPair(0, index))
        data = pin.GeometryData(model)
        for pair in range(len(data.distanceRequests)):
            # coal's default request (signed), as a fresh query: Pinocchio's own requests
            # start GJK from the previous result, which makes a distance depend on history
            data.distanceRequests[pair] = self._request()
        self._scene = (geometries, shape, model, data)
        return model, data

    def compute_rows(self, grasp: Grasp, state: SystemState, dt: float) -> TaskRows:
        """``n^T J_p(w) q~dot >= -gain (d - d_min)/dt`` for links closer than the influence."""
        dt = check_dt(dt)
        close = [c for c in self.clearances(grasp, state) if c.distance < self.safety_distance]
        pending = [c for c in close if c._gradient is None]
        if pending:  # the gradients of every close link in one product (same values)
            robot = grasp.robot
            robot.update(state.q)
            gradients = np.zeros((len(pending), grasp.n))
            gradients[:, : robot.nv] = directional_point_gradients(
                robot,
                [c._geometry.joint for c in pending],
                [c.witness for c in pending],
                [c.normal for c in pending],
            )
            for c, row in zip(pending, gradients):
                c._gradient = row
        A = np.array([c.gradient for c in close]).reshape(len(close), grasp.n)
        lower = np.array([-self.gain * (c.distance - self.min_distance) / dt for c in close])
        return TaskRows(A, lower.reshape(len(close)), np.full(len(close), np.inf))

    def cost(self, grasp: Grasp, state: SystemState) -> float:
        """``sum k (d_s - d)/d^2`` over links with ``d <= d_s`` (eqs. 28-29 form)."""
        d = np.array([c.distance for c in self.clearances(grasp, state)])
        value, _ = inverse_distance_cost(d, self.safety_distance, self.k, self.cost_floor)
        return float(value.sum())

    def cost_gradient(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Gradient (n,), exact for the witness-point model: ``sum c'(d) n^T J_p(w)``."""
        clearances = self.clearances(grasp, state)
        d = np.array([c.distance for c in clearances])
        _, slope = inverse_distance_cost(d, self.safety_distance, self.k, self.cost_floor)
        gradient = np.zeros(grasp.n)
        for s, c in zip(slope, clearances):
            if s != 0.0:
                gradient += float(s) * c.gradient
        return gradient


def _link_witness(result: Any) -> tuple[FloatArray, FloatArray]:
    """``witnesses(result)[1:]``: the witness point on the link (shape 2) and the normal.

    The same values without the object's witness point, read only where coal's normal is
    undefined (:func:`~wbqp.constraints._common.witnesses`).
    """
    p2 = result.getNearestPoint2()
    if type(p2) is not np.ndarray or p2.dtype != np.float64 or not p2.flags.owndata:
        p2 = np.array(p2, dtype=float)  # a copy of our own (coal returns one)
    n0, n1, n2 = np.asarray(result.normal, dtype=float).tolist()
    length = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if not math.isfinite(length) or length < 1e-12:
        return witnesses(result)[1:]
    return p2, np.array((n0 / length, n1 / length, n2 / length))


def _clearance_gradient(
    robot: Robot,
    q: FloatArray,
    n_ext: int,
    geometry: LinkGeometry,
    witness: FloatArray,
    normal: FloatArray,
    update: bool,
) -> FloatArray:
    if update:
        robot.update(q)
    gradient = np.zeros(n_ext)
    gradient[: robot.nv] = directional_point_gradient(robot, geometry, witness, normal)
    return gradient
