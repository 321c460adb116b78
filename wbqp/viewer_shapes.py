"""Meshcat geometry of the viewer's shapes: the object surfaces and triangle meshes.

Pure numpy for the shapes themselves (outlines, prisms, rounded boxes as vertex and face
arrays); Meshcat's geometry classes are imported only inside the functions that build them.
Every object shape of a scenario (:data:`wbqp.scenario.OBJECT_SHAPES`, the surfaces of
:mod:`wbqp.model.surfaces`) has a drawing:

- ``rounded_rectangle``: the outline extruded along the object z axis (an OBJ prism);
- ``sphere``: a sphere; ``spheroid``: an ellipsoid of semi-axes ``(a, a, c)``;
- ``cylinder``: the disc extruded along the object z axis (caps closed);
- ``rounded_box``: the points at distance ``radius`` from the core box (a triangle mesh).

:class:`TriangleMesh` sends a mesh as binary arrays (float32 vertices, uint16 or uint32
faces): about 8 times smaller than the same mesh as OBJ text. Meshcat computes its vertex
normals in the browser.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import InvalidInput

FloatArray = np.ndarray
IntArray = np.ndarray

OBJECT_SHAPES = ("rounded_rectangle", "sphere", "spheroid", "cylinder", "rounded_box")
"""The object shapes the viewer draws (those of the scenario schema)."""

_UINT16 = 0x14  # Meshcat's msgpack extension codes of typed arrays
_UINT32 = 0x16
_FLOAT32 = 0x17


def rounded_rectangle_outline(
    flat_half_x: float, flat_half_y: float, radius: float, segments_per_arc: int = 12
) -> FloatArray:
    """Counter-clockwise outline of a rounded rectangle in its x-y plane.

    The shape is the Minkowski sum of the rectangle ``[-a, a] x [-b, b]`` and a disc of
    radius ``r`` (outer half-sizes ``a + r``, ``b + r``), as
    :class:`wbqp.model.surfaces.RoundedRectangle`.

    Args:
        flat_half_x: Half-length ``a`` of the flats parallel to x (m).
        flat_half_y: Half-length ``b`` of the flats parallel to y (m).
        radius: Corner radius ``r`` (m), positive.
        segments_per_arc: Straight segments per quarter circle.

    Returns:
        ``(4 * (segments_per_arc + 1), 2)`` points, no point repeated at the end.
    """
    if not radius > 0:
        raise InvalidInput(f"radius must be positive, got {radius!r}")
    corners = [
        (flat_half_x, flat_half_y),
        (-flat_half_x, flat_half_y),
        (-flat_half_x, -flat_half_y),
        (flat_half_x, -flat_half_y),
    ]
    points = []
    for k, (cx, cy) in enumerate(corners):
        for angle in np.linspace(k * math.pi / 2, (k + 1) * math.pi / 2, segments_per_arc + 1):
            points.append((cx + radius * math.cos(angle), cy + radius * math.sin(angle)))
    return np.array(points)


def prism_obj(outline: FloatArray, height: float) -> str:
    """Wavefront OBJ text of a convex outline extruded along z over ``[-h/2, h/2]``.

    Caps have normals -z / +z; the side has per-vertex normals (smooth shading on the arcs).

    Args:
        outline: ``(n, 2)`` counter-clockwise convex outline.
        height: Extrusion height ``h`` (m).

    Returns:
        The OBJ text (vertices, normals, triangular faces; 1-based indices).
    """
    n = len(outline)
    h = height / 2.0
    lines = [f"v {x:.6g} {y:.6g} {z:.6g}" for z in (-h, h) for x, y in outline]
    lines += [f"v 0 0 {-h:.6g}", f"v 0 0 {h:.6g}"]
    # Side normals: bisector of the adjacent edges' outward normals.
    edges = np.roll(outline, -1, axis=0) - outline
    edge_normals = np.column_stack([edges[:, 1], -edges[:, 0]])
    edge_normals /= np.linalg.norm(edge_normals, axis=1, keepdims=True)
    vertex_normals = edge_normals + np.roll(edge_normals, 1, axis=0)
    vertex_normals /= np.linalg.norm(vertex_normals, axis=1, keepdims=True)
    lines += [f"vn {nx:.6g} {ny:.6g} 0" for nx, ny in vertex_normals]
    lines += ["vn 0 0 -1", "vn 0 0 1"]
    bottom_center, top_center, down, up = 2 * n + 1, 2 * n + 2, n + 1, n + 2
    for i in range(n):
        j = (i + 1) % n
        b0, b1, t0, t1 = i + 1, j + 1, n + i + 1, n + j + 1
        lines.append(f"f {b0}//{i + 1} {b1}//{j + 1} {t1}//{j + 1}")
        lines.append(f"f {b0}//{i + 1} {t1}//{j + 1} {t0}//{i + 1}")
        lines.append(f"f {bottom_center}//{down} {b1}//{down} {b0}//{down}")
        lines.append(f"f {top_center}//{up} {t0}//{up} {t1}//{up}")
    return "\n".join(lines) + "\n"


def rounded_box_mesh(
    half_sizes: tuple[float, float, float], radius: float, segments: int = 8
) -> tuple[FloatArray, IntArray]:
    """Vertices and outward triangles of a rounded box (:class:`~wbqp.model.surfaces.RoundedBox`).

    The surface of the points at distance ``r`` from the core box ``[-a, a] x [-b, b] x
    [-c, c]``: a sphere of radius ``r`` cut into octants, each moved out to its corner of the
    core box. The cuts are kept as zero-width seams (each seam point twice, once per side),
    so that the seams' quads are the flat faces and the edges' quads the quarter cylinders;
    two triangles close each flat cap. The mesh is closed: every edge is shared by two
    triangles, in opposite directions.

    Args:
        half_sizes: The core box's half-sizes ``(a, b, c)`` (m), >= 0.
        radius: The edge and corner radius ``r`` (m), > 0.
        segments: Segments per quarter circle.

    Returns:
        ``(vertices (n, 3), faces (m, 3))``, faces counter-clockwise seen from outside.
    """
    if not radius > 0:
        raise InvalidInput(f"radius must be positive, got {radius!r}")
    a, b, c = (float(h) for h in half_sizes)
    if min(a, b, c) < 0:
        raise InvalidInput(f"half_sizes must be >= 0, got {half_sizes!r}")
    k = segments + 1
    # longitudes: four quarters of k samples (the quarter's signs of x, y); latitudes: two
    # halves of k samples each (the half's sign of z); the poles are rows of the grid.
    quarter = np.linspace(0.0, math.pi / 2, k)
    longitude = np.concatenate([quarter + q * math.pi / 2 for q in range(4)])
    signs_xy = np.repeat([[1, 1], [-1, 1], [-1, -1], [1, -1]], k, axis=0)
    half = np.linspace(0.0, math.pi / 2, k)
    latitude = np.concatenate([half - math.pi / 2, half])
    signs_z = np.repeat([-1.0, 1.0], k)
    lon, lat = np.meshgrid(longitude, latitude)  # (rows = latitudes, columns = longitudes)
    sphere = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)
    core = np.stack(
        [
            a * np.broadcast_to(signs_xy[:, 0], lon.shape),
            b * np.broadcast_to(signs_xy[:, 1], lon.shape),
            c * np.broadcast_to(signs_z[:, None], lon.shape),
        ],
        axis=-1,
    )
    vertices = (radius * sphere + core).reshape(-1, 3)
    rows, columns = lat.shape
    # a pole row holds one point per quarter (the cap's corner): merge its copies
    merged = np.arange(rows * columns).reshape(rows, columns)
    for row in (0, rows - 1):
        merged[row] = row * columns + (np.arange(columns) // k) * k
    faces = []
    for i in range(rows - 1):
        for j in range(columns):
            jn = (j + 1) % columns
            v00, v01 = merged[i, j], merged[i, jn]
            v10, v11 = merged[i + 1, j], merged[i + 1, jn]
            faces.append((v00, v01, v11))
            faces.append((v00, v11, v10))
    # the caps: the four corners of each flat cap (the pole rows, one point per quarter)
    for row, upward in ((0, False), (rows - 1, True)):
        corners = [row * columns + q * k for q in range(4)]
        first, second = (corners[0], corners[1], corners[2]), (corners[0], corners[2], corners[3])
        for tri in (first, second):
            faces.append(tri if upward else (tri[0], tri[2], tri[1]))
    triangles = np.array(faces, dtype=np.int64)
    distinct = (
        (triangles[:, 0] != triangles[:, 1])
        & (triangles[:, 1] != triangles[:, 2])
        & (triangles[:, 2] != triangles[:, 0])
    )
    triangles = triangles[distinct]  # the pole cells' collapsed triangles
    used, compact = np.unique(triangles, return_inverse=True)
    return vertices[used], compact.reshape(-1, 3)


@functools.cache
def _binary_mesh_class() -> type:
    """The Meshcat geometry class of :func:`triangle_mesh` (Meshcat imported on first use)."""
    import meshcat.geometry as mg
    import umsgpack

    def packed(kind: str, code: int, array: np.ndarray, item_size: int) -> dict[str, Any]:
        return {
            "itemSize": item_size,
            "type": kind,
            "array": umsgpack.Ext(code, array.tobytes()),
            "normalized": False,
        }

    class BinaryTriangleMesh(mg.Geometry):
        """A buffer geometry: float32 positions, uint16 or uint32 indices, no normals."""

        def __init__(self, vertices: np.ndarray, faces: np.ndarray):
            super().__init__()
            self.vertices, self.faces = vertices, faces

        def lower(self, object_data: Any) -> dict[str, Any]:
            del object_data
            small = self.faces.dtype == np.dtype("<u2")
            index = ("Uint16Array", _UINT16) if small else ("Uint32Array", _UINT32)
            return {
                "uuid": self.uuid,
                "type": "BufferGeometry",
                "data": {
                    "attributes": {"position": packed("Float32Array", _FLOAT32, self.vertices, 3)},
                    "index": packed(*index, self.faces, 1),
                },
            }

    return BinaryTriangleMesh


def triangle_mesh(vertices: ArrayLike, faces: ArrayLike) -> Any:
    """A Meshcat geometry of a triangle mesh: float32 vertices, uint16 (or uint32) faces.

    Meshcat's ``TriangularMeshGeometry`` always sends uint32 faces; this one halves them when
    the mesh has fewer than 65536 vertices. No normals are sent: the viewer computes vertex
    normals (``computeVertexNormals``) for a buffer geometry without them.

    Args:
        vertices: ``(n, 3)`` vertex positions (m).
        faces: ``(m, 3)`` vertex indices of the triangles.

    Returns:
        A ``meshcat.geometry.Geometry`` with the arrays as ``vertices`` and ``faces``.

    Raises:
        InvalidInput: for arrays of the wrong shape or a face index out of range.
    """
    points = np.ascontiguousarray(vertices, dtype="<f4")
    triangles = np.asarray(faces)
    if points.ndim != 2 or points.shape[1] != 3 or triangles.ndim != 2 or triangles.shape[1] != 3:
        raise InvalidInput(
            f"a triangle mesh needs (n, 3) vertices and (m, 3) faces, got {points.shape} and "
            f"{triangles.shape}"
        )
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(points)):
        raise InvalidInput(f"face indices must be in [0, {len(points)}), got out-of-range ones")
    index = np.ascontiguousarray(triangles, dtype="<u2" if len(points) < 65536 else "<u4")
    return _binary_mesh_class()(points, index)


def object_geometry(spec: Mapping[str, Any]) -> Any:
    """Meshcat geometry of a scenario's ``[object]`` section (in the object frame).

    Raises:
        InvalidInput: for a shape the viewer cannot draw (the message lists the known ones).
    """
    import meshcat.geometry as mg

    shape = spec.get("shape", "rounded_rectangle")
    if shape == "rounded_rectangle":
        outline = rounded_rectangle_outline(
            float(spec["flat_half_x"]), float(spec["flat_half_y"]), float(spec["radius"])
        )
        return mg.MeshGeometry(prism_obj(outline, float(spec["height"])), "obj")
    if shape == "sphere":
        return mg.Sphere(float(spec["radius"]))
    if shape == "spheroid":  # equatorial radius a in the x-y plane, polar along object z
        a = float(spec["radius"])
        return mg.Ellipsoid([a, a, float(spec["polar_radius"])])
    if shape == "cylinder":  # the disc extruded along the object z axis
        angles = np.linspace(0.0, 2 * math.pi, 64, endpoint=False)
        outline = float(spec["radius"]) * np.column_stack([np.cos(angles), np.sin(angles)])
        return mg.MeshGeometry(prism_obj(outline, float(spec["height"])), "obj")
    if shape == "rounded_box":
        halves = (
            float(spec["flat_half_x"]),
            float(spec["flat_half_y"]),
            float(spec["flat_half_z"]),
        )
        return triangle_mesh(*rounded_box_mesh(halves, float(spec["radius"])))
    raise InvalidInput(f"cannot draw object shape {shape!r} (known: {', '.join(OBJECT_SHAPES)})")


def ellipse_loops(semi_axes: tuple[float, ...], points: int = 96) -> list[FloatArray]:
    """The palm surface S as line loops in the object frame: ``(3, points)`` each.

    Two semi-axes (planar): the ellipse in the x-y plane. Three: the ellipsoid's three
    principal ellipses (x-y, y-z, z-x).
    """
    angles = np.linspace(0.0, 2 * math.pi, points, endpoint=False)
    cos, sin, zero = np.cos(angles), np.sin(angles), np.zeros_like(angles)
    if len(semi_axes) == 2:
        a, b = semi_axes
        return [np.vstack([a * cos, b * sin, zero])]
    a, b, c = semi_axes[:3]
    return [
        np.vstack([a * cos, b * sin, zero]),
        np.vstack([zero, b * cos, c * sin]),
        np.vstack([a * sin, zero, c * cos]),
    ]
