"""The compiled row assembly (``wbqp.model.kernels``) against the pure-Python reference.

Both paths on the same states: the grasp kinematics (``J~``, ``G^T`` and every contact's
quantities) on the planar exchange and on Alex (every surface type, pad frames, Euler
bases), the fingertips' manipulability gradients, and the whole stage-1 levels of the
planar exchange, to 1e-12.
"""

import math

import numpy as np
import pytest

from tests.helpers import exchange_start, random_states
from tests.model.test_grasp_3d import SURFACE_CASES, near_singular_state
from tests.model.test_grasp_3d import setup as alex_grasp
from wbqp.errors import ChartDomainError, InvalidInput
from wbqp.model import kernels
from wbqp.model.contact import _UNPACKED as UNPACKED
from wbqp.tasks import ObjectPoseTask

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

TOL = 1e-12
FIELDS = (
    "rotation_object",
    "position_object",
    "contact_point",
    "contact_normal",
    "point_object_frame",
    "normal_object_frame",
    "c_xi",
    "dn_xi",
    "grasp_transpose",
    "eta_jacobian",
    "compression_jacobian",
)


@pytest.fixture
def path():
    """Restores the process's setting after a test that switches paths."""
    previous = kernels.ENABLED
    yield
    kernels.set_enabled(previous)


def both(fun):
    """``fun()`` on the pure path, then on the compiled path."""
    kernels.set_enabled(False)
    pure = fun()
    kernels.set_enabled(True)
    return pure, fun()


def assert_same_kinematics(grasp, state):
    pure, compiled = both(lambda: grasp._evaluate(state.replace()))
    assert grasp._evaluate_compiled(state.replace()) is not None  # the kernel, no fallback
    assert compiled._kernel_rows is not None and pure._kernel_rows is None
    for gk in (pure, compiled):  # the stacked points and normals are each contact's, exactly
        points, normals = gk.object_frame_points()
        np.testing.assert_array_equal(points, [ck.point_object_frame for ck in gk.contacts])
        np.testing.assert_array_equal(normals, [ck.normal_object_frame for ck in gk.contacts])
    np.testing.assert_allclose(compiled.jacobian, pure.jacobian, rtol=0, atol=TOL)
    np.testing.assert_allclose(compiled.grasp_transpose, pure.grasp_transpose, rtol=0, atol=TOL)
    assert len(compiled.contacts) == len(pure.contacts)
    for a, b in zip(compiled.contacts, pure.contacts):
        for field in FIELDS:
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=0, atol=TOL)
        for name in UNPACKED:  # the floats unpacked from the kernel's row on first use
            np.testing.assert_allclose(
                np.array(getattr(a, name)), np.array(getattr(b, name)), rtol=0, atol=TOL
            )
    for a, b in zip(compiled.fingertip_jacobians, pure.fingertip_jacobians):
        np.testing.assert_array_equal(a, b)
    # the quantities read from the contacts' floats: residuals and pose errors
    for scale in (1.0, 0.05):
        r_pure, r_compiled = both(lambda s=scale: grasp.residual_vectors(state.replace(), s))
        for a, b in zip(r_compiled, r_pure):
            np.testing.assert_allclose(a, b, rtol=0, atol=TOL)
    e_pure, e_compiled = both(lambda: grasp.object_pose_errors(state.replace()))
    np.testing.assert_allclose(e_compiled, e_pure, rtol=0, atol=TOL)


def test_planar_grasp_kinematics_match_the_reference(planar_robot, path):
    grasp, state = exchange_start(planar_robot)
    for s in [state, *random_states(grasp, state, count=4, seed=3)]:
        assert_same_kinematics(grasp, s)


