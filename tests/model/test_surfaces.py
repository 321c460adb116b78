import math

import numpy as np
import pytest

from wbqp.errors import ChartDomainError, InvalidInput, WbqpError
from wbqp.model.surfaces import Cylinder, RoundedBox, RoundedRectangle, Sphere, Spheroid

CASE_OBJECT = RoundedRectangle(0.05, 0.02, 0.02, 0.04)
BOX = RoundedBox(0.03, 0.05, 0.04, 0.02)  # flats 60 x 100 x 80 mm, radius 20 mm
# per belt: a face, an axial edge, a rim edge and a corner (u on a flat or an arc, v on the
# side or a rim), away from the pieces' ends
BOX_POINTS = {
    "z": [(0.02, 0.0), (0.065, 0.01), (0.02, 0.05), (0.065, -0.055), (0.29, 0.045)],
    "x": [(0.02, 0.0), (0.055, 0.01), (0.1, -0.04), (0.055, 0.045)],
    "y": [(0.01, 0.02), (0.045, -0.03), (0.1, 0.06), (0.045, -0.06)],
}
SURFACES = {
    "rounded_rectangle": (CASE_OBJECT, [(0.01, 0.0), (0.03, 0.01), (0.1, -0.015), (0.31, 0.005)]),
    "sphere": (Sphere(0.1), [(0.3, 0.2), (-2.0, -1.0), (3.0, 0.7)]),
    "spheroid": (Spheroid(0.1, 0.05), [(0.3, 0.2), (-2.0, -1.0), (1.0, 0.4)]),
    "cylinder": (Cylinder(0.05, 0.2), [(0.3, 0.02), (-2.5, -0.09)]),
    **{f"rounded_box_{axis}": (BOX.with_axis(axis), BOX_POINTS[axis]) for axis in "xyz"},
}
CASES = [(name, xi) for name, (_, points) in SURFACES.items() for xi in points]
H = 1e-6


def central(fun, xi, k):
    step = np.zeros(2)
    step[k] = H
    return (fun(np.asarray(xi) + step) - fun(np.asarray(xi) - step)) / (2 * H)


@pytest.mark.parametrize(("name", "xi"), CASES)
def test_gauss_frame_orthonormal_right_handed(name, xi):
    sp = SURFACES[name][0].evaluate(xi)
    R = sp.gauss_frame
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    assert sp.c_xi[:, 0] @ sp.c_xi[:, 1] == pytest.approx(0.0, abs=1e-12)  # orthogonal chart


@pytest.mark.parametrize(("name", "xi"), CASES)
def test_derivatives_match_finite_differences(name, xi):
    surface = SURFACES[name][0]
    sp = surface.evaluate(xi)
    for k in range(2):
        np.testing.assert_allclose(central(surface.point, xi, k), sp.c_xi[:, k], atol=1e-8)
        np.testing.assert_allclose(
            central(surface.normal, xi, k),
            sp.normal_derivative[:, k],
            atol=1e-6 * max(1.0, np.abs(sp.normal_derivative).max()),
        )
        dR = central(lambda x: surface.evaluate(x).gauss_frame, xi, k)
        np.testing.assert_allclose(
            dR, sp.gauss_frame_derivative[k], atol=1e-6 * max(1.0, np.abs(dR).max())
        )


@pytest.mark.parametrize(("name", "xi"), CASES)
def test_curvature_symmetric_and_omega_formula(name, xi):
    """Omega = R_co [[[0, -1], [1, 0]] K M; T M] (MATH.md 1) equals vee(dR_co R_co^T)."""
    sp = SURFACES[name][0].evaluate(xi)
    np.testing.assert_allclose(sp.curvature, sp.curvature.T, atol=1e-9)
    top = np.array([[0.0, -1.0], [1.0, 0.0]]) @ sp.curvature @ sp.metric
    omega = sp.gauss_frame @ np.vstack([top, sp.torsion @ sp.metric])
    np.testing.assert_allclose(sp.frame_angular_jacobian, omega, atol=1e-10)


