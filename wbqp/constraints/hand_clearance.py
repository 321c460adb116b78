"""Hand-to-hand clearance: every geometry of one hand against every geometry of the other."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import numpy as np

from .._validate import FloatArray, as_scalar
from ..errors import InvalidInput, UnknownFrame
from ..model import kernels
from ..model.grasp import Grasp
from ..model.robot import Robot
from ..model.state import SystemState
from ..tasks.base import TaskRows
from ._common import (
    DistanceQuery,
    LinkGeometry,
    check_dt,
    check_gain,
    directional_point_gradients,
    geometry_transform,
    instance_key,
    inverse_distance_cost,
    link_pair_gradient,
    memo_key,
    robot_geometries,
    select_geometries,
)
from .base import Constraint
from .finger_distance import PairDistance


def hand_geometries(robot: Robot, palm: str) -> tuple[LinkGeometry, ...]:
    """The geometries of a hand: those on the palm's joint and on every joint after it.

    That is the palm body (on Alex the gripper-yaw link, the wrist flange and the palm
    ``*_thumb_base``) and every finger link, pads included.

    Raises:
        UnknownFrame: if ``palm`` is not one of the robot's palms.
        InvalidInput: if the robot has no collision model.
    """
    if palm not in robot.palms:
        raise UnknownFrame(palm, robot.palms)
    joint = int(robot.model.frames[robot.frame_id(palm)].parentJoint)
    supports = robot.model.supports
    return tuple(
        g
        for g in robot_geometries(robot)
        if g.joint > 0 and joint in [int(j) for j in supports[g.joint]]
    )


SCREEN_MARGIN = 1e-6
"""Slack (m) of both screens: a pair within ``d_s`` plus this by a bound is queried (coal's
GJK may put a distance up to its tolerance below the exact one)."""


class HandClearance(Constraint):
    """Keep two groups of geometries (by default the two hands) at least ``d_min`` apart.

    For every pair ``(g1, g2)``, ``g1`` of the first group and ``g2`` of the second,
    ``d`` is coal's signed distance between their collision shapes (negative when they
    overlap), ``w1``, ``w2`` its witness points and ``n`` the unit normal from ``g1`` to
    ``g2``; ``dd/dq = n^T (J_p(w2) - J_p(w1))`` (exact where the witnesses are unique, as on
    capsules; the profile's ``[collision]`` shapes make the queries fast: see
    :mod:`wbqp.model.collision`). ``eta`` columns are zero.

    Hard rows, one per pair with ``d < d_min + influence``:
    ``n^T (J_p(w2) - J_p(w1)) qdot >= -gain (d - d_min) / dt``.

    Cost (the form of eqs. 28-29 with ``d_s = d_min + influence``): ``c = k (d_s - d)/d^2``
    for ``d <= d_s``, else 0, summed over pairs; below ``cost_floor`` continued along its
    tangent (finite, C1).

    Pairs whose bounding spheres (of each shape's local AABB) are farther apart than
    ``d_s`` are not queried, nor are those whose boxes (each shape's local AABB, placed with
    its link) are farther apart than ``d_s`` along one of their six face normals (a lower
    bound of the distance of two boxes, and so of the shapes inside them): their distance
    exceeds ``d_s``, so they have neither a row nor a cost (the screening changes no row).

    Args:
        min_distance: ``d_min`` (m), >= 0.
        influence: Distance beyond ``d_min`` where rows and cost start (m), > 0.
        gain: Damper gain in (0, 1].
        groups: Two sequences of geometry-object or link names; default: the geometries of
            the robot's two palms' hands (:func:`hand_geometries`).
        weight: ``gamma_c`` in ``C_Sigma`` (eq. 15).
        k: Cost gain (m).
        name: Name in the stack.
        cost_floor: Distance below which the cost is linearly extended (m), > 0.

    Raises:
        InvalidInput: on a negative distance, a non-positive influence, a gain outside
            (0, 1], or (at first use) a robot without two palms when ``groups`` is None.
        UnknownFrame: (at first use) on a name that is not in the collision model.
    """

    def __init__(
        self,
        min_distance: float = 0.005,
        influence: float = 0.01,
        gain: float = 0.2,
        groups: tuple[Sequence[str], Sequence[str]] | None = None,
        weight: float = 1.0,
        k: float = 1e-3,
        name: str = "hand_clearance",
        cost_floor: float = 1e-4,
    ):
        super().__init__(name, weight)
        self.min_distance = as_scalar(f"{name}.min_distance", min_distance, nonnegative=True)
        self.influence = as_scalar(f"{name}.influence", influence, positive=True)
        self.gain = check_gain(f"{name}.gain", gain)
        self.k = as_scalar(f"{name}.k", k, nonnegative=True)
        self.cost_floor = as_scalar(f"{name}.cost_floor", cost_floor, positive=True)
        if self.cost_floor >= self.min_distance + self.influence:
            raise InvalidInput(
                f"{name}.cost_floor must be below min_distance + influence, got {self.cost_floor}"
            )
        if groups is not None and len(groups) != 2:
            raise InvalidInput(f"{name}.groups must be two sequences of names, got {groups!r}")
        self.groups = (
            None if groups is None else (tuple(map(str, groups[0])), tuple(map(str, groups[1])))
        )
        self._query = DistanceQuery()
        self._serial = instance_key()
        self._plan_for: Robot | None = None
        self._pairs: tuple[tuple[LinkGeometry, LinkGeometry], ...] = ()
        self._geometries: tuple[LinkGeometry, ...] = ()
        self._pair_index: tuple[np.ndarray, np.ndarray] = (np.zeros(0, int), np.zeros(0, int))
        self._joints: tuple[int, ...] = ()  # the geometries' parent joints, each once
        self._joint_slot: np.ndarray = np.zeros(0, int)  # per geometry: its joint's index there
        self._local_centres: FloatArray = np.zeros((0, 3))  # bounding centres, joint frames
        self._local_axes: FloatArray = np.zeros((0, 3, 3))  # box axes (columns), joint frames
        self._half_extents: FloatArray = np.zeros((0, 3))  # the boxes' half extents
        self._radii: FloatArray = np.zeros(0)  # the bounding spheres' radii

    @property
    def safety_distance(self) -> float:
        """``d_s = min_distance + influence`` (m) of the cost."""
        return self.min_distance + self.influence

    # -------------------------------------------------------------------------------- plan

    def pair_geometries(self, robot: Robot) -> tuple[tuple[LinkGeometry, LinkGeometry], ...]:
        """Every ``(g1, g2)`` pair checked (resolved once per robot)."""
        self._plan(robot)
        return self._pairs

    def _plan(self, robot: Robot) -> None:
        if self._plan_for is robot:
            return
        if self.groups is None:
            if len(robot.palms) != 2:
                raise InvalidInput(
                    f"{self.name}: the default groups are the hands of two palms; robot "
                    f"{robot.name!r} has {len(robot.palms)} ({', '.join(robot.palms)}): "
                    f"pass groups="
                )
            first, second = (hand_geometries(robot, palm) for palm in robot.palms)
        else:
            first, second = (tuple(select_geometries(robot, list(g))) for g in self.groups)
        shared = {g.name for g in first} & {g.name for g in second}
        if shared:
            raise InvalidInput(f"{self.name}: geometries in both groups: {sorted(shared)}")
        geometries = (*first, *second)
        bounds = np.zeros((len(geometries), 4))
        for row, g in enumerate(geometries):
            g.shape.computeLocalAABB()
            bounds[row, :3] = np.asarray(g.shape.aabb_center, dtype=float)
            bounds[row, 3] = float(g.shape.aabb_radius)
        pairs = list(itertools.product(range(len(first)), range(len(first), len(geometries))))
        self._geometries = geometries
        # the bounding spheres' centres in their joints' frames, and each geometry's joint
        joints = sorted({g.joint for g in geometries})
        self._joints = tuple(joints)
        self._joint_slot = np.array([joints.index(g.joint) for g in geometries], dtype=np.intp)
        self._local_centres = np.array(
            [
                g.placement.rotation @ b[:3] + g.placement.translation
                for g, b in zip(geometries, bounds)
            ]
        ).reshape(-1, 3)
        self._local_axes = np.array([g.placement.rotation for g in geometries]).reshape(-1, 3, 3)
        self._half_extents = np.array(
            [
                (np.asarray(g.shape.aabb_local.max_) - np.asarray(g.shape.aabb_local.min_)) / 2.0
                for g in geometries
            ]
        ).reshape(-1, 3)
        self._radii = bounds[:, 3].copy()
        self._pairs = tuple((geometries[a], geometries[b]) for a, b in pairs)
        self._pair_index = (
            np.array([a for a, _ in pairs], dtype=np.intp),
            np.array([b for _, b in pairs], dtype=np.intp),
        )
        self._plan_for = robot

    # ---------------------------------------------------------------------------- distances

    def distances(self, grasp: Grasp, state: SystemState) -> tuple[PairDistance, ...]:
        """The pairs within ``d_s`` of each other by their bounding spheres (cached in state).

        Each has its signed distance, normal and (lazy) gradient over ``q~``; the pairs not
        listed are farther apart than ``d_s``.
        """
        return state.memo(
            memo_key(self, self._serial),
            grasp,
            lambda: self._distances(grasp, state),
            object_free=True,
        )

    def _distances(self, grasp: Grasp, state: SystemState) -> tuple[PairDistance, ...]:
        robot = grasp.robot
        self._plan(robot)
        robot.update(state.q)
        if not self._pairs:
            return ()
        placements = np.array([robot.data.oMi[j].homogeneous for j in self._joints])
        reach = self.safety_distance + SCREEN_MARGIN
        a_index, b_index = self._pair_index
        if kernels.ENABLED:
            candidates = kernels.box_screen(
                placements, self._joint_slot, self._local_centres, self._local_axes,
                self._half_extents, self._radii, a_index, b_index, reach,
            )  # fmt: skip
        else:
            candidates = self._screen(placements, reach)
        transforms: dict[int, Any] = {}  # coal placements of the near pairs' geometries
        out = []
        q, n_ext = state.q, grasp.n
        for pair in candidates.tolist():
            a, b = int(a_index[pair]), int(b_index[pair])
            g1, g2 = self._geometries[a], self._geometries[b]
            for k, g in ((a, g1), (b, g2)):
                if k not in transforms:
                    transforms[k] = geometry_transform(robot, g)[0]
            d, w1, w2, n = self._query(g1.shape, transforms[a], g2.shape, transforms[b])
            out.append(
                _HandPair(
                    f"{g1.name}/{g2.name}",
                    d,
                    self.safety_distance,
                    n,
                    partial(link_pair_gradient, robot, q, n_ext, g1, w1, g2, w2, n),
                    (g1.joint, g2.joint, w1, w2),
                )
            )
        # gradients stay lazy (a cost-only state never needs them)
        return tuple(out)

    def _screen(self, placements: FloatArray, reach: float) -> np.ndarray:
        """The pairs (indices, ascending) the spheres and then the boxes keep within ``reach``.

        The reference of :func:`~wbqp.model.kernels.box_screen` (numpy).
        """
        slot = self._joint_slot
        a_index, b_index = self._pair_index
        centres = (
            np.einsum("gij,gj->gi", placements[slot, :3, :3], self._local_centres)
            + placements[slot, :3, 3]
        )
        gaps = np.linalg.norm(centres[a_index] - centres[b_index], axis=1)
        near = gaps - self._radii[a_index] - self._radii[b_index] <= reach
        candidates = np.flatnonzero(near)
        if candidates.size:  # then the boxes' face normals
            axes = np.einsum("gij,gjk->gik", placements[slot, :3, :3], self._local_axes)
            gaps = _box_gaps(
                axes, centres, self._half_extents, a_index[candidates], b_index[candidates]
            )
            candidates = candidates[gaps <= reach]
        return candidates

    # ----------------------------------------------------------------------------- contract

    def compute_rows(self, grasp: Grasp, state: SystemState, dt: float) -> TaskRows:
        """``n^T (J_p(w2) - J_p(w1)) q~dot >= -gain (d - d_min)/dt`` for pairs within ``d_s``."""
        dt = check_dt(dt)
        close = [p for p in self.distances(grasp, state) if p.distance < self.safety_distance]
        pending = [p for p in close if isinstance(p, _HandPair) and p._gradient is None]
        if pending:  # every close pair's gradient in two products (the same values)
            robot = grasp.robot
            robot.update(state.q)
            normals = [p.normal for p in pending]
            second = directional_point_gradients(
                robot, [p.witnesses[1] for p in pending], [p.witnesses[3] for p in pending], normals
            )
            first = directional_point_gradients(
                robot, [p.witnesses[0] for p in pending], [p.witnesses[2] for p in pending], normals
            )
            for p, row in zip(pending, second - first):
                gradient = np.zeros(grasp.n)
                gradient[: robot.nv] = row
                p._gradient = gradient
        A = np.array([p.gradient for p in close]).reshape(len(close), grasp.n)
        lower = np.array([-self.gain * (p.distance - self.min_distance) / dt for p in close])
        return TaskRows(A, lower.reshape(len(close)), np.full(len(close), np.inf))

    def cost(self, grasp: Grasp, state: SystemState) -> float:
        """``sum k (d_s - d)/d^2`` over pairs with ``d <= d_s`` (eqs. 28-29 form)."""
        d = np.array([p.distance for p in self.distances(grasp, state)])
        value, _ = inverse_distance_cost(d, self.safety_distance, self.k, self.cost_floor)
        return float(value.sum())

    def cost_gradient(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Gradient (n,), exact for the witness-point model: ``sum c'(d) dd/dq~``."""
        pairs = self.distances(grasp, state)
        d = np.array([p.distance for p in pairs])
        _, slope = inverse_distance_cost(d, self.safety_distance, self.k, self.cost_floor)
        gradient = np.zeros(grasp.n)
        for s, p in zip(slope, pairs):
            if s != 0.0:
                gradient += float(s) * p.gradient
        return gradient

    def smallest(self, grasp: Grasp, state: SystemState) -> PairDistance | None:
        """The closest queried pair (None when every pair is farther than ``d_s``)."""
        pairs = self.distances(grasp, state)
        return min(pairs, key=lambda p: p.distance) if pairs else None


class _HandPair(PairDistance):
    """A :class:`PairDistance` that keeps its witnesses for the batched gradients."""

    __slots__ = ("witnesses",)

    def __init__(
        self,
        label: str,
        distance: float,
        safety: float,
        normal: FloatArray,
        make_gradient: Callable[[bool], FloatArray],
        witnesses: tuple[int, int, FloatArray, FloatArray],
    ):
        super().__init__(label, distance, safety, normal, make_gradient)
        self.witnesses = witnesses  # (joint 1, joint 2, w1, w2)


def _box_gaps(
    axes: FloatArray, centres: FloatArray, half: FloatArray, a: np.ndarray, b: np.ndarray
) -> FloatArray:
    """A lower bound of the distance of boxes ``a[p]`` and ``b[p]`` for every pair ``p``.

    Box ``g`` has centre ``centres[g]``, axes the columns of ``axes[g]`` and half extents
    ``half[g]`` (world). Along a unit axis ``L`` two boxes are at least ``|L.t| - r_1 - r_2``
    apart (``t`` between the centres, ``r = sum_i h_i |L.a_i|`` a box's half width along
    ``L``); the bound is the largest over the six face normals (0 or less: they may touch).
    """
    A1, A2 = axes[a], axes[b]
    h1, h2 = half[a], half[b]
    t = centres[b] - centres[a]
    C = np.abs(np.einsum("pji,pjk->pik", A1, A2))  # |a_i . b_k|
    along_1 = np.abs(np.einsum("pji,pj->pi", A1, t)) - h1 - np.einsum("pik,pk->pi", C, h2)
    along_2 = np.abs(np.einsum("pjk,pj->pk", A2, t)) - h2 - np.einsum("pik,pi->pk", C, h1)
    gaps: FloatArray = np.maximum(along_1.max(axis=1), along_2.max(axis=1))
    return gaps