@pytest.mark.parametrize("angle", [math.pi, math.pi - 1e-7, 1e-8, 2.0])
def test_pose_errors_match_the_reference_near_and_far_from_pi(planar_robot, path, angle):
    from wbqp.model.rotations import rot_x, rot_z

    grasp, state = exchange_start(planar_robot)
    R_o = grasp.evaluate(state).contacts[0].rotation_object
    for R_d in (rot_z(angle) @ R_o, rot_x(angle) @ R_o):
        s = state.replace(object_rotation=R_d, object_velocity=np.arange(6.0))
        e_pure, e_compiled = both(lambda s=s: grasp.object_pose_errors(s.replace()))
        np.testing.assert_allclose(e_compiled, e_pure, rtol=0, atol=TOL)
        task = ObjectPoseTask(gain=7.0)
        r_pure, r_compiled = both(lambda s=s, t=task: t.compute_rows(grasp, s.replace()))
        np.testing.assert_allclose(r_compiled.lower, r_pure.lower, rtol=0, atol=1e-11)
        np.testing.assert_allclose(r_compiled.A, r_pure.A, rtol=0, atol=TOL)


def test_planar_stage_one_levels_match_the_reference(planar_robot, path):
    from wbqp.control.build import build_stack
    from wbqp.scenario import load_scenario

    grasp, state = exchange_start(planar_robot)
    stack = build_stack(load_scenario("object_exchange"), planar_robot)
    for s in [state, *random_states(grasp, state, count=3, seed=5, scale=0.02)]:
        (lv_pure, hard_pure), (lv_compiled, hard_compiled) = both(
            lambda s=s: stack.solver_levels(grasp, s.replace())
        )
        assert [lv.name for lv in lv_compiled] == [lv.name for lv in lv_pure]
        for a, b in zip([*lv_compiled, *hard_compiled], [*lv_pure, *hard_pure]):
            assert a.A.shape == b.A.shape
            np.testing.assert_allclose(a.A, b.A, rtol=0, atol=TOL)
            np.testing.assert_allclose(a.lower, b.lower, rtol=0, atol=TOL)
            np.testing.assert_allclose(a.upper, b.upper, rtol=0, atol=TOL)


@pytest.mark.parametrize("name", SURFACE_CASES)
def test_alex_grasp_kinematics_match_the_reference(alex, name, path):
    grasp, state = alex_grasp(alex, name)
    assert_same_kinematics(grasp, state)
    rebased, moved = grasp.rebased(near_singular_state(grasp, state, seed=2))
    assert any(c.theta_base is not None for c in rebased.contacts)  # Euler bases in the kernel
    assert_same_kinematics(rebased, moved)


@pytest.mark.parametrize(
    ("robot_name", "cases"),
    [("planar_robot", ((0, 1), (0, 1, 5), (5,))), ("alex", ((0, 1, 2), (0, 4)))],
)
def test_manipulability_batch_matches_the_reference(request, robot_name, cases, path):
    """Every fingertip's ``w`` and gradient; Alex's through the coupled kernel (its finger
    couplings and locked neck: one entry per row of ``S``)."""
    robot = request.getfixturevalue(robot_name)
    rng = np.random.default_rng(4)
    tips = robot.fingertips
    lower, upper = robot.lower_limits, robot.upper_limits
    for rows in cases:
        if robot_name == "alex":
            assert robot._batch_plan(tuple(tips), rows).driver is not None
        for _ in range(4):
            robot.update(rng.uniform(np.maximum(lower, -1.5), np.minimum(upper, 1.5)))
            (w0, g0, v0), (w1, g1, v1) = both(
                lambda rows=rows: robot._manipulability_batch(tips, rows)
            )
            assert v1 == v0
            np.testing.assert_allclose(w1, w0, rtol=1e-13, atol=1e-15)
            for f in range(len(tips)):
                if v0[f]:
                    scale = max(float(np.abs(g0[f]).max()), 1.0)
                    np.testing.assert_allclose(g1[f], g0[f], rtol=0, atol=TOL * scale)
            assert any(v0)


def test_compiled_path_raises_the_reference_errors(planar_robot, path):
    kernels.set_enabled(True)
    grasp, state = exchange_start(planar_robot)
    eta = state.eta.copy()
    eta[2, 1] = 1.0  # v far outside the rounded rectangle's height
    with pytest.raises(ChartDomainError, match="outside the chart domain"):
        grasp._evaluate(state.replace(eta=eta))
    compression = state.compression.copy()
    compression[1] = math.nan
    with pytest.raises(InvalidInput, match="compression"):
        grasp._evaluate(state.replace(compression=compression))


