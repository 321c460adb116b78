"""Simplified collision geometry: enclosing capsules and convex hulls made from meshes.

Some robots' collision meshes are their high-poly visual meshes (Alex: 44 meshes of 62 to
5250 vertices). A distance query on such a mesh is slow and its penetration depth is not
defined (a BVH is a triangle soup), so a robot profile may ask for simpler shapes
(``[collision]`` in :mod:`wbqp.model.profile`), made once at load time from each mesh:

- ``capsules``: the **enclosing capsule** of the mesh, of (locally) least volume: the
  axis starts at the principal axis of the mesh's convex hull and is refined by a pattern
  search over its direction; for each direction the centre line passes through the centre
  of the smallest circle enclosing the hull's projection, and the radius ``r`` (and with
  it the segment ends, ``t1 = max_i (t_i - sqrt(r^2 - rho_i^2))``, ``t0`` alike) minimises
  the volume ``pi r^2 L + 4/3 pi r^3``. Every vertex lies inside by construction. Smooth,
  so its distance has a unique witness point and a continuous gradient.
- ``convex``: the **convex hull** of the mesh (qhull, through coal).

Both contain the mesh, so a distance they give is never larger than the mesh's: a
clearance kept on the simplified shapes is kept on the meshes. The error is one-sided:
``d_mesh - h <= d_shape <= d_mesh`` where ``h``, the *over-coverage*, is the largest
distance from a point of the shape's surface to the mesh (``ShapeFit.coverage`` estimates
it by sampling the surface). Measured on Alex, both hands (``h`` from 20000 surface
samples; the largest distance of a mesh vertex outside its shape is 0, below 1e-17 m;
``tests/model/test_collision_shapes.py`` asserts these bounds):

| geometry | kind | r (mm) | L (mm) | h (mm) | shape / hull volume |
| --- | --- | --- | --- | --- | --- |
| finger L1 (8, one mesh) | capsule | 11.5 | 31.9 | 10.0 | 1.75 |
| finger L2 (8, one mesh) | capsule | 8.9 | 31.9 | 4.9 | 1.49 |
| thumb L1, left / right | capsule | 11.8 / 11.9 | 26.9 / 25.7 | 8.2 / 7.2 | 2.19 / 2.20 |
| thumb L2, left / right | capsule | 15.4 / 15.3 | 54.6 / 55.4 | 6.9 / 8.0 | 1.62 / 1.61 |
| palm `*_thumb_base`, left / right | convex | | | 7.5 / 7.6 | 1 |
| wrist flange `*PsyonicAbilityBaseLink` | convex | | | 9.9 | 1 |

(The gripper-yaw link, a ring, has ``h = 40.8`` mm: its hull spans the hole, which the
wrist flange fills anyway. Arm and body hulls: 15-82 mm, hollow and U-shaped links.)
Where a capsule pad touches the object the capsule reaches 2.4-2.9 mm beyond the pad
point.

Timing at the spheroid hand-over placement B (coal 3.0, one query, best of 5 loops on a
shared 2-core machine; ``PYTHONPATH=. python benchmarks/alex_distance_queries.py``):
proximal finger capsule against the object's ellipsoid 2.6 us (its mesh: 550 us), the
closest pair of the two hands (capsules ``Left_ring_L2``, ``Right_thumb_L2``) 1.0 us
(meshes: 40 us; 5.3 mm apart on the capsules, 8.0 mm on the meshes), palm hull against
palm hull 2.7 us (meshes: 690 us). Whole evaluations: ``ObjectClearance`` of the 10
proximal links 66 us (meshes: 5.0 ms), ``HandClearance`` of the two hands 0.58 ms (meshes:
3.5 ms). Fitting the 44 shapes adds 0.18 s to loading Alex (0.53 s with the meshes).
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
from collections.abc import Sequence
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from .._validate import FloatArray
from ..errors import InvalidInput

__all__ = [
    "SHAPE_KINDS",
    "ShapeFit",
    "enclosing_capsule",
    "fit_shape",
    "matching_geometries",
    "simplify_collision_model",
]

SHAPE_KINDS = ("capsule", "convex")
"""The simplified shapes a mesh can be replaced by."""

_QHULL_OPTIONS = "Qt"  # coal's default: triangulated output
_RADIUS_GRID = 24  # radii tried per pass of the 1-D volume search
_RADIUS_PASSES = 3
_AXIS_STEP = 0.1  # initial pattern-search step of the axis direction (rad)
_AXIS_TOLERANCE = 1e-3  # final step (rad)
_CIRCLE_SLACK = 1e-12  # m^2: a point this close outside a circle counts as inside
_BLOCK = 256  # mesh vertices per block of the containment check


@dataclasses.dataclass(frozen=True)
class ShapeFit:
    """A simplified shape made from a mesh, and what it costs in accuracy.

    Attributes:
        geometry: Name of the geometry object it replaced.
        link: Name of the geometry's parent frame.
        kind: ``"capsule"`` or ``"convex"``.
        shape: The coal shape (capsule along its z axis, centred; or a convex hull).
        placement: Placement of ``shape`` in the mesh's frame.
        mesh: The mesh it replaces (coal BVH, in its own frame), kept for measurements.
        vertices: Number of mesh vertices.
        volume: Volume of ``shape`` (m^3).
        hull_volume: Volume of the mesh's convex hull (m^3).
    """

    geometry: str
    link: str
    kind: str
    shape: Any
    placement: pin.SE3
    mesh: Any
    vertices: int
    volume: float
    hull_volume: float

    @property
    def volume_ratio(self) -> float:
        """``volume / hull_volume`` (1 for a convex hull)."""
        return self.volume / self.hull_volume if self.hull_volume > 0.0 else math.inf

    def max_outside(self) -> float:
        """Largest distance (m) of a mesh vertex outside ``shape``, 0 when all are inside.

        Both kinds enclose the mesh by construction, so this is round-off (below 1e-9 m
        on Alex). Computed on demand (a convex hull checks every vertex on every face).
        """
        vertices = _mesh_vertices(self.mesh)
        R, p = self.placement.rotation, self.placement.translation
        local = (vertices - p) @ R  # in the shape's frame
        if self.kind == "capsule":
            radius, half = float(self.shape.radius), float(self.shape.halfLength)
            z = np.clip(local[:, 2], -half, half)
            gaps = np.sqrt(local[:, 0] ** 2 + local[:, 1] ** 2 + (local[:, 2] - z) ** 2) - radius
            return max(float(gaps.max()), 0.0)
        normals = np.array(self.shape.normals(), dtype=float)
        offsets = np.array(self.shape.offsets(), dtype=float)  # n . x + o <= 0 inside
        support = np.full(len(offsets), -math.inf)  # per face, in blocks (memory-bound)
        for start in range(0, local.shape[0], _BLOCK):
            block = local[start : start + _BLOCK] @ normals.T
            np.maximum(support, block.max(axis=0), out=support)
        return max(float((support + offsets).max()), 0.0)

    def surface_points(self, count: int = 2000, seed: int = 0) -> FloatArray:
        """Points (count, 3) on the shape's surface, in the mesh frame (seeded).

        A capsule: area-weighted on its cylinder and its two hemispheres. A convex hull:
        where rays from the hull's centroid in uniformly random directions leave it.
        """
        rng = np.random.default_rng(seed)
        if self.kind == "capsule":
            radius, half = float(self.shape.radius), float(self.shape.halfLength)
            cylinder_area, sphere_area = 4.0 * math.pi * radius * half, 4.0 * math.pi * radius**2
            on_cylinder = rng.random(count) < cylinder_area / (cylinder_area + sphere_area)
            angle = rng.uniform(0.0, 2.0 * math.pi, count)
            z = rng.uniform(-half, half, count)
            directions = rng.standard_normal((count, 3))
            directions /= np.linalg.norm(directions, axis=1)[:, None]
            caps = radius * directions
            caps[:, 2] += np.where(directions[:, 2] >= 0.0, half, -half)
            cylinder = np.column_stack((radius * np.cos(angle), radius * np.sin(angle), z))
            local = np.where(on_cylinder[:, None], cylinder, caps)
        else:
            points = np.array(self.shape.points(), dtype=float)
            normals = np.array(self.shape.normals(), dtype=float)
            offsets = np.array(self.shape.offsets(), dtype=float)  # n . x + o <= 0 inside
            centre = points.mean(axis=0)
            directions = rng.standard_normal((count, 3))
            directions /= np.linalg.norm(directions, axis=1)[:, None]
            rates = directions @ normals.T  # (count, faces)
            gaps = -(offsets + normals @ centre)  # > 0: the centre is inside every face
            with np.errstate(divide="ignore"):
                exits = np.where(rates > 0.0, gaps / rates, np.inf)
            local = centre + exits.min(axis=1)[:, None] * directions
        R, p = self.placement.rotation, self.placement.translation
        return np.asarray(local @ R.T + p, dtype=float)

    def coverage(self, count: int = 2000, seed: int = 0) -> float:
        """Over-coverage ``h`` (m): the largest distance from a surface point to the mesh.

        Estimated on :meth:`surface_points` (a lower bound of the supremum that tightens
        with ``count``); the points lie outside the mesh, so coal's unsigned distance to the
        mesh's triangles is their distance to the solid. A query on ``shape`` reads at most
        ``h`` less than on the mesh (and never more).
        """
        request, result = coal.DistanceRequest(), coal.DistanceResult()
        point, identity = coal.Sphere(0.0), coal.Transform3s()
        largest = 0.0
        for p in self.surface_points(count, seed):
            result.clear()
            d = coal.distance(
                point, coal.Transform3s(np.eye(3), p), self.mesh, identity, request, result
            )
            largest = max(largest, float(d))
        return largest


# ---------------------------------------------------------------------------- fitting


def enclosing_capsule(points: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """A capsule of (locally) least volume that contains ``points``.

    Args:
        points: (n, 3) points, n >= 1 (typically a convex hull's vertices).

    Returns:
        ``(a, b, r)``: the ends of the axis segment and the radius; every point lies within
        ``r`` of the segment ``[a, b]`` (``a = b`` for a sphere).

    Raises:
        InvalidInput: if ``points`` is not (n, 3), n >= 1, finite.
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] == 0 or not np.all(np.isfinite(P)):
        raise InvalidInput(f"points must be a finite (n, 3) array with n >= 1, got {P.shape}")
    centre = P.mean(axis=0)
    Q = P - centre
    _, vectors = np.linalg.eigh(Q.T @ Q)
    axis0 = vectors[:, 2]  # the principal axis
    e1, e2 = _orthonormal_pair(axis0)

    def direction(x: FloatArray) -> FloatArray:
        u = axis0 + x[0] * e1 + x[1] * e2
        return np.asarray(u / np.linalg.norm(u), dtype=float)

    x = np.zeros(2)
    best = _capsule_along(Q, direction(x))
    step = _AXIS_STEP
    while step >= _AXIS_TOLERANCE:  # pattern search over the axis direction
        improved = False
        for k in (0, 1):
            for sign in (1.0, -1.0):
                trial = x.copy()
                trial[k] += sign * step
                candidate = _capsule_along(Q, direction(trial), best[4])
                if candidate[0] < best[0]:
                    x, best, improved = trial, candidate, True
        if not improved:
            step /= 2.0
    _, a, b, radius, _ = best
    return centre + a, centre + b, radius


