"""Every object shape has a drawing; the rounded box mesh is closed, outward and exact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbqp.errors import WbqpError
from wbqp.scenario import OBJECT_SHAPES as SCENARIO_SHAPES
from wbqp.viewer_shapes import (
    OBJECT_SHAPES,
    ellipse_loops,
    object_geometry,
    rounded_box_mesh,
    triangle_mesh,
)

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")  # no NaN normals

SIZES = {
    "rounded_rectangle": {"flat_half_x": 0.05, "flat_half_y": 0.02, "radius": 0.02, "height": 0.04},
    "sphere": {"radius": 0.1},
    "spheroid": {"radius": 0.035, "polar_radius": 0.06},
    "cylinder": {"radius": 0.06, "height": 0.25},
    "rounded_box": {"flat_half_x": 0.04, "flat_half_y": 0.03, "flat_half_z": 0.02, "radius": 0.01},
}


def test_the_viewer_draws_every_scenario_shape():
    assert set(OBJECT_SHAPES) == set(SCENARIO_SHAPES) == set(SIZES)
    kinds = {
        shape: type(object_geometry({"shape": shape, **SIZES[shape]})).__name__ for shape in SIZES
    }
    assert kinds["sphere"] == "Sphere" and kinds["spheroid"] == "Ellipsoid"
    spheroid = object_geometry({"shape": "spheroid", **SIZES["spheroid"]})
    np.testing.assert_allclose(np.diag(spheroid.intrinsic_transform())[:3], [0.035, 0.035, 0.06])
    box = object_geometry({"shape": "rounded_box", **SIZES["rounded_box"]})
    assert box.lower({})["data"]["index"]["type"] == "Uint16Array"
    with pytest.raises(WbqpError, match="known: rounded_rectangle, sphere, spheroid"):
        object_geometry({"shape": "torus"})


def _volume_and_edges(vertices, faces):
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)
    edges: dict[tuple[int, int], int] = {}
    for tri in faces.tolist():
        for u, v in zip(tri, tri[1:] + tri[:1]):
            edges[(u, v)] = edges.get((u, v), 0) + 1
    return volume, edges


def test_rounded_box_mesh_is_closed_outward_and_has_the_box_volume():
    half, r = (0.04, 0.03, 0.02), 0.01
    vertices, faces = rounded_box_mesh(half, r, segments=32)
    a, b, c = half
    # Steiner: core box + faces' slabs + edges' quarter cylinders + corners' sphere
    exact = 8 * a * b * c + 2 * r * 4 * (a * b + b * c + c * a) + math.pi * r**2 * 2 * (a + b + c)
    exact += 4 / 3 * math.pi * r**3
    volume, edges = _volume_and_edges(vertices, faces)
    assert volume > 0  # counter-clockwise seen from outside
    assert abs(volume - exact) / exact < 2e-3  # the polygonal arcs are inside the surface
    # every seam point is its own vertex: directed edges pair up with their reverses
    assert all(edges.get((v, u), 0) == count for (u, v), count in edges.items())
    distance_to_core = np.linalg.norm(np.maximum(np.abs(vertices) - np.array(half), 0.0), axis=1)
    np.testing.assert_allclose(distance_to_core, r, atol=1e-12)
    assert np.allclose(np.abs(vertices).max(axis=0), np.array(half) + r)


def test_triangle_mesh_sends_small_indices_as_uint16_and_checks_its_input():
    vertices, faces = rounded_box_mesh((0.0, 0.0, 0.0), 0.01, segments=4)
    lowered = triangle_mesh(vertices, faces).lower({})
    assert lowered["type"] == "BufferGeometry"
    assert len(lowered["data"]["attributes"]["position"]["array"].data) == 12 * len(vertices)
    assert len(lowered["data"]["index"]["array"].data) == 2 * faces.size
    many = np.zeros((70000, 3))
    assert triangle_mesh(many, [[0, 1, 69999]]).lower({})["data"]["index"]["type"] == "Uint32Array"
    with pytest.raises(WbqpError, match="face indices"):
        triangle_mesh(vertices, [[0, 1, len(vertices)]])
    with pytest.raises(WbqpError, match=r"\(n, 3\) vertices"):
        triangle_mesh(vertices[:, :2], faces)


def test_palm_surface_is_one_ellipse_planar_and_three_in_3d():
    (planar,) = ellipse_loops((0.10, 0.07))
    assert np.allclose(planar[2], 0.0) and np.isclose(planar[0].max(), 0.10)
    loops = ellipse_loops((0.12, 0.10, 0.08))
    assert len(loops) == 3
    for loop in loops:  # each on the ellipsoid
        np.testing.assert_allclose(((loop.T / [0.12, 0.10, 0.08]) ** 2).sum(axis=1), 1.0)
