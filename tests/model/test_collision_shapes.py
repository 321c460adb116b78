"""Simplified collision shapes (wbqp.model.collision) on Alex: what they cost in accuracy.

The profile's ``[collision]`` section turns Alex's finger-link meshes into enclosing
capsules and every other mesh into its convex hull at load time. Both contain the mesh:
no mesh vertex lies outside (round-off only), and a distance to a shape is at most the
distance to the mesh and at least that less the over-coverage ``h`` (the largest distance
from the shape's surface to the mesh). The bounds asserted here are the ones the
docstring of wbqp.model.collision states.
"""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
import pytest

from wbqp.errors import InvalidInput
from wbqp.model.collision import enclosing_capsule, fit_shape, simplify_collision_model
from wbqp.model.profile import ProfileError, load_profile, profile_from_dict
from wbqp.model.robot import Robot

SIDES = ("Left", "Right")
FINGERS = ("index", "middle", "ring", "pinky")

# Over-coverage bounds (m) per link kind (both hands), from the measurements in
# wbqp.model.collision (20000 surface samples): an upper bound each shape's estimate must
# stay under (the estimate, a lower bound of the supremum, uses 3000 samples here), and a
# lower one showing that it measures something.
COVERAGE_BOUNDS = {
    "finger_L1": (0.008, 0.0105),
    "finger_L2": (0.004, 0.0055),
    "thumb_L1": (0.006, 0.0087),
    "thumb_L2": (0.006, 0.0085),
    "palm": (0.005, 0.0080),
    "wrist": (0.008, 0.0105),
}


def link_kind(geometry: str) -> str | None:
    """The row of COVERAGE_BOUNDS of a hand geometry (None: not a hand geometry)."""
    if geometry.endswith("_thumb_base_0"):
        return "palm"
    if geometry.endswith("PsyonicAbilityBaseLink_0"):
        return "wrist"
    for part in ("L1", "L2"):
        if geometry.endswith(f"_thumb_{part}_0"):
            return f"thumb_{part}"
        if any(geometry.endswith(f"_{f}_{part}_0") for f in FINGERS):
            return f"finger_{part}"
    return None


def unique_fits(robot: Robot):
    """One fit per distinct fitted shape (the 8 fingers of a kind share one)."""
    seen: dict[int, object] = {}
    for fit in robot.collision_fits.values():
        seen.setdefault(id(fit.shape), fit)
    return list(seen.values())


def test_the_profile_replaces_every_mesh(alex):
    model = alex.collision_model
    assert model.ngeoms == 44 and len(alex.collision_fits) == 44
    kinds = {name: fit.kind for name, fit in alex.collision_fits.items()}
    capsules = {name for name, kind in kinds.items() if kind == "capsule"}
    assert capsules == {
        f"{s}_{f}_{p}_0" for s in SIDES for f in (*FINGERS, "thumb") for p in ("L1", "L2")
    }  # "*_L1", "*_L2": capsules win over the "*" of convex
    for g in model.geometryObjects:
        expected = coal.Capsule if g.name in capsules else coal.ConvexBase
        assert isinstance(g.geometry, expected), g.name
        assert alex.collision_fits[g.name].link == str(alex.model.frames[g.parentFrame].name)


def test_no_mesh_vertex_lies_outside_its_shape(alex):
    hand = [fit for fit in unique_fits(alex) if link_kind(fit.geometry) is not None]
    assert len(hand) == 9  # 4 finger capsules + 2 thumb ones per side, shared; 2 palms; wrist
    for fit in hand:
        assert fit.max_outside() <= 1e-9, fit.geometry
        assert fit.volume >= fit.hull_volume * (1.0 - 1e-9)  # it contains the hull too
    capsule = alex.collision_fits["Left_index_L2_0"]
    assert 1.3 < capsule.volume_ratio < 1.7  # documented 1.49


def test_over_coverage_stays_within_the_stated_bounds(alex):
    measured = {}
    for fit in unique_fits(alex):
        kind = link_kind(fit.geometry)
        if kind is None:
            continue
        h = fit.coverage(count=3000, seed=1)
        low, high = COVERAGE_BOUNDS[kind]
        assert low <= h <= high, (fit.geometry, h)
        measured[kind] = max(measured.get(kind, 0.0), h)
    assert set(measured) == set(COVERAGE_BOUNDS)


