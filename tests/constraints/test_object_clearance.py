import coal
import numpy as np
import pytest

from wbqp.constraints import ObjectClearance, object_shape
from wbqp.constraints._common import DistanceQuery, geometry_transform
from wbqp.errors import InvalidInput, UnknownFrame
from wbqp.model.case_study import case_object
from wbqp.model.rotations import rot_z

from .helpers import assert_relative, central_difference, make_state, random_states

DT = 0.002
FINGER_LINKS = [f"{g}_finger{f}_link_{k}_0" for g in "AB" for f in (1, 2) for k in (1, 2)]


def coal_point_distance(shape, point):
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    request.enable_signed_distance = True
    probe = coal.Sphere(1e-12)
    placement = coal.Transform3s(np.eye(3), np.asarray(point, dtype=float))
    return coal.distance(shape, coal.Transform3s(), probe, placement, request, result)


@pytest.mark.parametrize("planar", [True, False])
def test_object_shape_matches_the_rounded_rectangle(planar):
    """coal distance == RoundedRectangle.signed_distance_2d on sample points of z = 0."""
    surface = case_object()
    shape = object_shape(surface, planar=planar)
    rng = np.random.default_rng(5)
    points = np.column_stack([rng.uniform(-0.12, 0.12, (300, 2)), np.zeros(300)])
    checked_inside = 0
    for p in points:
        expected = surface.signed_distance_2d(p)
        if not planar and expected < -0.015:
            continue  # a 3-D penetration may escape along z (height 0.04 m): planar only
        checked_inside += expected < 0.0
        assert coal_point_distance(shape, p) == pytest.approx(expected, abs=1e-9)
    assert checked_inside > 20


def test_default_links_are_the_finger_links_without_pads(planar_robot):
    names = [g.name for g in ObjectClearance().geometries(planar_robot)]
    assert names == FINGER_LINKS


def test_links_by_link_or_geometry_name(planar_robot):
    chosen = ObjectClearance(links=["A_finger1_link_2", "B_arm_link_3_0"]).geometries(planar_robot)
    assert [g.name for g in chosen] == ["A_finger1_link_2_0", "B_arm_link_3_0"]
    with pytest.raises(UnknownFrame, match="'finger_9'"):
        ObjectClearance(links=["finger_9"]).geometries(planar_robot)


def test_distances_at_the_start_configuration(grasp4, state0):
    """Distal finger links of gripper A pass a few mm from the object (pads 5 mm)."""
    clearance = {c.link: c.distance for c in ObjectClearance().clearances(grasp4, state0)}
    assert 0.002 < clearance["A_finger1_link_2_0"] < 0.01
    assert clearance["A_finger1_link_1_0"] > 0.04
    assert all(d > 0.0 for d in clearance.values())


def test_batched_distances_are_the_single_coal_queries(grasp4, state0):
    """One ``computeDistances`` call gives each link's coal query, whatever came before."""
    constraint = ObjectClearance()
    robot, shape = grasp4.robot, constraint.shape(grasp4)
    query = DistanceQuery()
    states = list(random_states(grasp4, state0, count=4, seed=3, scale=0.05))
    for state in states + states[::-1]:  # penetrating states too; GJK/EPA start afresh
        clearances = constraint.clearances(grasp4, state.replace())
        robot.update(state.q)
        placement = coal.Transform3s(state.object_rotation, state.object_position)
        for c, g in zip(clearances, constraint.geometries(robot)):
            d, _, witness, normal = query(
                shape, placement, g.shape, geometry_transform(robot, g)[0]
            )
            assert c.link == g.name
            assert c.distance == d
            np.testing.assert_array_equal(c.witness, witness)
            np.testing.assert_array_equal(c.normal, normal)
    assert min(c.distance for s in states for c in constraint.clearances(grasp4, s)) < 0.0


def test_least_distance_is_the_least_clearance(grasp4, state0):
    """From a state without cached clearances (the query alone, caching nothing) and from
    one that holds them, after other states' queries: the least of their distances, bit for
    bit."""
    constraint = ObjectClearance()
    key = f"constraint:{id(constraint)}:{constraint._serial}"
    for state in random_states(grasp4, state0, count=4, seed=6, scale=0.05):
        cold = state.replace()
        least = constraint.least_distance(grasp4, cold)
        assert key not in cold.cache  # nothing built for the rows
        warm = state.replace()
        clearances = constraint.clearances(grasp4, warm)
        constraint.least_distance(grasp4, state0.replace())  # coal's results overwritten
        assert least == min(c.distance for c in clearances)
        assert constraint.least_distance(grasp4, warm) == least
    nothing = ObjectClearance(links=[])
    assert np.isnan(nothing.least_distance(grasp4, state0.replace()))


