"""Finger-finger distances: velocity-damper rows and the cost of eqs. 28-29."""

from __future__ import annotations

import itertools
import math
import weakref
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, NamedTuple

import numpy as np

from .._validate import FloatArray, as_scalar
from ..errors import InvalidInput, UnknownFrame
from ..model.grasp import Grasp
from ..model.robot import Robot
from ..model.state import SystemState
from ..tasks.base import TaskRows
from ._common import (
    DistanceQuery,
    LazyDistance,
    LinkGeometry,
    check_dt,
    check_gain,
    finger_joints,
    finger_link_geometries,
    geometry_transform,
    instance_key,
    inverse_distance_cost,
    link_pair_gradient,
    memo_key,
)
from .base import Constraint

CAN_MEET = "can_meet"
"""``FingerDistance(pairs=CAN_MEET)``: the fingertip pairs :func:`tip_pairs_that_can_meet`."""

_GRID_SAMPLES = {1: 201, 2: 35, 3: 12}  # samples per joint of a finger with 1, 2, 3 own joints
_TIP_SAMPLES: weakref.WeakKeyDictionary[Robot, dict[tuple[str, str], Any]] = (
    weakref.WeakKeyDictionary()
)  # per robot: (tip, palm) -> _tip_samples, (tip, tip) -> _closest_bound (distance-free)


class PairDistance(LazyDistance):
    """Distance of one pair at one state; its gradient is computed on first access.

    Attributes:
        label: ``"tip_1/tip_3"`` or ``"A_finger1_link_2_0/B_finger2_link_2_0"``.
        distance: ``d`` (m), signed for link capsules (negative when they overlap).
        safety: Safety distance of the pair (m).
        normal: Unit vector ``n`` along which ``d`` grows (world).
    """

    __slots__ = ("label", "safety")

    def __init__(
        self,
        label: str,
        distance: float,
        safety: float,
        normal: FloatArray,
        make_gradient: Callable[[bool], FloatArray] | None,
    ):
        super().__init__(distance, normal, make_gradient)
        self.label = label
        self.safety = safety

    def __repr__(self) -> str:
        return f"PairDistance({self.label!r}, distance={self.distance:.6g})"