@pytest.mark.parametrize(
    "change",
    [
        lambda A, lo, up: None,
        lambda A, lo, up: A.__setitem__((1, 2), math.nan),
        lambda A, lo, up: A.__setitem__((0, 0), math.inf),
        lambda A, lo, up: lo.__setitem__(2, math.inf),
        lambda A, lo, up: up.__setitem__(0, -math.inf),
        lambda A, lo, up: lo.__setitem__(1, math.nan),
        lambda A, lo, up: up.__setitem__(3, lo[3] - 1.0),
    ],
)
def test_stacked_row_check_matches_the_reference(change):
    """The kernel's one-pass check of the stacked rows against the numpy reductions."""
    rng = np.random.default_rng(8)
    A = rng.normal(size=(4, 3))
    lo = rng.normal(size=4)
    up = lo + rng.uniform(0.0, 1.0, 4)
    up[1] = lo[1]
    lo[0] = -math.inf
    change(A, lo, up)
    reference = (
        math.isfinite(float(A.sum()))
        and float(lo.max()) < math.inf
        and float(up.min()) > -math.inf
        and bool((lo <= up).all())
    )
    assert kernels.rows_are_valid(A, lo, up) == reference


def test_given_charts_are_the_surfaces_charts_bit_for_bit():
    """``kernels.given_charts`` against ``_chart_lists(wrap(eta))`` of spheres, spheroids and
    cylinders, ``u`` wrapped from several periods away; a coordinate that is not finite
    (1) or outside its interval (2) is left to the Python path."""
    from wbqp.model.surfaces import Cylinder, Sphere, Spheroid

    surfaces = [Sphere(0.04), Spheroid(0.05, 0.03), Cylinder(0.03, 0.12)]
    rng = np.random.default_rng(21)
    eta = np.zeros((len(surfaces) * 40, 5))
    rows = []
    for k in range(eta.shape[0]):
        surface = surfaces[k % len(surfaces)]
        v_axis = surface.axes[1]
        eta[k, 0] = rng.uniform(-4.0 * math.pi, 4.0 * math.pi)
        eta[k, 1] = rng.uniform(v_axis.lower, v_axis.upper)
        rows.append(surface)
    kind = [kernels.CYLINDER_CHART if type(s) is Cylinder else kernels.SPHEROID_CHART for s in rows]
    params = [(s.radius, 0.0) if type(s) is Cylinder else s._semi_axes() for s in rows]
    axes = [
        [v for a in s.axes for v in (a.lower, a.upper, a.period, float(a.periodic))] for s in rows
    ]
    inputs = (
        np.arange(len(rows), dtype=np.int64),
        np.arange(len(rows), dtype=np.int64),
        np.array(kind, dtype=np.int64),
        np.array(params, dtype=float),
        np.array(axes, dtype=float),
    )
    chart = np.zeros((len(rows), 18))
    assert kernels.given_charts(eta, *inputs, chart) == 0
    for k, surface in enumerate(rows):
        want = [x for part in surface._chart_lists(surface.wrap(eta[k, :2])) for x in part]
        assert chart[k].tobytes() == np.array(want).tobytes()
    bad = eta.copy()
    bad[5, 1] = math.nan
    assert kernels.given_charts(bad, *inputs, np.zeros((len(rows), 18))) == 1
    bad = eta.copy()
    bad[4, 1] = 2.0  # v of a spheroid beyond its pole
    assert kernels.given_charts(bad, *inputs, np.zeros((len(rows), 18))) == 2


def test_sphere_contact_outside_its_chart_raises_the_reference_error(alex, path):
    kernels.set_enabled(True)
    grasp, state = alex_grasp(alex, "sphere")
    assert grasp._kernel_plan().given_kernel is not None  # the sphere's charts compiled
    eta = state.eta.copy()
    eta[grasp.active_indices[0], 1] = 2.0  # v beyond the pole
    with pytest.raises(ChartDomainError, match="outside the chart domain"):
        grasp._evaluate(state.replace(eta=eta))