def test_far_links_are_read_when_asked_for_with_their_own_states_values(grasp4, state0):
    """A link beyond the safety distance is read from coal on first access, by a fresh
    query at its own state: the values of a constraint that reads every link at once, after
    another state's query has overwritten coal's results and moved the robot."""
    lazy = ObjectClearance(influence=0.001)
    eager = ObjectClearance(influence=1.0)  # every link within its safety distance
    first, second = random_states(grasp4, state0, count=2, seed=4, scale=0.03)
    clearances = lazy.clearances(grasp4, first.replace())
    far = [c for c in clearances if c.distance >= lazy.safety_distance]
    assert far and all(c._witness is None and c._normal is None for c in far)
    lazy.clearances(grasp4, second.replace())
    reference = eager.clearances(grasp4, first.replace())
    assert all(r._witness is not None for r in reference)
    grasp4.robot.update(second.q)
    for c, r in zip(clearances, reference):
        assert c.link == r.link and c.distance == r.distance
        np.testing.assert_array_equal(c.gradient, r.gradient)  # a read moves the robot back
        np.testing.assert_array_equal(c.witness, r.witness)
        np.testing.assert_array_equal(c.normal, r.normal)


def test_gradient_is_the_derivative_of_the_distance(grasp4, state0):
    constraint = ObjectClearance()
    for state in random_states(grasp4, state0, count=3, seed=6, scale=0.03):
        clearances = constraint.clearances(grasp4, state)
        fd = central_difference(
            grasp4, state, lambda s: [c.distance for c in constraint.clearances(grasp4, s)]
        )
        assert_relative(np.array([c.gradient for c in clearances]), fd)


def test_gradient_also_holds_when_penetrating(grasp4, state0):
    """Shift the object into finger 1's distal link: d < 0, the gradient still matches."""
    constraint = ObjectClearance()
    link = next(c for c in constraint.clearances(grasp4, state0) if c.link == "A_finger1_link_2_0")
    shift = link.normal * (link.distance + 0.002)  # towards the link, 2 mm past contact
    state = make_state(grasp4, state0.q, rot_z(0.01), shift)
    clearances = constraint.clearances(grasp4, state)
    d = {c.link: c.distance for c in clearances}
    assert d["A_finger1_link_2_0"] < 0.0
    fd = central_difference(
        grasp4, state, lambda s: [c.distance for c in constraint.clearances(grasp4, s)]
    )
    assert_relative(np.array([c.gradient for c in clearances]), fd)
    rows = constraint.compute_rows(grasp4, state, DT)
    close = [c for c in clearances if c.distance < constraint.safety_distance]
    index = [c.link for c in close].index("A_finger1_link_2_0")
    assert rows.lower[index] > 0.0  # must move out


def test_rows_for_links_within_the_influence(grasp4, state0):
    constraint = ObjectClearance(min_distance=0.001, influence=0.006, gain=0.5)
    clearances = constraint.clearances(grasp4, state0)
    rows = constraint.compute_rows(grasp4, state0, DT)
    close = [c for c in clearances if c.distance < 0.007]
    assert 0 < len(close) < len(clearances)
    for row, c in enumerate(close):
        np.testing.assert_array_equal(rows.A[row], c.gradient)
        assert rows.lower[row] == pytest.approx(-0.5 * (c.distance - 0.001) / DT)
        assert rows.upper[row] == np.inf
        assert np.all(rows.A[row, 14:] == 0.0)


def test_cost_zero_far_positive_close_and_gradient(grasp4, state0):
    far = ObjectClearance(influence=0.001)
    assert far.cost(grasp4, state0) == 0.0
    assert np.all(far.cost_gradient(grasp4, state0) == 0.0)
    constraint = ObjectClearance(influence=0.02, k=1e-3)
    for state in random_states(grasp4, state0, count=2, seed=7, scale=0.02):
        assert constraint.cost(grasp4, state) > 0.0
        fd = central_difference(grasp4, state, lambda s: constraint.cost(grasp4, s))
        assert_relative(constraint.cost_gradient(grasp4, state), fd)


def test_bad_input():
    with pytest.raises(InvalidInput, match=r"min_distance must be >= 0, got -0\.001"):
        ObjectClearance(min_distance=-0.001)
    with pytest.raises(InvalidInput, match="influence"):
        ObjectClearance(influence=0.0)
    with pytest.raises(InvalidInput, match="gain"):
        ObjectClearance(gain=2.0)


def test_batched_clearance_rows_match_the_single_link_gradients(planar_robot):
    """The rows' one-product gradients against ``directional_point_gradient`` per link."""
    from tests.helpers import exchange_start
    from wbqp.constraints._common import directional_point_gradient, directional_point_gradients

    grasp, state = exchange_start(planar_robot)
    constraint = ObjectClearance(influence=0.2)  # every link close: all of them get a row
    rows = constraint.compute_rows(grasp, state, 0.002)
    clearances = constraint.clearances(grasp, state)
    assert rows.A.shape[0] == len(clearances) > 0
    planar_robot.update(state.q)
    geometries = {g.name: g for g in constraint.geometries(planar_robot)}
    for row, c in zip(rows.A, clearances):
        g = geometries[c.link]
        want = directional_point_gradient(planar_robot, g, c.witness, c.normal)
        np.testing.assert_allclose(row[: planar_robot.nv], want, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(row[planar_robot.nv :], 0.0)
        c._gradient = None  # the lazy single-link path of the cost gradient
        np.testing.assert_allclose(row, c.gradient, rtol=0, atol=1e-14)
    joints = [geometries[c.link].joint for c in clearances]
    batch = directional_point_gradients(
        planar_robot, joints, [c.witness for c in clearances], [c.normal for c in clearances]
    )
    np.testing.assert_allclose(batch, rows.A[:, : planar_robot.nv], rtol=0, atol=1e-15)