def _capsule_along(
    Q: FloatArray, u: FloatArray, support: Sequence[int] = ()
) -> tuple[float, FloatArray, FloatArray, float, tuple[int, ...]]:
    """``(volume, a, b, r, circle support)`` of the least-volume enclosing capsule along ``u``.

    The centre line passes through the centre of the smallest circle enclosing the points'
    projection on the plane normal to ``u`` (``support``: the previous circle's points,
    tried first); ``r`` is searched on a refined grid in ``[rho_max, r_sphere]``.
    """
    e1, e2 = _orthonormal_pair(u)
    t = Q @ u
    x, y = Q @ e1, Q @ e2
    cx, cy, _, support = _smallest_circle(np.column_stack((x, y)), support)
    x, y = x - cx, y - cy
    rho2 = x * x + y * y
    low = math.sqrt(float(rho2.max()))
    middle = 0.5 * (float(t.max()) + float(t.min()))
    high = math.sqrt(float((rho2 + (t - middle) ** 2).max()))  # the sphere at the middle
    best = (math.inf, 0.0, 0.0, high)
    grid = np.linspace(0.0, 1.0, _RADIUS_GRID)
    for _ in range(_RADIUS_PASSES):
        radii = low + (high - low) * grid
        roots = np.sqrt(np.maximum(radii[:, None] ** 2 - rho2[None, :], 0.0))
        t1 = (t[None, :] - roots).max(axis=1)
        t0 = (t[None, :] + roots).min(axis=1)
        lengths = np.maximum(t1 - t0, 0.0)
        volumes = math.pi * radii**2 * lengths + 4.0 / 3.0 * math.pi * radii**3
        k = int(np.argmin(volumes))
        if volumes[k] < best[0]:
            middle_k = 0.5 * (t0[k] + t1[k]) if t1[k] < t0[k] else None
            start, end = (middle_k, middle_k) if middle_k is not None else (t0[k], t1[k])
            best = (float(volumes[k]), float(start), float(end), float(radii[k]))
        spacing = (high - low) / (_RADIUS_GRID - 1)
        low, high = max(low, radii[k] - spacing), min(high, radii[k] + spacing)
    volume, start, end, radius = best
    line = cx * e1 + cy * e2
    return volume, line + start * u, line + end * u, radius, support


