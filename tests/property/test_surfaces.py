"""Surface charts at random sizes and coordinates (paper section II-B, wbqp/model/surfaces.py).

For every chart: the Gauss frame is a right-handed orthonormal frame whose third column is
the unit outward normal, orthogonal to both tangents; ``c(xi)`` lies on the surface (each
shape's implicit equation or signed distance) and points offset along the normal lie at that
distance; ``project`` inverts the chart; the first derivatives match central differences;
and the rounded box's atlas switches charts without moving the point or its normal.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from wbqp.errors import ChartDomainError
from wbqp.model.surfaces import Cylinder, RoundedBox, RoundedRectangle, Sphere, Spheroid

from .strategies import SURFACES, chart_points, surfaces

ATLAS_LATITUDE = math.asin(1.0 / math.sqrt(3.0))
H = 1e-6


def evaluate(surface, xi):
    """``surface.evaluate(xi)``; a sphere's pole (singular chart) may refuse, nothing else."""
    if isinstance(surface, Sphere) and abs(math.cos(xi[1])) < 1e-9:
        try:
            return surface.evaluate(xi)
        except ChartDomainError as exc:
            assert "singular" in str(exc)
            assume(False)
    return surface.evaluate(xi)


@given(st.data())
def test_gauss_frame_is_orthonormal_and_its_normal_is_unit_and_normal_to_the_tangents(data):
    surface = data.draw(surfaces)
    xi = data.draw(chart_points(surface))
    sp = evaluate(surface, xi)
    R = sp.gauss_frame
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(R[:, 2], sp.normal)
    assert abs(np.linalg.norm(sp.normal) - 1.0) < 1e-12
    c_u, c_v = sp.c_xi.T
    for tangent in (c_u, c_v):
        assert abs(sp.normal @ tangent) <= 1e-12 * np.linalg.norm(tangent)
    assert abs(c_u @ c_v) <= 1e-12 * np.linalg.norm(c_u) * np.linalg.norm(c_v)  # orthogonal
    np.testing.assert_allclose(R[:, 0] * np.linalg.norm(c_u), c_u, atol=1e-12)
    np.testing.assert_allclose(np.cross(c_u, c_v) @ sp.normal, np.linalg.norm(np.cross(c_u, c_v)))
    np.testing.assert_allclose(np.diag(sp.metric), np.linalg.norm(sp.c_xi, axis=0), rtol=1e-14)
    np.testing.assert_allclose(
        sp.curvature, sp.curvature.T, atol=1e-9 * max(1, abs(sp.curvature).max())
    )
    np.testing.assert_array_equal(sp.xi, surface.wrap(xi))


def distance(surface, point):
    """Signed distance of a point (object frame) to the surface, from its own equation."""
    x, y, z = point
    if isinstance(surface, RoundedBox):
        return surface.signed_distance(point)
    if isinstance(surface, RoundedRectangle):
        assert abs(z) <= surface.height / 2 + 1e-15
        return surface.signed_distance_2d(point)
    if isinstance(surface, Cylinder):
        assert abs(z) <= surface.height / 2 + 1e-15
        return math.hypot(x, y) - surface.radius
    if isinstance(surface, Spheroid):  # not a distance: the implicit equation's value
        a, c = surface.radius, surface.polar_radius
        return (x * x + y * y) / (a * a) + z * z / (c * c) - 1.0
    return float(np.linalg.norm(point)) - surface.radius


@given(st.data())
def test_points_lie_on_the_surface_and_offsets_along_the_normal_at_their_distance(data):
    surface = data.draw(surfaces)
    xi = data.draw(chart_points(surface))
    sp = evaluate(surface, xi)
    np.testing.assert_array_equal(surface.point(xi), sp.point)
    assert abs(distance(surface, sp.point)) < 1e-12
    if isinstance(surface, Spheroid):  # n parallel to the gradient of the implicit function
        a, c = surface.radius, surface.polar_radius
        gradient = sp.point / np.array([a * a, a * a, c * c])
        np.testing.assert_allclose(sp.normal, gradient / np.linalg.norm(gradient), atol=1e-12)
        return
    # convex offset surfaces: p + s n lies at signed distance s while s > -radius
    s = data.draw(st.floats(-0.9 * surface.radius, 0.1))
    assert distance(surface, sp.point + s * sp.normal) == pytest.approx(s, abs=1e-12)
    if isinstance(surface, RoundedRectangle):
        gap, nx, ny = surface.nearest_in_plane(*(sp.point + s * sp.normal)[:2])
        assert gap == pytest.approx(s, abs=1e-12)
        np.testing.assert_allclose([nx, ny, 0.0], sp.normal, atol=1e-9)
    if isinstance(surface, RoundedBox):
        foot, normal = surface.nearest(sp.point + s * sp.normal)
        np.testing.assert_allclose(foot, sp.point, atol=1e-12)
        np.testing.assert_allclose(normal, sp.normal, atol=1e-9)