def test_the_capsule_of_a_finger_link_sits_on_the_link(alex):
    """Radius and length of the documented fits, and the shape placed on the link's joint."""
    for name, radius, length in (
        ("Left_index_L1_0", 0.0115, 0.0319),
        ("Left_index_L2_0", 0.0089, 0.0319),
        ("Right_thumb_L2_0", 0.0154, 0.0546),
    ):
        fit = alex.collision_fits[name]
        assert fit.shape.radius == pytest.approx(radius, abs=5e-4)
        assert 2.0 * fit.shape.halfLength == pytest.approx(length, abs=1e-3)
    # the geometry's placement is the mesh's composed with the fit's: the capsule's centre
    # in the joint frame is the centre of the mesh's vertices' bounding box, roughly
    g = next(g for g in alex.collision_model.geometryObjects if g.name == "Left_index_L2_0")
    vertices = np.array(alex.collision_fits[g.name].mesh.vertices())
    box_centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    assert np.linalg.norm(g.placement.translation - box_centre) < 0.006


@pytest.mark.parametrize("name", ["Left_index_L1_0", "Right_thumb_L2_0", "Left_thumb_base_0"])
def test_a_distance_to_the_shape_is_below_the_mesh_distance_by_at_most_h(alex, name):
    """``d_mesh - h <= d_shape <= d_mesh`` for a small ball placed around the link."""
    fit = alex.collision_fits[name]
    h = fit.coverage(count=1000, seed=1)
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    ball = coal.Sphere(0.005)
    shape_pose = coal.Transform3s(fit.placement.rotation, fit.placement.translation)
    rng = np.random.default_rng(3)
    vertices = np.array(fit.mesh.vertices())
    centre = vertices.mean(axis=0)
    spread = float(np.linalg.norm(vertices - centre, axis=1).max())
    checked = 0
    for _ in range(60):
        direction = rng.standard_normal(3)
        direction /= np.linalg.norm(direction)
        p = centre + direction * spread * rng.uniform(1.0, 1.6)
        ball_pose = coal.Transform3s(np.eye(3), p)
        result.clear()
        d_mesh = coal.distance(fit.mesh, coal.Transform3s(), ball, ball_pose, request, result)
        result.clear()
        d_shape = coal.distance(fit.shape, shape_pose, ball, ball_pose, request, result)
        if d_mesh <= 0.0:
            continue  # the ball touches the mesh: a BVH has no signed distance to compare
        checked += 1
        assert d_shape <= d_mesh + 1e-7
        assert d_shape >= d_mesh - h - 1e-7
    assert checked >= 40


# ------------------------------------------------------------------------ the fitting


