import math

import numpy as np
import pytest

from wbqp.errors import ChartDomainError, InvalidInput, WbqpError
from wbqp.model.surfaces import Cylinder, RoundedRectangle, Sphere, Spheroid

CASE_OBJECT = RoundedRectangle(0.05, 0.02, 0.02, 0.04)
SURFACES = {
    "rounded_rectangle": (CASE_OBJECT, [(0.01, 0.0), (0.03, 0.01), (0.1, -0.015), (0.31, 0.005)]),
    "sphere": (Sphere(0.1), [(0.3, 0.2), (-2.0, -1.0), (3.0, 0.7)]),
    "spheroid": (Spheroid(0.1, 0.05), [(0.3, 0.2), (-2.0, -1.0), (1.0, 0.4)]),
    "cylinder": (Cylinder(0.05, 0.2), [(0.3, 0.02), (-2.5, -0.09)]),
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
