"""Distance constraints in 3-D on Alex: fingertips, finger links to the object, hand to hand.

Alex is loaded with its profile: coupled fingers (29 controller coordinates) and the
simplified collision shapes of its ``[collision]`` section (finger-link capsules, convex
hulls elsewhere; their error bounds are tests/model/test_collision_shapes.py's). Every
gradient is checked by central differences that move the actuated coordinates with the
robot's ``integrate`` (``Grasp.integrate``), on the sphere grasp of the default posture
and the spheroid hand-over placement B (ALEX.md sections 2 and 6), where the hands are
close (ALEX.md: 8.0 mm between ``Left_ring_L2`` and ``Right_thumb_L2`` on convex hulls).
"""

from __future__ import annotations

import itertools
import warnings

import coal
import numpy as np
import pytest

from tests.constraints.test_finger_distance import scalar_pair
from tests.model.test_grasp_3d import setup
from wbqp.constraints import (
    FingerDistance,
    HandClearance,
    JointLimits,
    ObjectClearance,
    hand_geometries,
    tip_pairs_that_can_meet,
)
from wbqp.constraints._common import geometry_transform
from wbqp.control import Controller, TaskStack
from wbqp.errors import InvalidInput, UnknownFrame, UnknownRobot
from wbqp.model.grasp import Grasp
from wbqp.model.robot import Robot
from wbqp.tasks import FingertipPositionTask, ObjectPoseTask, PostureTask

STEP = 1e-6
SIDES = ("Left", "Right")
FINGERS = ("index", "middle", "ring", "pinky")
TIPS = tuple(f"{s}_{f}_anchor" for s in SIDES for f in ("thumb", *FINGERS))
SAME_HAND_FINGER_PAIRS = {
    (f"{s}_{a}_anchor", f"{s}_{b}_anchor")
    for s in SIDES
    for a, b in itertools.combinations(FINGERS, 2)
}


@pytest.fixture(scope="module")
def alex() -> Robot:
    """Alex with its profile and simplified collision shapes, one per module."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return Robot.load("alex_psyonic_hands")
    except UnknownRobot:
        pytest.skip("example-robot-data (alex_psyonic_hands) is not installed")


@pytest.fixture(scope="module")
def sphere_grasp(alex):
    return setup(alex, "sphere")


@pytest.fixture(scope="module")
def spheroid_grasp(alex):
    return setup(alex, "spheroid")


@pytest.fixture
def sphere(sphere_grasp):
    return sphere_grasp[0], sphere_grasp[1].replace()


@pytest.fixture
def spheroid(spheroid_grasp):
    return spheroid_grasp[0], spheroid_grasp[1].replace()


@pytest.fixture(params=["sphere", "spheroid"])
def case(request, sphere, spheroid):
    """(grasp, state) with an empty cache: constraints cache by ``id``, which is reused."""
    grasp, state = sphere if request.param == "sphere" else spheroid
    return grasp, state.replace()


def central_difference(grasp, state, function):
    """d function / d q~ (k, n) by central differences, ``q_a`` moved with ``integrate``."""
    columns = []
    for j in range(grasp.n):
        step = np.zeros(grasp.n)
        step[j] = STEP
        plus = np.atleast_1d(function(grasp.integrate(state, step)))
        minus = np.atleast_1d(function(grasp.integrate(state, -step)))
        columns.append((plus - minus) / (2.0 * STEP))
    return np.stack(columns, axis=-1)


def assert_gradients(grasp, state, items, distances_at, tolerance=1e-6):
    """Each item's ``gradient`` against central differences of its distance (by label)."""
    labels = [item.label if hasattr(item, "label") else item.link for item in items]
    fd = central_difference(grasp, state, lambda s: np.array(distances_at(s, labels)))
    for row, item in zip(fd, items):
        error = np.abs(item.gradient - row).max()
        assert error <= tolerance * max(1.0, float(np.abs(row).max())), labels
        assert np.all(item.gradient[grasp.robot.nv :] == 0.0)
    return fd


# ---------------------------------------------------------------------- fingertips