class FingerDistance(Constraint):
    """Keep fingertips (and optionally finger links) of different fingers apart.

    For a pair of fingertips ``a``, ``b`` (pad centres, ``Robot.frame_position``),
    ``d = |p_a - p_b|`` and ``n = (p_a - p_b) / d``; ``dd/dq = n^T (J_p(a) - J_p(b))``.

    Hard rows (velocity damper), one per pair with ``d < d_s + influence_margin``:
    ``n^T (J_p(a) - J_p(b)) qdot >= -gain (d - d_s) / dt``: the pair may approach the safety
    distance by at most the fraction ``gain`` of the remaining gap per control period, and
    is pushed apart (positive lower bound) once inside it. ``eta`` columns are zero.

    Cost (eqs. 28-29): ``c = k (d_s - d) / d^2`` for ``d <= d_s``, else 0, summed over pairs;
    continuous at ``d_s`` (where ``c = 0``). Below ``cost_floor`` it continues along its
    tangent (finite, C1) instead of the pole at ``d = 0``. Gradient:
    ``dc/dd = k (d - 2 d_s) / d^3`` times ``dd/dq~``.

    With ``use_link_capsules``, every pair of finger links (pads excluded) on different
    fingers also gets a row and a cost of the same form with ``link_safety_distance``:
    ``d`` is coal's signed distance between the links' capsules (the URDF cylinders with
    hemispherical ends), ``n`` its normal and the rows use the point Jacobians of the witness
    points. Pairs of links hinged at the same joint (the two proximal links of one palm,
    which always touch) are skipped. The gradient is exact for the witness-point model
    (``dd = n^T (v_w1 - v_w2)``, exact where the witness points are unique).

    Which pairs: by default every pair of ``robot.fingertips`` (45 for Alex's 10 tips).
    ``pairs="can_meet"`` keeps the pairs that can ever come within ``d_s +
    influence_margin`` (:func:`tip_pairs_that_can_meet`): every pair of tips on different
    hands (the arms can bring any two together), and the pairs on one hand whose fingers'
    own joints can bring them that close. The others never get a row or a cost, so the
    result is the same with less work. On Alex the pad centres of two non-thumb fingers of
    one hand stay at least 15.6 mm apart (1-DOF coupled fingers in parallel planes, 22 mm
    apart at the knuckles; 14.7 mm is the sampled bound) while the thumb reaches every
    finger's pad (0.5-1 mm; 7-13 mm for the pinky): with ``d_s + influence_margin`` at most
    14.7 mm the 12 finger-finger pairs of the two hands drop, leaving 33 (25 across the
    hands, 8 thumb-finger). Keep ``d_s`` below 15.6 mm there with either choice: neighbouring
    fingers cannot move apart, so a larger ``d_s`` gives them rows that cannot be met.

    Args:
        pairs: Fingertip frame pairs, or ``"can_meet"``; default: every pair of
            ``robot.fingertips``.
        safety_distance: ``d_s`` (m) of the fingertip pairs, > 0 (CASE_STUDY: 0.05).
        k: Cost gain (m), eqs. 28-29.
        gain: Damper gain in (0, 1].
        weight: ``gamma_c`` in ``C_Sigma`` (eq. 15).
        use_link_capsules: Also constrain finger-link capsules of different fingers.
        name: Name in the stack.
        influence_margin: A pair gets a row when ``d < d_s + influence_margin`` (m), >= 0.
        link_safety_distance: Safety distance of link capsules (m), > 0.
        cost_floor: Distance below which the cost is linearly extended (m), in (0, d_s).

    Raises:
        InvalidInput: on a non-positive distance or gain, a pair of a frame with itself.
        UnknownFrame: (at the first use) on a pair naming a frame that is not a fingertip.
    """

    def __init__(
        self,
        pairs: Sequence[tuple[str, str]] | str | None = None,
        safety_distance: float = 0.05,
        k: float = 1.0,
        gain: float = 0.2,
        weight: float = 1.0,
        use_link_capsules: bool = False,
        name: str = "finger_distance",
        influence_margin: float = 0.02,
        link_safety_distance: float = 0.005,
        cost_floor: float = 1e-3,
    ):
        super().__init__(name, weight)
        if isinstance(pairs, str) and pairs != CAN_MEET:
            raise InvalidInput(
                f"{name}.pairs must be pairs of fingertips, {CAN_MEET!r} or None, got {pairs!r}"
            )
        self.can_meet = pairs == CAN_MEET
        self.pairs = (
            None
            if pairs is None or isinstance(pairs, str)
            else tuple((str(a), str(b)) for a, b in pairs)
        )
        for a, b in self.pairs or ():
            if a == b:
                raise InvalidInput(f"{name}: pair ({a!r}, {b!r}) names one frame twice")
        self.safety_distance = as_scalar(f"{name}.safety_distance", safety_distance, positive=True)
        self.k = as_scalar(f"{name}.k", k, nonnegative=True)
        self.gain = check_gain(f"{name}.gain", gain)
        self.use_link_capsules = bool(use_link_capsules)
        self.influence_margin = as_scalar(
            f"{name}.influence_margin", influence_margin, nonnegative=True
        )
        self.link_safety_distance = as_scalar(
            f"{name}.link_safety_distance", link_safety_distance, positive=True
        )
        self.cost_floor = as_scalar(f"{name}.cost_floor", cost_floor, positive=True)
        if self.cost_floor >= min(self.safety_distance, self.link_safety_distance):
            raise InvalidInput(
                f"{name}.cost_floor must be below the safety distances, got {self.cost_floor}"
            )
        self._query = DistanceQuery()
        self._serial = instance_key()
        self._plan_for: Robot | None = None
        self._tip_pairs: tuple[tuple[str, str], ...] = ()
        self._tip_frames: tuple[int, ...] = ()  # frame ids of the tips of the pairs
        # per tip pair: the indices of its tips in _tip_frames, and its label
        self._pair_tips: tuple[tuple[int, ...], tuple[int, ...]] = ((), ())
        self._tip_labels: tuple[str, ...] = ()
        self._pair_frames: tuple[tuple[int, int], ...] = ()  # frame ids of each pair's tips
        self._link_pairs: tuple[tuple[LinkGeometry, LinkGeometry], ...] = ()

    # -------------------------------------------------------------------------------- plan

    def _plan(self, robot: Robot) -> None:
        if self._plan_for is robot:
            return
        if self.can_meet:
            tip_pairs = tip_pairs_that_can_meet(robot, self.safety_distance + self.influence_margin)
        elif self.pairs is None:
            tip_pairs = tuple(itertools.combinations(robot.fingertips, 2))
        else:
            for a, b in self.pairs:
                for tip in (a, b):
                    if tip not in robot.fingertips:
                        raise UnknownFrame(tip, robot.fingertips)
            tip_pairs = self.pairs
        link_pairs: list[tuple[LinkGeometry, LinkGeometry]] = []
        if self.use_link_capsules:
            links = finger_link_geometries(robot, capsules=True)
            parents = robot.model.parents
            for g1, g2 in itertools.combinations(links, 2):
                if g1.finger == g2.finger:
                    continue
                if int(parents[g1.joint]) == int(parents[g2.joint]):
                    continue  # both hinged at the same body: they touch at the hinge
                link_pairs.append((g1, g2))
        self._tip_pairs, self._link_pairs = tip_pairs, tuple(link_pairs)
        tips = sorted({tip for pair in tip_pairs for tip in pair})
        self._tip_frames = tuple(robot.frame_id(tip) for tip in tips)
        self._pair_tips = (
            tuple(tips.index(a) for a, _ in tip_pairs),
            tuple(tips.index(b) for _, b in tip_pairs),
        )
        self._tip_labels = tuple(f"{a}/{b}" for a, b in tip_pairs)
        self._pair_frames = tuple((robot.frame_id(a), robot.frame_id(b)) for a, b in tip_pairs)
        self._plan_for = robot

    def distances(self, grasp: Grasp, state: SystemState) -> tuple[PairDistance, ...]:
        """Distances and their gradients over ``q~`` of every pair (cached in ``state``)."""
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
        q, n_ext = state.q, grasp.n
        out: list[PairDistance] = []
        if self._tip_pairs:  # every tip pair: p_a - p_b, |p_a - p_b| (Python floats: faster
            # than array operations for the planar robot's 6 pairs, as fast for Alex's 33-45)
            positions = [robot._frame(f)[1].tolist() for f in self._tip_frames]
            safety = self.safety_distance
            measured = _TipPairState(robot, q, n_ext)
            pairs = zip(self._tip_labels, self._pair_frames, *self._pair_tips)
            for label, frames, i, j in pairs:
                (a0, a1, a2), (b0, b1, b2) = positions[i], positions[j]
                x, y, z = a0 - b0, a1 - b1, a2 - b2
                d = math.sqrt(x * x + y * y + z * z)
                n = np.array((x / d, y / d, z / d) if d > 1e-12 else (1.0, 0.0, 0.0))
                out.append(_TipPair(label, d, safety, n, measured, frames))
        if self._link_pairs:
            transforms = {}
            for pair in self._link_pairs:
                for g in pair:
                    if g.index not in transforms:
                        transforms[g.index] = geometry_transform(robot, g)[0]
            for g1, g2 in self._link_pairs:
                d, w1, w2, n = self._query(
                    g1.shape, transforms[g1.index], g2.shape, transforms[g2.index]
                )
                out.append(
                    PairDistance(
                        f"{g2.name}/{g1.name}",
                        d,
                        self.link_safety_distance,
                        n,
                        partial(link_pair_gradient, robot, q, n_ext, g1, w1, g2, w2, n),
                    )
                )
        # The gradients stay lazy: a state whose cost alone is asked for (the sequencer's
        # predicted and re-insertion states) never needs them; rows and cost gradients
        # compute them on first access (updating the robot to state.q if it has moved).
        return tuple(out)

    # ----------------------------------------------------------------------------- contract

    def compute_rows(self, grasp: Grasp, state: SystemState, dt: float) -> TaskRows:
        """``dd/dq~ . q~dot >= -gain (d - d_s)/dt`` for every pair closer than the influence."""
        dt = check_dt(dt)
        close = [
            p for p in self.distances(grasp, state) if p.distance < p.safety + self.influence_margin
        ]
        A = np.array([p.gradient for p in close]).reshape(len(close), grasp.n)
        lower = np.array([-self.gain * (p.distance - p.safety) / dt for p in close])
        return TaskRows(A, lower.reshape(len(close)), np.full(len(close), np.inf))

    def cost(self, grasp: Grasp, state: SystemState) -> float:
        """``sum k (d_s - d)/d^2`` over pairs with ``d <= d_s`` (eqs. 28-29)."""
        return float(self._costs(grasp, state)[1].sum())

    def cost_gradient(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Exact gradient over ``q~`` (n,): ``sum dc/dd * dd/dq~``."""
        pairs, _, slope = self._costs(grasp, state)
        gradient = np.zeros(grasp.n)
        for p, s in zip(pairs, slope):
            if s != 0.0:
                gradient += float(s) * p.gradient
        return gradient

    def _costs(
        self, grasp: Grasp, state: SystemState
    ) -> tuple[tuple[PairDistance, ...], FloatArray, FloatArray]:
        pairs = self.distances(grasp, state)
        d = np.array([p.distance for p in pairs])
        safety = np.array([p.safety for p in pairs])
        value, slope = inverse_distance_cost(d, safety, self.k, self.cost_floor)
        return pairs, value, slope


class _TipPairState(NamedTuple):
    """The state the tip pairs of one :meth:`FingerDistance.distances` call were measured at."""

    robot: Robot
    q: FloatArray
    n_ext: int


class _TipPair(PairDistance):
    """A fingertip pair: its gradient ``n^T (J_p(a) - J_p(b))`` from the tips' frames."""

    __slots__ = ("_frames", "_state")

    def __init__(
        self,
        label: str,
        distance: float,
        safety: float,
        normal: FloatArray,
        state: _TipPairState,
        frames: tuple[int, int],
    ):
        # every slot set here, not through the base classes' __init__: a tick builds 6
        # (planar) to 45 (Alex) of these, and the chain of calls was most of their cost
        self.distance = distance
        self.normal = normal
        self._make_gradient = None
        self._gradient = None
        self.label = label
        self.safety = safety
        self._state = state
        self._frames = frames

    def evaluate_gradient(self, update: bool = True) -> FloatArray:
        """The gradient, computed once (``update=False``: the robot is at this state)."""
        if self._gradient is None:
            robot, q, n_ext = self._state
            if update:
                robot.update(q)
            gradient = np.zeros(n_ext)
            a, b = self._frames
            J_a, J_b = robot._frame(a)[2], robot._frame(b)[2]
            gradient[: robot.nv] = self.normal @ (J_a[:3] - J_b[:3])
            self._gradient = gradient
        return self._gradient


def tip_pairs_that_can_meet(
    robot: Robot, distance: float, tips: Sequence[str] | None = None
) -> tuple[tuple[str, str], ...]:
    """The fingertip pairs that can come closer than ``distance`` (``combinations`` order).

    Two tips on different palms (or without a palm) can always meet: the arms move them.
    Two tips of one palm move relative to it only with their fingers' own joints (the tip
    chain less the palm's, :func:`~wbqp.constraints._common.finger_joints`), so their
    distance is a function of those joints alone: it is sampled on a grid of each finger's
    joint box (201 samples for one own joint, 35 x 35 for two, 12^3 for three; a finger with
    more is not sampled and its pairs are kept) in the palm frame, and the pair is kept
    unless the smallest sampled distance, less the grid's resolution (half the longest
    step between neighbouring samples of each finger, first order), is at least
    ``distance``.

    Args:
        robot: The robot.
        distance: The distance (m) the pair must be able to come within.
        tips: The fingertips to pair (default: ``robot.fingertips``).

    Raises:
        UnknownFrame: for a tip that is not one of the robot's fingertips.
    """
    tips = tuple(robot.fingertips if tips is None else tips)
    for tip in tips:
        if tip not in robot.fingertips:
            raise UnknownFrame(tip, robot.fingertips)
    samples = _TIP_SAMPLES.setdefault(robot, {})
    kept = []
    for a, b in itertools.combinations(tips, 2):
        palm = robot.palm_of(a)
        if palm is None or palm != robot.palm_of(b):
            kept.append((a, b))
            continue
        if (a, b) not in samples:
            samples[a, b] = _closest_bound(robot, samples, a, b, palm)
        if samples[a, b] < distance:
            kept.append((a, b))
    return tuple(kept)


def _closest_bound(
    robot: Robot, samples: dict[tuple[str, str], Any], a: str, b: str, palm: str
) -> float:
    """A lower bound (m, first order) of the distance two tips of one palm can reach."""
    for tip in (a, b):
        if (tip, palm) not in samples:
            samples[tip, palm] = _tip_samples(robot, tip, palm)
    sa, sb = samples[a, palm], samples[b, palm]
    if sa is None or sb is None:
        return -math.inf
    pa, pb = sa[0], sb[0]
    squares = (pa * pa).sum(axis=1)[:, None] + (pb * pb).sum(axis=1)[None, :] - 2.0 * pa @ pb.T
    return math.sqrt(max(float(squares.min()), 0.0)) - sa[1] - sb[1]


def _tip_samples(robot: Robot, tip: str, palm: str) -> tuple[FloatArray, float] | None:
    """Tip positions in the palm frame over a grid of the finger's own joints, and more.

    Returns ``(points (N, 3), resolution)``: the resolution bounds (to first order) how far
    a tip position between samples is from the nearest sample (m); None when the finger
    is not sampled (no own joint, more than three, or unbounded ones).
    """
    import pinocchio as pin

    own = sorted(finger_joints(robot, tip))
    q_of_v = dict(zip(robot.scalar_joints[1].tolist(), robot.scalar_joints[0].tolist()))
    if not own or len(own) > 3 or any(v not in q_of_v for v in own):
        return None
    per_joint = _GRID_SAMPLES[len(own)]
    axes = [
        np.linspace(robot.lower_limits[q_of_v[v]], robot.upper_limits[q_of_v[v]], per_joint)
        for v in own
    ]
    if not all(np.all(np.isfinite(axis)) for axis in axes):
        return None
    model, data = robot.model, robot.model.createData()
    tip_id, palm_id = robot.frame_id(tip), robot.frame_id(palm)
    q = robot.default_posture()
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(own))
    points = np.empty((grid.shape[0], 3))
    for row, values in enumerate(grid):
        for v, value in zip(own, values):
            q[q_of_v[v]] = value
        pin.framesForwardKinematics(model, data, robot.model_configuration(q))
        placement = data.oMf[palm_id].actInv(data.oMf[tip_id])
        points[row] = placement.translation
    shaped = points.reshape(*(per_joint,) * len(own), 3)
    step = 0.0
    for axis in range(len(own)):
        moves = np.diff(shaped, axis=axis)
        step = max(step, float(np.sqrt((moves * moves).sum(axis=-1)).max()))
    # a point of a cell lies within half its longest diagonal of a corner (first order)
    return points, 0.5 * step * math.sqrt(len(own))
