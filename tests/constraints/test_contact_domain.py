import math

import numpy as np
import pytest

from wbqp.constraints import ContactDomain
from wbqp.errors import InvalidInput
from wbqp.model.case_study import (
    PAD_DAMPING,
    PAD_REST_LENGTH,
    PAD_STIFFNESS,
    case_object,
    case_start_configuration,
)
from wbqp.model.contact import Contact, ContactType
from wbqp.model.grasp import Grasp

from .helpers import assert_relative, central_difference, make_state

DT = 0.002


@pytest.fixture(scope="module")
def spatial(planar_robot):
    """Tip 3 sliding in 3-D (u, v, theta1-3 free), tip 1 fixed in 3-D (theta1-3 free)."""
    surface = case_object()
    contacts = [
        Contact("tip_1", surface, ContactType.FIXED, PAD_REST_LENGTH, PAD_STIFFNESS, PAD_DAMPING),
        Contact("tip_3", surface, ContactType.SLIDING, PAD_REST_LENGTH, PAD_STIFFNESS, PAD_DAMPING),
    ]
    grasp = Grasp(planar_robot, contacts)
    return grasp, make_state(grasp, case_start_configuration())


def with_eta(state, i, k, value):
    eta = state.eta.copy()
    eta[i, k] = value
    return state.replace(eta=eta)


def test_planar_contacts_have_no_bounded_variable(grasp4, state0):
    """u is periodic, v and theta1/3 are not free, theta2 alone has no singularity."""
    constraint = ContactDomain()
    assert constraint.bounded_variables(grasp4) == ()
    rows = constraint.compute_rows(grasp4, state0, DT)
    assert rows.A.shape == (0, grasp4.n)
    assert constraint.cost(grasp4, state0) == 0.0


def test_bounded_variables_of_spatial_contacts(spatial):
    grasp, _ = spatial
    bounded = ContactDomain(margin=0.002, theta2_margin=0.1).bounded_variables(grasp)
    # tip_1 FIXED: theta2 (three angles free); tip_3 SLIDING: v and theta2
    assert [(b.contact, b.entry) for b in bounded] == [(0, 3), (1, 1), (1, 3)]
    v = next(b for b in bounded if b.entry == 1)
    assert (v.lower, v.upper) == pytest.approx((-0.018, 0.018))
    theta2 = bounded[0]
    assert theta2.upper == pytest.approx(math.pi / 2 - 0.1)
    names = grasp.variable_names()
    assert [names[b.column] for b in bounded] == ["tip_1.theta2", "tip_3.v", "tip_3.theta2"]


def test_rows_are_the_derivative_of_the_bounded_variables(spatial):
    grasp, state = spatial
    constraint = ContactDomain()
    bounded = constraint.bounded_variables(grasp)
    rows = constraint.compute_rows(grasp, state, DT)
    fd = central_difference(grasp, state, lambda s: [s.eta[b.contact, b.entry] for b in bounded])
    assert_relative(rows.A, fd)


@pytest.mark.parametrize(
    ("k", "value", "inside"),
    [
        (1, 0.0, True),
        (1, 0.018, True),
        (1, 0.019, False),
        (1, -0.0199, False),
        (3, 1.0, True),
        (3, math.pi / 2 - 0.05, False),
        (3, -math.pi / 2 + 0.01, False),
    ],
)
def test_rows_point_back_into_the_band_and_cost_is_zero_only_inside(spatial, k, value, inside):
    grasp, state = spatial
    constraint = ContactDomain(margin=0.002, theta2_margin=0.1, gain=0.5)
    state = with_eta(state, 1, k, value)
    rows = constraint.compute_rows(grasp, state, DT)
    row = [b.entry for b in constraint.bounded_variables(grasp)].index(k, 1)
    assert rows.lower[row] <= rows.upper[row]
    band = 0.018 if k == 1 else math.pi / 2 - 0.1
    assert rows.upper[row] == pytest.approx(0.5 * (band - value) / DT)
    cost = constraint.cost(grasp, state)
    if inside:
        assert rows.lower[row] <= 0.0 <= rows.upper[row]
        assert cost == 0.0
    else:
        assert rows.lower[row] > 0.0 or rows.upper[row] < 0.0  # both bounds point back
        assert (rows.lower[row] > 0.0) == (value < 0.0)
        assert cost > 0.0


def test_cost_is_continuous_at_the_band_edge(spatial):
    grasp, state = spatial
    constraint = ContactDomain(margin=0.002, k=1.0, delta=2.0)
    costs = [constraint.cost(grasp, with_eta(state, 1, 1, 0.018 + e)) for e in (0, 1e-9, 1e-4)]
    assert costs[0] == 0.0 and costs[1] < 1e-12
    assert costs[2] == pytest.approx(math.exp(2.0 * (1e-4 / 0.002) ** 2) - 1.0)


def test_cost_gradient_matches_finite_differences(spatial):
    grasp, state = spatial
    constraint = ContactDomain(margin=0.002, theta2_margin=0.1, k=2.0)
    state = with_eta(with_eta(state, 1, 1, -0.0195), 0, 3, math.pi / 2 - 0.06)
    assert constraint.cost(grasp, state) > 0.0
    fd = central_difference(grasp, state, lambda s: constraint.cost(grasp, s))
    gradient = constraint.cost_gradient(grasp, state)
    assert_relative(gradient, fd)
    assert np.all(gradient[: grasp.robot.nv] == 0.0)


def test_bad_input(spatial):
    grasp, state = spatial
    with pytest.raises(InvalidInput, match=r"margin must be > 0, got -0\.001"):
        ContactDomain(margin=-0.001)
    with pytest.raises(InvalidInput, match="theta2_margin"):
        ContactDomain(theta2_margin=2.0)
    with pytest.raises(InvalidInput, match=r"margin = 0\.05 leaves no band on axis 'v'"):
        ContactDomain(margin=0.05).compute_rows(grasp, state, DT)