def test_fingertip_pairs_all_or_those_that_can_meet(alex):
    everything = FingerDistance(safety_distance=0.01, influence_margin=0.004)
    meeting = FingerDistance(pairs="can_meet", safety_distance=0.01, influence_margin=0.004)
    everything._plan(alex)
    meeting._plan(alex)
    assert len(everything._tip_pairs) == 45
    assert len(meeting._tip_pairs) == 33  # 25 across the hands + 8 thumb-finger
    dropped = set(everything._tip_pairs) - set(meeting._tip_pairs)
    assert dropped == SAME_HAND_FINGER_PAIRS
    # beyond 14.7 mm (the bound of neighbouring fingers' pads) those pairs come back
    assert len(tip_pairs_that_can_meet(alex, 0.016)) == 39
    assert len(tip_pairs_that_can_meet(alex, 0.05)) == 45
    with pytest.raises(InvalidInput, match="can_meet"):
        FingerDistance(pairs="close")
    with pytest.raises(UnknownFrame, match="tip_1"):
        tip_pairs_that_can_meet(alex, 0.01, tips=["tip_1"])


def test_fingertip_pairs_in_3d_are_the_scalar_formula_bit_for_bit(case):
    """In 3-D every component counts: ``sqrt((x x + y y) + z z)`` and ``x / d``, per pair."""
    grasp, state = case
    robot = grasp.robot
    for sample in (state, grasp.integrate(state, np.full(grasp.n, 0.05))):
        robot.update(sample.q)
        tips = {t: robot.frame_position(t) for t in robot.fingertips}
        pairs = FingerDistance().distances(grasp, sample)
        assert len(pairs) == 45
        for pair in pairs:
            a, b = pair.label.split("/")
            d, n = scalar_pair(tips[a], tips[b])
            assert pair.distance == d and pair.normal.tolist() == list(n)


def test_neighbouring_finger_pads_stay_apart(alex):
    """The bound behind the dropped pairs: random finger joints never bring them closer."""
    rng = np.random.default_rng(11)
    q = alex.default_posture()
    closest = np.inf
    for _ in range(300):
        for s in SIDES:
            for f in FINGERS:
                i = alex.joint_q_index(f"{s}_{f}_q1")
                q[i] = rng.uniform(alex.lower_limits[i], alex.upper_limits[i])
        alex.update(q)
        for a, b in SAME_HAND_FINGER_PAIRS:
            closest = min(closest, np.linalg.norm(alex.frame_position(a) - alex.frame_position(b)))
    assert 0.0147 <= closest < 0.018  # ALEX.md-style: 15.6 mm at the closest


def test_dropping_the_pairs_that_cannot_meet_changes_no_row_and_no_cost(alex, case):
    grasp, state = case
    kwargs = {"safety_distance": 0.01, "influence_margin": 0.004, "k": 1e-3}
    all_pairs = FingerDistance(**kwargs)
    can_meet = FingerDistance(pairs="can_meet", **kwargs)
    every = all_pairs.compute_rows(grasp, state, 0.01)
    some = can_meet.compute_rows(grasp, state, 0.01)
    assert len(all_pairs.distances(grasp, state)) == 45
    assert len(can_meet.distances(grasp, state)) == 33
    np.testing.assert_array_equal(every.A, some.A)
    np.testing.assert_array_equal(every.lower, some.lower)
    assert all_pairs.cost(grasp, state) == can_meet.cost(grasp, state)


def test_fingertip_distance_gradients_match_central_differences(case):
    grasp, state = case
    constraint = FingerDistance(safety_distance=0.06, influence_margin=0.02, k=1e-3)

    def distances_at(s, labels):
        by_label = {p.label: p.distance for p in constraint._distances(grasp, s)}
        return [by_label[label] for label in labels]

    pairs = constraint.distances(grasp, state)
    assert len(pairs) == 45
    assert_gradients(grasp, state, pairs, distances_at)
    # the cost and its gradient (pairs within d_s: thumb-finger pairs of a hand)
    assert constraint.cost(grasp, state) > 0.0
    fd = central_difference(grasp, state, lambda s: constraint.cost(grasp, s))[0]
    gradient = constraint.cost_gradient(grasp, state)
    assert np.abs(gradient - fd).max() <= 1e-5 * max(1.0, float(np.abs(fd).max()))


# ---------------------------------------------------------------- links to the object


