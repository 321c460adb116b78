"""The object in PyBullet as a free rigid body (6 DOF, under gravity), and its surface.

:class:`FreeObject` is the base of a PyBullet multibody without joints: a uniform solid of
the scenario's mass with the inertia of its shape (:func:`solid_inertia`), a collision
shape for PyBullet's own contacts with the robot's other links (the pads are the plant's:
:mod:`wbqp.plants.bullet`), and the world's gravity. Its velocity coordinates are
``[v; omega]``: the linear velocity of its centre of mass (the object frame's origin) and
its angular velocity, both in the world frame, as PyBullet reports them
(``getBaseVelocity``). The plant applies the pads' wrench on it about the centre of mass
(``applyExternalForce`` at the centre and ``applyExternalTorque``, world frame); for the
linearly implicit step (:mod:`wbqp.plants.implicit`) it gives the mass matrix
``diag(m I, R I_o R^T)`` and the bias ``[-m g; omega x (R I_o R^T) omega]`` of the
Newton-Euler equations PyBullet integrates.

:func:`nearest_points` evaluates the surface for the pads: for points near it (object frame),
the nearest surface point, its outward normal and the signed gap along that normal, in
closed form for a :class:`~wbqp.model.surfaces.Sphere` and a
:class:`~wbqp.model.surfaces.RoundedBox`, by Newton's method in the meridian plane for a
:class:`~wbqp.model.surfaces.Spheroid`, on the lateral surface for a
:class:`~wbqp.model.surfaces.Cylinder`, and through the chart's projection otherwise.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._validate import FloatArray, as_scalar
from ..errors import InvalidInput
from ..model.rotations import matrix_from_quaternion, quaternion_from_matrix
from ..model.surfaces import Cylinder, RoundedBox, Sphere, Spheroid, Surface

__all__ = ["FreeObject", "cross_rows", "nearest_points", "solid_inertia"]

GRAVITY = np.array([0.0, 0.0, -9.81])
"""m/s^2: the world's gravity (the plant's ``setGravity``)."""

MESH_RESOLUTION = 24
"""Latitude circles (and twice as many meridians) of a convex collision mesh."""


def cross_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross products of (N, 3) arrays (either may be one (3,) row): ``a x b``.

    ``numpy.cross`` costs about 30 us a call on such small arrays; this a few.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def solid_inertia(surface: Surface, mass: float) -> FloatArray:
    """Principal moments (3,) (kg m^2) of a uniform solid bounded by ``surface``.

    Object frame = principal axes. Sphere ``2 m r^2 / 5``; spheroid (``a, a, c``)
    ``m (a^2 + c^2) / 5`` about x and y, ``2 m a^2 / 5`` about z; cylinder
    ``m (3 r^2 + h^2) / 12``, ``m r^2 / 2``; a rounded box as the box of its outer extents
    (``m (b^2 + c^2) / 3`` with half-extents ``a, b, c``: an upper bound).

    Raises:
        InvalidInput: for a surface without a solid (a rounded rectangle: the planar case).
    """
    m = as_scalar("mass", mass, positive=True)
    if isinstance(surface, Spheroid):
        a, c = surface.radius, surface.polar_radius
        return np.array([m * (a * a + c * c) / 5, m * (a * a + c * c) / 5, 2 * m * a * a / 5])
    if isinstance(surface, Sphere):
        return np.full(3, 2 * m * surface.radius**2 / 5)
    if isinstance(surface, Cylinder):
        r, h = surface.radius, surface.height
        side = m * (3 * r * r + h * h) / 12
        return np.array([side, side, m * r * r / 2])
    if isinstance(surface, RoundedBox):
        a, b, c = (half + surface.radius for half in surface.flat_halves)
        return m / 3 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    raise InvalidInput(f"no solid inertia for a {type(surface).__name__} (a 3-D object shape)")


def nearest_points(
    surface: Surface, points: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Gap along the normal (N,), outward normals (N, 3) and nearest points (N, 3).

    ``points`` (N, 3) are in the object frame; the gap is ``n . (p - c)``, positive
    outside. See the module for the method per surface.
    """
    local = np.asarray(points, dtype=float).reshape(-1, 3)
    if isinstance(surface, Spheroid):
        return _spheroid(surface.radius, surface.polar_radius, local)
    if isinstance(surface, Sphere):
        d = np.sqrt(np.einsum("ij,ij->i", local, local))
        safe = np.where(d > 1e-12, d, 1.0)
        normal = np.where((d > 1e-12)[:, None], local / safe[:, None], np.array([0.0, 0.0, 1.0]))
        return d - surface.radius, normal, surface.radius * normal
    if isinstance(surface, Cylinder):
        rho = np.hypot(local[:, 0], local[:, 1])
        safe = np.where(rho > 1e-12, rho, 1.0)
        normal = np.zeros_like(local)
        normal[:, 0] = np.where(rho > 1e-12, local[:, 0] / safe, 1.0)
        normal[:, 1] = np.where(rho > 1e-12, local[:, 1] / safe, 0.0)
        half = surface.height / 2
        point = surface.radius * normal
        point[:, 2] = np.clip(local[:, 2], -half, half)
        return rho - surface.radius, normal, point
    gaps, normals, nearest = [], [], []
    for p in local:
        if isinstance(surface, RoundedBox):
            c, n = surface.nearest(p)
        else:
            sp = surface.evaluate(surface.project(p))
            c, n = sp.point, sp.normal
        gaps.append(float(n @ (p - c)))
        normals.append(n)
        nearest.append(c)
    return np.array(gaps), np.array(normals), np.array(nearest)