def capsule_points(radius: float, length: float, count: int, seed: int) -> np.ndarray:
    """Points on the surface of a capsule along z (centred), rotated and moved (seeded)."""
    rng = np.random.default_rng(seed)
    directions = rng.standard_normal((count, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    z = rng.uniform(-length / 2, length / 2, count)
    points = radius * directions
    points[:, 2] += np.where(
        np.abs(directions[:, 2]) > 0.5, np.sign(directions[:, 2]) * length / 2, z
    )
    rotation = pin.rpy.rpyToMatrix(0.3, -0.7, 1.1)
    return points @ rotation.T + np.array([0.01, -0.02, 0.03])


def test_enclosing_capsule_of_a_capsule_is_that_capsule():
    radius, length = 0.01, 0.04
    points = capsule_points(radius, length, 800, seed=4)
    a, b, r = enclosing_capsule(points)
    assert r == pytest.approx(radius, rel=0.03)
    assert np.linalg.norm(b - a) == pytest.approx(length, rel=0.05)
    axis = pin.rpy.rpyToMatrix(0.3, -0.7, 1.1)[:, 2]
    assert abs(float((b - a) @ axis)) / np.linalg.norm(b - a) > 0.999
    gaps = [np.linalg.norm(np.cross(p - a, b - a)) / np.linalg.norm(b - a) for p in points]
    assert max(gaps) <= r + 1e-12  # (within the segment's span every point is inside)


def test_enclosing_capsule_contains_every_point_and_is_reproducible():
    rng = np.random.default_rng(5)
    points = rng.standard_normal((400, 3)) * np.array([0.03, 0.01, 0.005])
    a, b, r = enclosing_capsule(points)
    d = b - a
    s = np.clip((points - a) @ d / (d @ d), 0.0, 1.0)
    distances = np.linalg.norm(points - (a + s[:, None] * d), axis=1)
    assert distances.max() <= r + 1e-12
    a2, b2, r2 = enclosing_capsule(points)
    np.testing.assert_array_equal(a, a2)
    np.testing.assert_array_equal(b, b2)
    assert r == r2
    volume = math.pi * r**2 * np.linalg.norm(d) + 4 / 3 * math.pi * r**3
    ball = float(np.linalg.norm(points - points.mean(axis=0), axis=1).max())
    assert volume < 4 / 3 * math.pi * ball**3  # better than the ball around the centroid


def test_enclosing_capsule_of_one_point_is_a_point():
    a, b, r = enclosing_capsule(np.array([[0.1, 0.2, 0.3]]))
    np.testing.assert_allclose(a, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(b, [0.1, 0.2, 0.3])
    assert r == 0.0


@pytest.mark.parametrize("points", [np.zeros((0, 3)), np.zeros((4, 2)), np.full((2, 3), np.nan)])
def test_enclosing_capsule_refuses_bad_points(points):
    with pytest.raises(InvalidInput, match="points"):
        enclosing_capsule(points)


def test_fit_shape_refuses_an_unknown_kind(alex):
    mesh = alex.collision_fits["Left_index_L2_0"].mesh
    with pytest.raises(InvalidInput, match="capsule, convex"):
        fit_shape(mesh, "ellipsoid")


# ------------------------------------------------------------------- profile and loading


def planar_profile(collision: dict) -> object:
    """The planar robot's profile with a ``[collision]`` section."""
    base = load_profile("planar_bimanual")
    data = {"robot": {"urdf": str(base.urdf), "fingertips": list(base.fingertips)}}
    data["collision"] = collision
    return profile_from_dict(data, name="planar_with_collision")


def test_the_planar_robot_keeps_its_shapes():
    robot = Robot.load("planar_bimanual")
    assert robot.collision_fits == {}
    before = [type(g.geometry).__name__ for g in robot.collision_model.geometryObjects]
    assert "Cylinder" in before and "Sphere" in before
    # a [collision] section naming primitives leaves them alone (they are not meshes)
    robot2 = Robot.load("planar_bimanual", profile=planar_profile({"capsules": ["*"]}))
    assert robot2.collision_fits == {}
    assert [type(g.geometry).__name__ for g in robot2.collision_model.geometryObjects] == before


@pytest.mark.parametrize(
    ("collision", "match"),
    [
        ({"capsules": ["A_finger*", "nothing_*"]}, r"collision\.capsules\[1\] = 'nothing_\*'"),
        ({"convex": ["zz"]}, r"collision\.convex\[0\] = 'zz': matches no geometry"),
    ],
)
def test_a_pattern_that_matches_nothing_is_refused(collision, match):
    with pytest.raises(ProfileError, match=match):
        Robot.load("planar_bimanual", profile=planar_profile(collision))


@pytest.mark.parametrize(
    ("collision", "match"),
    [
        ({"spheres": ["*"]}, r"unknown key collision\.spheres \(known: capsules, convex\)"),
        ({"capsules": "*_L1"}, r"collision\.capsules must be a list of names"),
        ({"convex": [1]}, r"collision\.convex must be a list of names"),
    ],
)
def test_the_collision_section_is_validated(collision, match):
    with pytest.raises(ProfileError, match=match):
        planar_profile(collision)


def test_simplify_refuses_a_pattern_that_matches_nothing(alex):
    with pytest.raises(InvalidInput, match="'nope' matches no geometry"):
        simplify_collision_model(alex.model, alex.collision_model, capsules=["nope"])