def test_object_clearance_checks_every_finger_link_but_the_contacts_pads(alex, case):
    grasp, state = case
    constraint = ObjectClearance(min_distance=0.002, influence=0.02)
    proximal = [
        f"{s}_{f}_L1_0" for s in SIDES for f in ("index", "middle", "pinky", "ring", "thumb")
    ]
    # without a grasp every fingertip's pad is left out: the distal links carry the pads
    # (the anchor frames have no geometry)
    assert [g.name for g in constraint.geometries(alex)] == proximal
    # with the grasp only its contacts' (thumb, index, middle): ring and pinky never touch,
    # their distal links are kept off the object as the proximal links
    free = {f"{s}_{f}_L2_0" for s in SIDES for f in ("pinky", "ring")}
    names = [g.name for g in constraint.geometries(alex, grasp)]
    assert sorted(names) == sorted([*proximal, *free])
    clearances = {c.link: c.distance for c in constraint.clearances(grasp, state)}
    assert set(clearances) == set(names)
    assert min(clearances[n] for n in proximal) > 0.002  # both grasps clear them (capsules)
    # ALEX.md's placements kept only the proximal links off: at B the ring and pinky distal
    # links are 0.66-0.89 mm off the spheroid (its start, phase A, had the right ring 2.5 mm
    # into it: alex_hand_over opens them)
    assert min(clearances[n] for n in free) > 0.0
    tips = ObjectClearance(pad_tips=["Left_thumb_anchor"]).geometries(alex, grasp)
    assert len(tips) == 19  # 10 proximal, every distal link but the left thumb's
    with pytest.raises(UnknownFrame, match="Left_index_L2"):
        ObjectClearance(pad_tips=["Left_index_L2"]).geometries(alex)


def test_object_clearance_gradients_match_central_differences(alex, case):
    """Proximal links and the non-contact distal links (on coupled q2 joints).

    Against the spheroid's ellipsoid coal's GJK limits the witness normal's accuracy (1 %
    at its default tolerance, 1e-4 at 1e-10: ObjectClearance's docstring); against the
    sphere the gradient is exact to the differences' round-off.
    """
    grasp, state = case
    curved = grasp.contacts[0].surface.__class__.__name__ == "Spheroid"
    links = [f"{s}_{f}_L1" for s in SIDES for f in (*FINGERS, "thumb")]
    links += [f"{s}_{f}_L2" for s in SIDES for f in ("ring", "pinky")]
    constraint = ObjectClearance(
        min_distance=0.0, influence=0.05, links=links, k=1e-4, gjk_tolerance=1e-10
    )

    def distances_at(s, labels):
        by_link = {c.link: c.distance for c in constraint._clearances(grasp, s)}
        return [by_link[label] for label in labels]

    clearances = constraint.clearances(grasp, state)
    assert len(clearances) == 14
    assert_gradients(grasp, state, clearances, distances_at, 2e-4 if curved else 1e-6)
    rows = constraint.compute_rows(grasp, state, 0.01)
    close = [c for c in clearances if c.distance < constraint.safety_distance]
    assert rows.A.shape == (len(close), grasp.n) and len(close) > 0
    fd = central_difference(grasp, state, lambda s: constraint.cost(grasp, s))[0]
    gradient = constraint.cost_gradient(grasp, state)
    assert np.abs(gradient).max() > 0.0
    tolerance = 2e-4 if curved else 1e-5
    assert np.abs(gradient - fd).max() <= tolerance * max(1.0, float(np.abs(fd).max()))


# ---------------------------------------------------------------------- hand to hand


def test_the_hands_are_their_palm_body_and_fingers(alex):
    left = [g.name for g in hand_geometries(alex, "Left_thumb_base")]
    assert left[:3] == ["LeftGripperYawLink_0", "LeftPsyonicAbilityBaseLink_0", "Left_thumb_base_0"]
    assert len(left) == 13 and all(n.startswith("Left") for n in left)
    assert len(HandClearance().pair_geometries(alex)) == 13 * 13
    with pytest.raises(UnknownFrame, match="Left_index_L2"):
        hand_geometries(alex, "Left_index_L2")