def _smallest_circle(
    xy: FloatArray, first: Sequence[int] = ()
) -> tuple[float, float, float, tuple[int, ...]]:
    """Centre, radius and support of the smallest circle enclosing 2-D points (Welzl).

    Iterative Welzl on plain Python floats (a few hundred points: faster than numpy
    passes). The points ``first`` (the support of a nearby problem's circle) are visited
    first, the others in a fixed shuffled order (seeded: reproducible); the expected work
    is linear. Returns ``(cx, cy, r, support)`` with the indices of the (up to three)
    points on the circle.
    """
    n = xy.shape[0]
    rest = [int(i) for i in np.random.default_rng(0).permutation(n) if int(i) not in first]
    order = [*first, *rest]
    X = xy[order, 0].tolist()
    Y = xy[order, 1].tolist()
    slack = _CIRCLE_SLACK
    cx, cy, r2 = X[0], Y[0], 0.0
    support: tuple[int, ...] = (0,)
    for i in range(1, n):
        if (X[i] - cx) ** 2 + (Y[i] - cy) ** 2 <= r2 + slack:
            continue
        cx, cy, r2 = X[i], Y[i], 0.0  # the circle of the first i + 1 has point i on it
        support = (i,)
        for j in range(i):
            if (X[j] - cx) ** 2 + (Y[j] - cy) ** 2 <= r2 + slack:
                continue
            cx, cy = 0.5 * (X[i] + X[j]), 0.5 * (Y[i] + Y[j])  # ... and point j
            r2 = (X[i] - cx) ** 2 + (Y[i] - cy) ** 2
            support = (i, j)
            for k in range(j):
                if (X[k] - cx) ** 2 + (Y[k] - cy) ** 2 <= r2 + slack:
                    continue
                cx, cy, r2 = _circumcircle((X[i], Y[i]), (X[j], Y[j]), (X[k], Y[k]))
                support = (i, j, k)
    return cx, cy, math.sqrt(r2), tuple(order[s] for s in support)