def _spheroid(a: float, c: float, local: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`nearest_points` on the spheroid ``(rho / a)^2 + (z / c)^2 = 1``.

    In the meridian plane of each point (``rho`` from the axis, ``z``), the nearest point
    ``(a cos t, c sin t)`` solves ``(a^2 - c^2) sin t cos t - a rho sin t + c z cos t = 0``;
    Newton's method from the parametric angle of the scaled point.
    """
    gaps, normals, nearest = [], [], []
    e = a * a - c * c
    for x, y, z in local.tolist():
        rho = math.hypot(x, y)
        cu, su = (x / rho, y / rho) if rho > 1e-12 else (1.0, 0.0)
        t = math.atan2(z / c, rho / a)
        for _ in range(30):
            st, ct = math.sin(t), math.cos(t)
            f = e * st * ct - a * rho * st + c * z * ct
            df = e * (ct * ct - st * st) - a * rho * ct - c * z * st
            if df == 0.0:
                break
            step = f / df
            t = min(max(t - step, -math.pi / 2), math.pi / 2)
            if abs(step) < 1e-15:
                break
        st, ct = math.sin(t), math.cos(t)
        point = (a * ct * cu, a * ct * su, c * st)
        nx, ny, nz = c * ct * cu, c * ct * su, a * st
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        normal = (nx / norm, ny / norm, nz / norm)
        gaps.append(sum((p - q) * n for p, q, n in zip((x, y, z), point, normal)))
        normals.append(normal)
        nearest.append(point)
    return np.array(gaps), np.array(normals), np.array(nearest)


def _mesh_vertices(surface: Surface) -> list[list[float]]:
    """Points on the surface (object frame) whose convex hull approximates the solid."""
    vertices: list[list[float]] = []
    n = MESH_RESOLUTION
    for i in range(n + 1):
        v = -math.pi / 2 + math.pi * i / n
        for j in range(2 * n if 0 < i < n else 1):
            u = -math.pi + math.pi * j / n
            direction = np.array(
                [math.cos(v) * math.cos(u), math.cos(v) * math.sin(u), math.sin(v)]
            )
            _, _, point = nearest_points(surface, (10.0 * direction)[None, :])
            vertices.append(point[0].tolist())
    return vertices


class FreeObject:
    """The object as a free rigid body in a PyBullet client (see the module).

    Args:
        p: The ``pybullet`` module.
        cid: The physics client.
        surface: The object's surface (a 3-D shape).
        mass: Mass (kg).
        rotation: Start orientation (3, 3), world frame.
        position: Start position of the object frame (its centre of mass) (3,) (m).
        fixed: Weld it to the world (PyBullet mass 0: no coordinates).

    Attributes:
        body: The PyBullet body id.
        mass: Mass (kg).
        inertia: Principal moments (3,) (kg m^2), object frame.
        dofs: 6, or 0 when fixed.

    Raises:
        InvalidInput: for a surface without a solid, or a non-positive mass.
    """

    def __init__(
        self,
        p: Any,
        cid: int,
        surface: Surface,
        mass: float,
        rotation: FloatArray,
        position: FloatArray,
        *,
        fixed: bool = False,
    ):
        self._p, self._cid = p, cid
        self.surface = surface
        self.mass = as_scalar("object mass", mass, positive=True)
        self.inertia = solid_inertia(surface, self.mass)
        self.fixed = bool(fixed)
        self.dofs = 0 if self.fixed else 6
        self._start = (np.array(rotation, dtype=float), np.array(position, dtype=float))
        if isinstance(surface, Sphere) and not isinstance(surface, Spheroid):
            shape = p.createCollisionShape(p.GEOM_SPHERE, radius=surface.radius,
                                           physicsClientId=cid)  # fmt: skip
        elif isinstance(surface, Cylinder):
            shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=surface.radius,
                                           height=surface.height, physicsClientId=cid)  # fmt: skip
        else:
            shape = p.createCollisionShape(p.GEOM_MESH, vertices=_mesh_vertices(surface),
                                           physicsClientId=cid)  # fmt: skip
        R, o = self._start
        self.body = int(
            p.createMultiBody(
                baseMass=0.0 if self.fixed else self.mass,
                baseCollisionShapeIndex=shape,
                basePosition=o.tolist(),
                baseOrientation=quaternion_from_matrix(R).tolist(),
                physicsClientId=cid,
            )
        )
        if not self.fixed:
            p.changeDynamics(self.body, -1, localInertiaDiagonal=self.inertia.tolist(),
                             linearDamping=0.0, angularDamping=0.0,
                             physicsClientId=cid)  # fmt: skip
        self.rotation, self.position = R.copy(), o.copy()
        self.velocity, self.angular_velocity = np.zeros(3), np.zeros(3)

    def reset(self) -> None:
        """Back to the start pose, at rest."""
        R, o = self._start
        self._p.resetBasePositionAndOrientation(
            self.body, o.tolist(), quaternion_from_matrix(R).tolist(), physicsClientId=self._cid
        )
        self._p.resetBaseVelocity(self.body, [0.0] * 3, [0.0] * 3, physicsClientId=self._cid)
        self.read()

    def read(self) -> list[float]:
        """Read the pose and twist from PyBullet; returns them as one flat list (13,)."""
        p, cid = self._p, self._cid
        position, quaternion = p.getBasePositionAndOrientation(self.body, physicsClientId=cid)
        linear, angular = p.getBaseVelocity(self.body, physicsClientId=cid)
        self.position = np.array(position, dtype=float)
        self.rotation = matrix_from_quaternion(np.array(quaternion, dtype=float))
        self.velocity = np.array(linear, dtype=float)
        self.angular_velocity = np.array(angular, dtype=float)
        return [*position, *quaternion, *linear, *angular]

    @property
    def twist(self) -> FloatArray:
        """``[v; omega]`` (6,) (m/s, rad/s), world frame."""
        return np.concatenate([self.velocity, self.angular_velocity])

    def world_inertia(self) -> FloatArray:
        """``R I_o R^T`` (3, 3) (kg m^2)."""
        R = self.rotation
        return (R * self.inertia) @ R.T

    def mass_matrix(self) -> FloatArray:
        """``diag(m I, R I_o R^T)`` (6, 6) of the Newton-Euler equations."""
        M = np.zeros((6, 6))
        M[:3, :3] = self.mass * np.eye(3)
        M[3:, 3:] = self.world_inertia()
        return M

    def bias(self) -> FloatArray:
        """``[-m g; omega x (R I_o R^T) omega]`` (6,): what ``M a + bias = wrench`` leaves."""
        w = self.angular_velocity
        return np.concatenate([-self.mass * GRAVITY, cross_rows(w, self.world_inertia() @ w)])

    def apply(self, wrench: FloatArray) -> None:
        """A wrench ``[f; m]`` (world frame, moment about the centre of mass) for the next step."""
        if self.fixed:
            return
        p, cid = self._p, self._cid
        force, moment = [float(x) for x in wrench[:3]], [float(x) for x in wrench[3:6]]
        p.applyExternalForce(self.body, -1, force, self.position.tolist(), p.WORLD_FRAME,
                             physicsClientId=cid)  # fmt: skip
        p.applyExternalTorque(self.body, -1, moment, p.WORLD_FRAME, physicsClientId=cid)