def test_hand_clearance_at_the_hand_over(alex, spheroid):
    """B: the closest pair, and the simplified shapes against the meshes."""
    grasp, state = spheroid
    constraint = HandClearance(min_distance=0.003, influence=0.03)
    closest = constraint.smallest(grasp, state)
    assert closest is not None and closest.label == "Left_ring_L2_0/Right_thumb_L2_0"
    assert 0.004 < closest.distance < 0.008  # hulls gave 8.0 mm; capsules are larger
    # d_shapes <= d_meshes <= d_shapes + h_1 + h_2 (tests/model/test_collision_shapes.py)
    alex.update(state.q)
    fits = alex.collision_fits
    poses = {}
    for name in ("Left_ring_L2_0", "Right_thumb_L2_0"):
        g = next(g for g in alex.collision_model.geometryObjects if g.name == name)
        mesh_placement = alex.data.oMi[g.parentJoint] * g.placement * fits[name].placement.inverse()
        poses[name] = coal.Transform3s(mesh_placement.rotation, mesh_placement.translation)
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    d_mesh = coal.distance(
        fits["Left_ring_L2_0"].mesh,
        poses["Left_ring_L2_0"],
        fits["Right_thumb_L2_0"].mesh,
        poses["Right_thumb_L2_0"],
        request,
        result,
    )
    assert closest.distance <= d_mesh <= closest.distance + 0.0049 + 0.0080
    # the rows: one per pair within d_s, the damper's lower bound
    rows = constraint.compute_rows(grasp, state, 0.01)
    close = [p for p in constraint.distances(grasp, state) if p.distance < 0.033]
    assert rows.A.shape == (len(close), grasp.n) and len(close) >= 5
    expected = [-0.2 * (p.distance - 0.003) / 0.01 for p in close]
    np.testing.assert_allclose(rows.lower, expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", [None, 1, 2, 3])
def test_hand_clearance_screening_misses_no_close_pair(alex, spheroid, seed):
    """Every pair within d_s (coal on all 169) is queried, at the hand-over and around it."""
    grasp, state = spheroid
    if seed is not None:  # the hands moved by up to ~0.1 rad per joint
        rng = np.random.default_rng(seed)
        q = np.clip(
            state.q + rng.uniform(-0.1, 0.1, state.q.shape), alex.lower_limits, alex.upper_limits
        )
        state = state.replace(q=q)
    constraint = HandClearance(min_distance=0.003, influence=0.03)
    screened = {p.label: p.distance for p in constraint.distances(grasp, state)}
    alex.update(state.q)
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    request.enable_signed_distance = True
    within = 0
    for g1, g2 in constraint.pair_geometries(alex):
        result.clear()
        d = coal.distance(
            g1.shape,
            geometry_transform(alex, g1)[0],
            g2.shape,
            geometry_transform(alex, g2)[0],
            request,
            result,
        )
        if d <= constraint.safety_distance:
            within += 1
            assert screened[f"{g1.name}/{g2.name}"] == pytest.approx(d, abs=1e-12)
    assert within >= 2 and len(screened) < 169  # the screen skipped the far pairs


def test_compiled_screen_keeps_the_pairs_of_the_numpy_screen(alex, spheroid):
    """``kernels.box_screen`` keeps the pairs the numpy reference keeps, around the
    hand-over (and fewer than the spheres alone: the boxes screen more)."""
    from wbqp.constraints.hand_clearance import SCREEN_MARGIN
    from wbqp.model import kernels

    if not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    _, state = spheroid
    constraint = HandClearance(min_distance=0.003, influence=0.03)
    constraint.pair_geometries(alex)
    reach = constraint.safety_distance + SCREEN_MARGIN
    rng = np.random.default_rng(12)
    kept = spheres = 0
    for _ in range(20):
        q = np.clip(
            state.q + rng.uniform(-0.15, 0.15, state.q.shape), alex.lower_limits, alex.upper_limits
        )
        alex.update(q)
        placements = np.array([alex.data.oMi[j].homogeneous for j in constraint._joints])
        a, b = constraint._pair_index
        got = kernels.box_screen(
            placements, constraint._joint_slot, constraint._local_centres,
            constraint._local_axes, constraint._half_extents, constraint._radii, a, b, reach,
        )  # fmt: skip
        want = constraint._screen(placements, reach)
        assert got.tolist() == want.tolist()
        kept += len(want)
        sphere_only = HandClearance(min_distance=0.003, influence=0.03)
        sphere_only._plan(alex)
        sphere_only._half_extents = np.full_like(sphere_only._half_extents, 1e3)  # no box test
        spheres += len(sphere_only._screen(placements, reach))
    assert 0 < kept < spheres


def test_box_gaps_are_lower_bounds_of_the_boxes_distance():
    """The face-normal bound of two placed boxes never exceeds coal's distance of them,
    and it is tight for boxes side by side (0.1 m apart along a shared face normal)."""
    from wbqp.constraints.hand_clearance import _box_gaps
    from wbqp.model.rotations import exp3

    rng = np.random.default_rng(8)
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    request.enable_signed_distance = True
    axes, centres, half, pairs = [], [], [], 0
    for _ in range(200):
        axes.append(exp3(rng.uniform(-3.0, 3.0, 3)))
        centres.append(rng.uniform(-0.1, 0.1, 3))
        half.append(rng.uniform(0.002, 0.04, 3))
    axes_a, centres_a, half_a = np.array(axes), np.array(centres), np.array(half)
    a, b = np.arange(0, 200, 2), np.arange(1, 200, 2)
    bounds = _box_gaps(axes_a, centres_a, half_a, a, b)
    for p, (i, j) in enumerate(zip(a, b)):
        result.clear()
        d = coal.distance(
            coal.Box(*(2.0 * half_a[i])),
            coal.Transform3s(axes_a[i], centres_a[i]),
            coal.Box(*(2.0 * half_a[j])),
            coal.Transform3s(axes_a[j], centres_a[j]),
            request,
            result,
        )
        if d > 0.0:  # (coal's GJK leaves a few 1e-12 m on boxes face to face)
            pairs += 1
            assert bounds[p] <= d + 1e-10
    assert pairs >= 30
    side = _box_gaps(
        np.array([np.eye(3), np.eye(3)]),
        np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]]),
        np.array([[0.1, 0.1, 0.1], [0.1, 0.2, 0.3]]),
        np.array([0]),
        np.array([1]),
    )
    assert side[0] == pytest.approx(0.1, abs=1e-15)