@given(st.data())
def test_project_inverts_the_chart(data):
    """``project(c(xi)) = xi``, and the foot of ``c(xi) + s n(xi)`` is ``xi`` (s > -radius)."""
    surface = data.draw(surfaces)
    xi = data.draw(chart_points(surface))
    sp = evaluate(surface, xi)
    offsets = [0.0]
    if not isinstance(surface, Spheroid):  # its projection is exact on the surface only
        offsets.append(data.draw(st.floats(-0.9 * surface.radius, 0.1)))
    for s in offsets:
        found = surface.wrap(surface.project(sp.point + s * sp.normal))
        np.testing.assert_allclose(surface.point(found), sp.point, atol=1e-12)
        if isinstance(surface, Sphere) and abs(math.cos(xi[1])) < 1e-6:
            continue  # the longitude is lost at a pole
        np.testing.assert_allclose(surface.difference(found, xi), 0.0, atol=1e-9)


@given(st.data())
def test_periodic_coordinates_wrap_and_the_others_are_bounded(data):
    surface = data.draw(surfaces)
    xi = surface.wrap(data.draw(chart_points(surface)))
    u_axis, v_axis = surface.axes
    assert u_axis.periodic and not v_axis.periodic
    assert u_axis.lower <= xi[0] < u_axis.upper
    turns = data.draw(st.integers(-3, 3))
    shifted = xi + np.array([turns * u_axis.period, 0.0])
    np.testing.assert_allclose(surface.difference(surface.wrap(shifted), xi), 0.0, atol=1e-12)
    np.testing.assert_allclose(surface.point(shifted), surface.point(xi), atol=1e-12)
    np.testing.assert_array_equal(surface.wrap(surface.wrap(shifted)), surface.wrap(shifted))
    margins = surface.margins(xi)
    assert np.all(margins[0] == np.inf)
    np.testing.assert_array_equal(margins[1], [xi[1] - v_axis.lower, v_axis.upper - xi[1]])
    assert np.all(margins[1] >= 0.0)
    beyond = data.draw(st.floats(1e-9, 10.0)) * data.draw(st.sampled_from((-1.0, 1.0)))
    outside = np.array([xi[0], (v_axis.upper if beyond > 0 else v_axis.lower) + beyond])
    with pytest.raises(ChartDomainError, match="outside the chart domain"):
        surface.evaluate(outside)


@given(st.data())
def test_chart_derivatives_match_central_differences(data):
    """``c_xi`` and ``dn/dxi`` (so the curvature) against central differences of c and n.

    The rounded shapes are C1: points within 1e-4 of a jump of the second derivatives
    (the ends of the flats and arcs) are left out, where the difference quotient of ``n``
    straddles two pieces.
    """
    surface = data.draw(surfaces)
    xi = surface.wrap(data.draw(chart_points(surface, margin=1e-4, smooth=1e-4)))
    if isinstance(surface, Sphere):
        assume(abs(xi[1]) < 1.4)  # away from the poles, where |c_u| -> 0
    sp = surface.evaluate(xi)
    scale = max(1.0, float(np.abs(sp.normal_derivative).max()))
    for k in range(2):
        step = np.zeros(2)
        step[k] = H
        plus, minus = surface.evaluate(xi + step), surface.evaluate(xi - step)
        np.testing.assert_allclose((plus.point - minus.point) / (2 * H), sp.c_xi[:, k], atol=1e-8)
        np.testing.assert_allclose(
            (plus.normal - minus.normal) / (2 * H), sp.normal_derivative[:, k], atol=1e-7 * scale
        )
        np.testing.assert_allclose(
            (plus.gauss_frame - minus.gauss_frame) / (2 * H),
            sp.gauss_frame_derivative[k],
            atol=1e-7 * scale,
        )


@given(st.data())
def test_the_rounded_box_atlas_switches_charts_without_moving_the_point(data):
    """Every chart of the atlas that reaches a point gives the same point and normal; the best
    chart (:meth:`chart_for`) sees it at most 35.26 deg from its equator, inside its switch line."""
    box = data.draw(SURFACES["rounded_box"])
    xi = data.draw(chart_points(box))
    sp = box.evaluate(xi)
    best = box.chart_for(sp.point)
    assert best in box.atlas() and best.latitude_limit == box.latitude_limit
    assert abs(best.latitude(sp.point)) <= ATLAS_LATITUDE + 1e-12
    for chart in box.atlas():
        if abs(chart.latitude(sp.point)) > chart.latitude_limit:
            continue  # beyond this chart's rims
        xi_other = chart.wrap(chart.project(sp.point))
        other = chart.evaluate(xi_other)
        np.testing.assert_allclose(other.point, sp.point, atol=1e-12)
        np.testing.assert_allclose(other.normal, sp.normal, atol=1e-9)
        if chart is best:
            assert not chart.needs_rechart(xi_other)
    if box.needs_rechart(xi):  # past the switch line: the best chart is another one
        assert best is not box