def test_sphere_curvature_is_inverse_radius():
    sp = Sphere(0.25).evaluate([0.4, -0.3])
    np.testing.assert_allclose(sp.curvature, np.eye(2) / 0.25, atol=1e-12)
    np.testing.assert_allclose(sp.normal, sp.point / 0.25, atol=1e-12)


def test_cylinder_curvatures():
    sp = Cylinder(0.05, 0.2).evaluate([1.0, 0.03])
    np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(sp.curvature)), [0.0, 20.0], atol=1e-9)


def test_spheroid_curvature_at_equator_and_pole_direction():
    a, c = 0.1, 0.05
    sp = Spheroid(a, c).evaluate([0.7, 0.0])
    # principal curvatures at the equator: 1/a (along the parallel) and a/c^2 (meridian)
    np.testing.assert_allclose(np.diag(sp.curvature), [1 / a, a / c**2], rtol=1e-9)


def test_rounded_rectangle_perimeter_and_normals():
    assert CASE_OBJECT.perimeter == pytest.approx(0.4057, abs=1e-4)
    assert CASE_OBJECT.perimeter == pytest.approx(4 * 0.05 + 4 * 0.02 + 2 * math.pi * 0.02)
    # flats: right (u=0), top, left, bottom; arcs: curvature 1/r = 50
    expectations = [
        (0.0, (0.07, 0.0), (1, 0)),
        (0.02 + math.pi * 0.01 + 0.05, (0.0, 0.04), (0, 1)),
        (CASE_OBJECT.perimeter / 2, (-0.07, 0.0), (-1, 0)),
    ]
    for u, point, normal in expectations:
        sp = CASE_OBJECT.evaluate([u, 0.0])
        np.testing.assert_allclose(sp.point[:2], point, atol=1e-12)
        np.testing.assert_allclose(sp.normal[:2], normal, atol=1e-12)
        assert sp.curvature[0, 0] == pytest.approx(0.0, abs=1e-12)
    arc = CASE_OBJECT.evaluate([0.02 + math.pi * 0.01 / 2, 0.0])  # 45 deg on the corner
    np.testing.assert_allclose(arc.normal[:2], [math.sqrt(0.5)] * 2, atol=1e-12)
    assert arc.curvature[0, 0] == pytest.approx(50.0)


def test_rounded_rectangle_wraps_and_differences():
    p = CASE_OBJECT.perimeter
    np.testing.assert_allclose(CASE_OBJECT.wrap([p + 0.01, 0.0]), [0.01, 0.0], atol=1e-15)
    np.testing.assert_allclose(CASE_OBJECT.wrap([-0.01, 0.0]), [p - 0.01, 0.0], atol=1e-15)
    np.testing.assert_allclose(CASE_OBJECT.difference([0.005, 0], [p - 0.005, 0]), [0.01, 0])


@pytest.mark.parametrize(("name", "xi"), CASES)
def test_projection_recovers_chart_coordinates(name, xi):
    surface = SURFACES[name][0]
    sp = surface.evaluate(xi)
    offsets = (0.0,) if name == "spheroid" else (0.0, 0.004)  # spheroid: exact on the surface
    for offset in offsets:
        found = surface.project(sp.point + offset * sp.normal)
        np.testing.assert_allclose(surface.difference(found, sp.xi), 0.0, atol=1e-9)


def test_off_domain_and_bad_input_raise():
    with pytest.raises(ChartDomainError, match=r"v = 0\.5"):
        CASE_OBJECT.evaluate([0.0, 0.5])
    with pytest.raises(InvalidInput, match="xi"):
        CASE_OBJECT.evaluate([0.0, np.nan])
    with pytest.raises(InvalidInput, match="length 2"):
        CASE_OBJECT.evaluate([0.0, 0.0, 0.0])
    with pytest.raises(WbqpError, match="radius"):
        Sphere(-1.0)
    with pytest.raises(ChartDomainError):
        Sphere(0.1).project([0.0, 0.0, 0.0])