def test_hand_clearance_gradients_match_central_differences(spheroid):
    """Every queried pair: capsules on coupled L2 joints, thumbs, palm hulls."""
    grasp, state = spheroid
    constraint = HandClearance(min_distance=0.003, influence=0.03, k=1e-4)

    def distances_at(s, labels):
        by_label = {p.label: p.distance for p in constraint._distances(grasp, s)}
        return [by_label[label] for label in labels]

    pairs = constraint.distances(grasp, state)
    assert any("thumb_base" in p.label for p in pairs)
    assert any("_ring_L2" in p.label for p in pairs)  # on the coupled Left_ring_q2
    assert_gradients(grasp, state, pairs, distances_at)
    # the batched row gradients are the lazy ones
    rows = constraint.compute_rows(grasp, state, 0.01)
    fresh = HandClearance(min_distance=0.003, influence=0.03, k=1e-4)
    close = [p for p in fresh._distances(grasp, state) if p.distance < 0.033]
    np.testing.assert_allclose(rows.A, [p.gradient for p in close], rtol=0, atol=1e-14)
    fd = central_difference(grasp, state, lambda s: constraint.cost(grasp, s))[0]
    gradient = constraint.cost_gradient(grasp, state)
    assert np.abs(gradient).max() > 0.0
    assert np.abs(gradient - fd).max() <= 1e-5 * max(1.0, float(np.abs(fd).max()))


def test_hands_far_apart_give_no_row_and_no_cost(sphere):
    grasp, state = sphere  # ALEX.md: 119 mm between the hands
    constraint = HandClearance()
    assert constraint.distances(grasp, state) == ()
    assert constraint.compute_rows(grasp, state, 0.01).A.shape == (0, grasp.n)
    assert constraint.cost(grasp, state) == 0.0


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"groups": (["Left_index_L1"], ["Left_index_L1"])}, InvalidInput, "in both groups"),
        ({"groups": (["Left_index_L1"], ["nope"])}, UnknownFrame, "nope"),
        ({"gain": 1.5}, InvalidInput, "gain"),
        ({"min_distance": 0.0, "influence": 0.001, "cost_floor": 0.01}, InvalidInput, "cost_floor"),
    ],
)
def test_hand_clearance_refuses_bad_arguments(alex, kwargs, error, match):
    with pytest.raises(error, match=match):
        HandClearance(**kwargs).pair_geometries(alex)