def _circumcircle(
    a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]
) -> tuple[float, float, float]:
    """``(cx, cy, r^2)`` of the circle through three points (collinear: the farthest pair's)."""
    ax, ay = a
    bx, by = b[0] - ax, b[1] - ay
    cx, cy = c[0] - ax, c[1] - ay
    det = 2.0 * (bx * cy - by * cx)
    if abs(det) < 1e-18:
        p, q = max(((a, b), (a, c), (b, c)), key=lambda pq: math.dist(pq[0], pq[1]))
        mx, my = 0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1])
        return mx, my, (p[0] - mx) ** 2 + (p[1] - my) ** 2
    b2, c2 = bx * bx + by * by, cx * cx + cy * cy
    ux = (cy * b2 - by * c2) / det
    uy = (bx * c2 - cx * b2) / det
    return ax + ux, ay + uy, ux * ux + uy * uy


def _orthonormal_pair(u: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors completing ``u`` to a right-handed orthonormal basis."""
    ux, uy, uz = (float(c) for c in u)
    if abs(ux) < 0.9:  # u x e_x
        e1 = np.array([0.0, uz, -uy])
    else:  # u x e_y
        e1 = np.array([-uz, 0.0, ux])
    e1 /= np.linalg.norm(e1)
    a, b, c = (float(v) for v in e1)
    return e1, np.array([uy * c - uz * b, uz * a - ux * c, ux * b - uy * a])


def _mesh_vertices(mesh: Any) -> FloatArray:
    return np.array(mesh.vertices(), dtype=float).reshape(-1, 3)


def _hull(mesh: Any) -> Any:
    """The convex hull of a coal mesh (qhull; triangles kept, so it has a volume)."""
    mesh.buildConvexHull(True, _QHULL_OPTIONS)
    return mesh.convex


def fit_shape(mesh: Any, kind: str, geometry: str = "", link: str = "") -> ShapeFit:
    """The simplified shape of one coal mesh (in the mesh's frame).

    Args:
        mesh: A coal BVH mesh.
        kind: ``"capsule"`` or ``"convex"``.
        geometry: Name recorded in the fit.
        link: Parent frame name recorded in the fit.

    Raises:
        InvalidInput: for another ``kind``, or a mesh without vertices.
    """
    if kind not in SHAPE_KINDS:
        raise InvalidInput(f"kind must be one of {', '.join(SHAPE_KINDS)}, got {kind!r}")
    vertices = _mesh_vertices(mesh)
    if vertices.shape[0] == 0:
        raise InvalidInput(f"mesh of geometry {geometry!r} has no vertices")
    hull = _hull(mesh)
    hull_volume = float(hull.computeVolume())
    if kind == "convex":
        return ShapeFit(
            geometry,
            link,
            kind,
            hull,
            pin.SE3.Identity(),
            mesh,
            int(vertices.shape[0]),
            hull_volume,
            hull_volume,
        )
    a, b, radius = enclosing_capsule(np.array(hull.points(), dtype=float))
    axis = b - a
    length = float(np.linalg.norm(axis))
    u = axis / length if length > 0.0 else np.array([0.0, 0.0, 1.0])
    rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), u).matrix()
    placement = pin.SE3(np.array(rotation), 0.5 * (a + b))
    volume = math.pi * radius**2 * length + 4.0 / 3.0 * math.pi * radius**3
    return ShapeFit(
        geometry,
        link,
        kind,
        coal.Capsule(radius, length),
        placement,
        mesh,
        int(vertices.shape[0]),
        volume,
        hull_volume,
    )


# ------------------------------------------------------------------- on a geometry model


def matching_geometries(
    model: pin.Model, geometry_model: pin.GeometryModel, pattern: str
) -> list[int]:
    """Indices of the geometries whose name or parent frame's name matches ``pattern``.

    ``pattern`` is a name or a shell-style pattern (``fnmatch``: ``*``, ``?``, ``[..]``),
    matched case-sensitively.
    """
    found = []
    for index, g in enumerate(geometry_model.geometryObjects):
        link = str(model.frames[int(g.parentFrame)].name)
        if fnmatch.fnmatchcase(str(g.name), pattern) or fnmatch.fnmatchcase(link, pattern):
            found.append(index)
    return found


def simplify_collision_model(
    model: pin.Model,
    geometry_model: pin.GeometryModel,
    capsules: Sequence[str] = (),
    convex: Sequence[str] = (),
) -> dict[str, ShapeFit]:
    """Replace mesh geometries by their enclosing capsules or convex hulls, in place.

    Each pattern names geometries by geometry-object or parent-frame name (see
    :func:`matching_geometries`). A geometry named by both lists becomes a capsule; one
    that is not a mesh (a URDF cylinder, sphere, box) is left as it is. Shapes are fitted
    once per mesh file and scale, and placed with the geometry's placement composed with
    the fit's.

    Returns:
        The fit of every replaced geometry, by geometry-object name.

    Raises:
        InvalidInput: naming a pattern that matches no geometry (and listing the links).
    """
    kinds: dict[int, str] = {}
    for kind, patterns in (("convex", convex), ("capsule", capsules)):  # capsules win
        for pattern in patterns:
            found = matching_geometries(model, geometry_model, pattern)
            if not found:
                frames = [int(g.parentFrame) for g in geometry_model.geometryObjects]
                links = sorted({str(model.frames[f].name) for f in frames})
                raise InvalidInput(
                    f"collision pattern {pattern!r} matches no geometry (links: {', '.join(links)})"
                )
            for index in found:
                kinds[index] = kind
    fits: dict[str, ShapeFit] = {}
    done: dict[tuple[str, tuple[float, ...], str], ShapeFit] = {}
    for index in sorted(kinds):
        g = geometry_model.geometryObjects[index]
        mesh = g.geometry
        if not isinstance(mesh, coal.BVHModelBase):
            continue
        kind = kinds[index]
        link = str(model.frames[int(g.parentFrame)].name)
        key = (str(g.meshPath), tuple(float(s) for s in g.meshScale), kind)
        fit = done.get(key)
        if fit is None or not str(g.meshPath):
            fit = fit_shape(mesh, kind, str(g.name), link)
            done[key] = fit
        else:  # the same mesh: share the shape, record this geometry's names
            fit = dataclasses.replace(fit, geometry=str(g.name), link=link)
        g.geometry = fit.shape
        g.placement = g.placement * fit.placement
        fits[str(g.name)] = fit
    return fits