def test_nearest_in_plane_matches_the_chart():
    """Signed gap and normal of the float fast path equal the chart's (inside and outside)."""
    rng = np.random.default_rng(2)
    for x, y in rng.uniform([-0.1, -0.07], [0.1, 0.07], size=(200, 2)):
        gap, nx, ny = CASE_OBJECT.nearest_in_plane(float(x), float(y))
        assert gap == pytest.approx(CASE_OBJECT.signed_distance_2d([x, y, 0.0]), abs=1e-12)
        sp = CASE_OBJECT.evaluate(CASE_OBJECT.project([x, y, 0.0]))
        np.testing.assert_allclose([nx, ny], sp.normal[:2], atol=1e-9)
        np.testing.assert_allclose([x - gap * nx, y - gap * ny], sp.point[:2], atol=1e-9)


# -- the rounded box ----------------------------------------------------------------------------


def random_box_xi(chart, rng):
    return np.array([rng.uniform(0.0, chart.perimeter), rng.uniform(*_v_range(chart))])


def _v_range(chart):
    return chart.axes[1].lower, chart.axes[1].upper


@pytest.mark.parametrize("axis", "xyz")
def test_rounded_box_chart_lies_on_the_box(axis):
    """c(xi) is at distance 0 from the box, n(xi) is the distance's gradient, for any xi."""
    chart = BOX.with_axis(axis)
    rng = np.random.default_rng(21)
    for _ in range(300):
        sp = chart.evaluate(random_box_xi(chart, rng))
        assert abs(chart.signed_distance(sp.point)) < 1e-15
        for k in range(3):  # the gradient of the signed distance, by central differences
            step = np.zeros(3)
            step[k] = 1e-7
            slope = chart.signed_distance(sp.point + step) - chart.signed_distance(sp.point - step)
            assert slope / 2e-7 == pytest.approx(sp.normal[k], abs=1e-6)
        foot, normal = chart.nearest(sp.point + 0.01 * sp.normal)
        np.testing.assert_allclose(foot, sp.point, atol=1e-15)
        np.testing.assert_allclose(normal, sp.normal, atol=1e-12)


def test_rounded_box_side_is_the_rounded_rectangle_chart():
    """On |v| <= c the belt around z is the planar case's lateral chart (same u, v)."""
    rectangle = RoundedRectangle(0.03, 0.05, 0.02, 0.08)
    rng = np.random.default_rng(4)
    for _ in range(50):
        xi = np.array([rng.uniform(0.0, rectangle.perimeter), rng.uniform(-0.04, 0.04)])
        got, want = BOX.chart_derivatives(xi), rectangle.chart_derivatives(xi)
        for name in ("c", "c_u", "c_v", "c_uu", "c_uv", "c_vv"):
            np.testing.assert_allclose(getattr(got, name), getattr(want, name), atol=1e-15)


@pytest.mark.parametrize(
    ("xi", "expected"),
    [
        ((0.02, 0.0), [[0.0, 0.0], [0.0, 0.0]]),  # the +x face
        ((0.065, 0.01), [[50.0, 0.0], [0.0, 0.0]]),  # a vertical edge: curved around
        ((0.02, 0.05), [[0.0, 0.0], [0.0, 50.0]]),  # a top edge: curved along the meridian
        ((0.065, -0.055), [[50.0, 0.0], [0.0, 50.0]]),  # a corner: a sphere of radius r
    ],
)
def test_rounded_box_curvature_by_region(xi, expected):
    np.testing.assert_allclose(BOX.evaluate(xi).curvature, expected, atol=1e-9)


def test_rounded_box_latitude_and_domain():
    """v = c + r phi on the rims; the domain ends at the latitude limit; the caps are outside."""
    sp = BOX.evaluate([0.02, 0.04 + 0.02 * 0.5])  # the +x top edge at phi = 0.5 rad
    np.testing.assert_allclose(sp.normal, [math.cos(0.5), 0.0, math.sin(0.5)], atol=1e-12)
    assert BOX.latitude(sp.point) == pytest.approx(0.5)
    assert BOX.axes[1].upper == pytest.approx(0.04 + 0.02 * math.pi / 3)
    # the top face's centre: latitude 90 deg, projected onto the chart's edge
    top = np.array([0.0, 0.0, 0.06])
    assert BOX.latitude(top) == pytest.approx(math.pi / 2)
    assert BOX.project(top)[1] == pytest.approx(BOX.axes[1].upper)
    assert BOX.best_axis(top) in ("x", "y")
    with pytest.raises(ChartDomainError, match="v = "):
        BOX.evaluate([0.0, 0.07])