def test_hand_clearance_needs_two_palms_or_groups(planar_robot):
    one_palm = Robot(
        planar_robot.model, planar_robot.fingertips, ("palm_A",), planar_robot.collision_model
    )
    with pytest.raises(InvalidInput, match="pass groups="):
        HandClearance().pair_geometries(one_palm)
    groups = (["A_finger1_link_2"], ["B_finger1_link_2", "B_finger2_link_2"])
    assert len(HandClearance(groups=groups).pair_geometries(one_palm)) == 2


def test_hand_clearance_of_empty_groups_has_no_pair(planar_robot):
    from tests.helpers import exchange_start

    grasp, state = exchange_start(planar_robot)
    constraint = HandClearance(groups=([], []))
    assert constraint.distances(grasp, state) == ()
    assert constraint.compute_rows(grasp, state, 0.01).A.shape == (0, grasp.n)
    assert constraint.cost(grasp, state) == 0.0


# ------------------------------------------------------------------------ in a stack


def test_hand_clearance_rows_stop_the_hands_at_d_min(alex, spheroid_grasp):
    """A fingertip task drives the left ring pad onto the right thumb pad (placement B).

    Without the constraint the capsules of ``Left_ring_L2`` and ``Right_thumb_L2`` go
    through each other; with it their distance decreases to ``d_min`` and stops there (the
    damper lets the gap close by ``gain`` of what is left per tick).
    """
    q = spheroid_grasp[1].q
    target = alex.frame_position("Right_thumb_anchor", q)
    smallest = {}
    for with_rows in (True, False):
        hands = HandClearance(min_distance=0.004, influence=0.01)
        stack = TaskStack(
            [FingertipPositionTask("Left_ring_anchor", target, 5.0), PostureTask(q, gain=1.0)],
            [JointLimits(alex), *([hands] if with_rows else [])],
            dt=0.01,
        )
        controller = Controller(Grasp(alex, []), stack, dt=0.01)
        controller.reset(q)
        distances = []
        for _ in range(25):
            assert controller.step().diagnostics.status.startswith("solved")
            pair = hands.smallest(controller.grasp, controller.state.replace())
            assert pair is not None and pair.label == "Left_ring_L2_0/Right_thumb_L2_0"
            distances.append(pair.distance)
        smallest[with_rows] = distances
    assert min(smallest[True]) >= 0.004 - 1e-9
    assert smallest[True][-1] == pytest.approx(0.004, abs=5e-5)
    assert min(smallest[False]) < 0.0  # through each other


def test_all_distance_constraints_in_one_stack_at_the_hand_over(alex, spheroid):
    """Object task + posture under joint limits and the three distance constraints."""
    grasp, state = spheroid
    hands = HandClearance(min_distance=0.004, influence=0.01)
    tips = FingerDistance(pairs="can_meet", safety_distance=0.01, influence_margin=0.004)
    # 0.5 mm: B's ring and pinky distal links (kept off the object too) are 0.66 mm off it
    links = ObjectClearance(min_distance=0.0005, influence=0.005)
    stack = TaskStack(
        [ObjectPoseTask(gain=10.0), PostureTask(state.q, gain=1.0)],
        [JointLimits(alex), tips, links, hands],
        dt=0.01,
    )
    _, hard = stack.build_levels(grasp, state)
    assert hard[0].A.shape[1] == grasp.n
    controller = Controller(grasp, stack, dt=0.01)
    controller.reset(state.q, state.object_rotation, state.object_position, eta=state.eta)
    for _ in range(5):
        assert controller.step().diagnostics.status.startswith("solved")
        now = controller.state.replace()
        pair = hands.smallest(controller.grasp, now)
        assert pair is None or pair.distance >= 0.004 - 1e-9
        assert min(p.distance for p in tips.distances(controller.grasp, now)) > 0.01
        assert min(c.distance for c in links.clearances(controller.grasp, now)) > 0.0005