def test_rounded_box_atlas_covers_the_box():
    """Every surface point lies in some belt at latitude <= asin(1/sqrt(3)) (35.26 deg)."""
    rng = np.random.default_rng(8)
    charts = dict(zip("xyz", BOX.atlas()))
    worst = 0.0
    for direction in rng.normal(size=(2000, 3)):
        point, normal = BOX.nearest(0.2 * direction / np.linalg.norm(direction))
        chart = charts[BOX.best_axis(point)]
        latitude = abs(chart.latitude(point))
        worst = max(worst, latitude)
        xi = chart.project(point)
        np.testing.assert_allclose(chart.point(xi), point, atol=1e-12)
        np.testing.assert_allclose(chart.normal(xi), normal, atol=1e-9)
    assert worst <= math.asin(1 / math.sqrt(3)) + 1e-12
    assert worst > math.radians(30)  # the bound is nearly reached (near the corners' centres)


def test_rounded_box_bad_input():
    with pytest.raises(InvalidInput, match="axis must be one of"):
        RoundedBox(0.03, 0.05, 0.04, 0.02, axis="w")
    with pytest.raises(InvalidInput, match="latitude_limit"):
        RoundedBox(0.03, 0.05, 0.04, 0.02, latitude_limit=math.pi / 2)
    with pytest.raises(InvalidInput, match="radius"):
        RoundedBox(0.03, 0.05, 0.04, 0.0)
    with pytest.raises(InvalidInput, match="flat_half_y"):
        RoundedBox(0.03, -0.05, 0.04, 0.02)


def test_rounded_box_without_flats_is_a_sphere():
    """a = b = c = 0: the belt chart is the sphere of radius r (longitude r u, latitude v/r)."""
    ball, sphere = RoundedBox(0.0, 0.0, 0.0, 0.05), Sphere(0.05)
    for xi in [(0.02, 0.01), (0.2, -0.04), (0.3, 0.05)]:
        got = ball.evaluate(xi)
        want = sphere.evaluate([xi[0] / 0.05, xi[1] / 0.05])
        np.testing.assert_allclose(got.point, want.point, atol=1e-15)
        np.testing.assert_allclose(got.gauss_frame, want.gauss_frame, atol=1e-14)
        np.testing.assert_allclose(got.curvature, np.eye(2) / 0.05, atol=1e-9)


def test_rounded_box_atlas_charts_are_made_once_and_switch_halfway():
    charts = BOX.atlas()
    assert [c.axis for c in charts] == ["x", "y", "z"]
    assert BOX.with_axis("z") is BOX and charts[0].with_axis("y") is charts[1]
    assert BOX.atlas() == charts  # the same objects (their geometry memos are shared by contacts)
    switch = 0.5 * (math.asin(1 / math.sqrt(3)) + math.pi / 3)
    assert BOX.switch_latitude == pytest.approx(switch)
    v_switch = 0.04 + 0.02 * switch
    assert not BOX.needs_rechart(np.array([0.1, v_switch - 1e-9]))
    assert BOX.needs_rechart(np.array([0.1, -v_switch - 1e-9]))
    sp = BOX.evaluate([0.065, v_switch + 1e-3])  # a corner beyond the switch latitude
    best = BOX.chart_for(sp.point)
    assert best is not BOX and abs(best.latitude(sp.point)) <= math.asin(1 / math.sqrt(3))
    narrow = RoundedBox(0.03, 0.05, 0.04, 0.02, latitude_limit=math.radians(30))
    assert narrow.switch_latitude == math.inf  # that atlas does not cover the box
    assert not Sphere(0.1).needs_rechart(np.array([0.0, 1.5]))
    sphere = Sphere(0.1)
    assert sphere.chart_for([0.1, 0.0, 0.0]) is sphere
