"""Object surfaces as orthogonal coordinate charts ``c(xi)`` (paper section II-B, docs/math.md).

A chart maps surface coordinates ``xi = (u, v)`` to a point of the surface, in the object
frame. Every chart here is orthogonal (``c_u . c_v = 0``) and right-handed: the outward
normal is ``n = c_u x c_v / |c_u x c_v|``. From the chart derivatives up to second order the
base class computes the Gauss frame ``R_co = [c_u/|c_u|, c_v/|c_v|, n]``, its derivative, the
metric ``M = diag(|c_u|, |c_v|)``, the curvature ``K = [x y]^T dn/dxi M^-1`` and the torsion
``T = y^T dx/dxi M^-1``. Concrete surfaces only provide the chart and its derivatives, plus a
projection of a point onto chart coordinates (to initialise contact variables).
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_scalar, as_vector
from ..errors import ChartDomainError, InvalidInput


@dataclass(frozen=True)
class ChartAxis:
    """Domain of one chart coordinate.

    Attributes:
        name: Coordinate name, for messages (``"u"``, ``"v"``).
        lower: Smallest value (for a periodic axis, the start of one period).
        upper: Largest value (for a periodic axis, ``lower + period``).
        periodic: Whether the coordinate wraps around (a closed curve, a longitude).
    """

    name: str
    lower: float
    upper: float
    periodic: bool = False

    @property
    def period(self) -> float:
        """Length of the axis (the period when periodic)."""
        return self.upper - self.lower


@dataclass(frozen=True)
class ChartDerivatives:
    """A chart and its partial derivatives up to second order at one point (object frame)."""

    c: FloatArray
    c_u: FloatArray
    c_v: FloatArray
    c_uu: FloatArray
    c_uv: FloatArray
    c_vv: FloatArray


@dataclass(frozen=True)
class SurfacePoint:
    """Differential geometry of a surface at chart coordinates ``xi`` (object frame).

    Attributes:
        xi: Chart coordinates (2,), wrapped into the domain.
        point: ``c(xi)`` (3,).
        c_xi: ``dc/dxi`` (3, 2), columns ``c_u``, ``c_v``.
        normal: Outward unit normal ``n`` (3,).
        normal_derivative: ``dn/dxi`` (3, 2).
        gauss_frame: ``R_co = [x, y, n]`` (3, 3), ``x = c_u/|c_u|``, ``y = c_v/|c_v|``.
        gauss_frame_derivative: ``dR_co/dxi`` (2, 3, 3), one matrix per coordinate.
        metric: ``M = diag(|c_u|, |c_v|)`` (2, 2).
        curvature: ``K = [x y]^T dn/dxi M^-1`` (2, 2), symmetric.
        torsion: ``T = y^T dx/dxi M^-1`` (1, 2).
    """

    xi: FloatArray
    point: FloatArray
    c_xi: FloatArray
    normal: FloatArray
    normal_derivative: FloatArray
    gauss_frame: FloatArray
    gauss_frame_derivative: FloatArray
    metric: FloatArray
    curvature: FloatArray
    torsion: FloatArray

    @property
    def frame_angular_jacobian(self) -> FloatArray:
        """``Omega`` (3, 2): angular velocity of ``R_co`` in the object frame per unit ``xidot``.

        Computed as ``vee(dR_co/dxi_k R_co^T)``; equal to docs/math.md's
        ``R_co [[[0, -1], [1, 0]] K M; T M]`` (checked in the tests).
        """
        R = self.gauss_frame.tolist()
        columns = []
        for dR in self.gauss_frame_derivative.tolist():  # W = dR R^T, (W21, W02, W10)
            columns.append(
                [_dot3(dR[2], R[1]), _dot3(dR[0], R[2]), _dot3(dR[1], R[0])],
            )
        return np.array(columns).T


def _dot3(a: list[float], b: list[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _norm3(a: list[float]) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _cross3(a: list[float], b: list[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _add3(a: list[float], b: list[float]) -> list[float]:
    return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]


def _unit_derivative(unit: list[float], length: float, second: list[float]) -> list[float]:
    """Derivative of ``w/|w|`` given ``w/|w|``, ``|w|`` and the derivative of ``w``."""
    s = _dot3(unit, second)
    return [(second[i] - unit[i] * s) / length for i in range(3)]


class _Geometry(NamedTuple):
    """A surface's first-order geometry at one point, as lists of floats (internal).

    ``dx[k]``, ``dy[k]``, ``dn[k]`` are the derivatives along ``xi_k`` of the Gauss frame's
    columns ``x``, ``y``, ``n``.
    """

    point: list[float]
    c_u: list[float]
    c_v: list[float]
    len_u: float
    len_v: float
    x: list[float]
    y: list[float]
    n: list[float]
    dx: tuple[list[float], list[float]]
    dy: tuple[list[float], list[float]]
    dn: tuple[list[float], list[float]]

    omega: list[list[float]]
    """:attr:`SurfacePoint.frame_angular_jacobian` as rows of a (3, 2) list."""


def _frame_angular_jacobian(
    x: list[float],
    y: list[float],
    n: list[float],
    dx: tuple[list[float], list[float]],
    dy: tuple[list[float], list[float]],
    dn: tuple[list[float], list[float]],
) -> list[list[float]]:
    """``Omega`` (3, 2) of eq. 9 from the Gauss frame ``[x y n]`` and its derivatives."""
    R0, R1, R2 = ([x[i], y[i], n[i]] for i in range(3))
    columns = []
    for k in range(2):
        dR = [[dx[k][i], dy[k][i], dn[k][i]] for i in range(3)]
        columns.append((_dot3(dR[2], R1), _dot3(dR[0], R2), _dot3(dR[1], R0)))
    return [[columns[0][i], columns[1][i]] for i in range(3)]


class Surface(ABC):
    """An object surface described by one orthogonal, right-handed chart ``c(xi)``."""

    axes: tuple[ChartAxis, ChartAxis]

    @abstractmethod
    def chart_derivatives(self, xi: FloatArray) -> ChartDerivatives:
        """Chart and derivatives at ``xi`` (already wrapped and inside the domain)."""

    @abstractmethod
    def project(self, point: ArrayLike) -> FloatArray:
        """Chart coordinates of the surface point nearest to ``point`` (object frame)."""

    def _chart_lists(self, xi: FloatArray) -> tuple[list[float], ...]:
        """:meth:`chart_derivatives` as six lists ``c, c_u, c_v, c_uu, c_uv, c_vv``."""
        d = self.chart_derivatives(xi)
        return (
            d.c.tolist(),
            d.c_u.tolist(),
            d.c_v.tolist(),
            d.c_uu.tolist(),
            d.c_uv.tolist(),
            d.c_vv.tolist(),
        )

    # -- domain -----------------------------------------------------------------------------

    def wrap(self, xi: ArrayLike) -> FloatArray:
        """Wrap periodic coordinates into their period and check the others are in range.

        Raises:
            ChartDomainError: if a non-periodic coordinate is outside its interval.
        """
        if type(xi) is np.ndarray and xi.shape == (2,) and xi.dtype == np.float64:
            values = xi.copy()  # the common internal case: skip the conversion
            if not (math.isfinite(values[0]) and math.isfinite(values[1])):
                values = as_vector("xi", xi, 2)  # raises, naming the entry
        else:
            values = as_vector("xi", xi, 2).copy()
        for k, axis in enumerate(self.axes):
            if axis.periodic:
                values[k] = axis.lower + math.fmod(values[k] - axis.lower, axis.period)
                if values[k] < axis.lower:
                    values[k] += axis.period
            elif not axis.lower - 1e-12 <= values[k] <= axis.upper + 1e-12:
                raise ChartDomainError(
                    f"{type(self).__name__}: {axis.name} = {float(values[k])!r} is outside "
                    f"the chart domain [{axis.lower}, {axis.upper}]"
                )
        return values

    def difference(self, xi_a: ArrayLike, xi_b: ArrayLike) -> FloatArray:
        """``xi_a - xi_b``, taking the shortest way around periodic coordinates."""
        delta = as_vector("xi_a", xi_a, 2) - as_vector("xi_b", xi_b, 2)
        for k, axis in enumerate(self.axes):
            if axis.periodic:
                delta[k] = (delta[k] + axis.period / 2) % axis.period - axis.period / 2
        return delta

    def margins(self, xi: ArrayLike) -> FloatArray:
        """Distances of ``xi`` to the lower and upper ends of each non-periodic axis (2, 2).

        Periodic axes have infinite margins.
        """
        values = as_vector("xi", xi, 2)
        out = np.full((2, 2), np.inf)
        for k, axis in enumerate(self.axes):
            if not axis.periodic:
                out[k] = (values[k] - axis.lower, axis.upper - values[k])
        return out

    # -- geometry ---------------------------------------------------------------------------

    def evaluate(self, xi: ArrayLike) -> SurfacePoint:
        """Differential geometry at ``xi`` (point, normal, Gauss frame, curvature...)."""
        return self._evaluate_wrapped(self.wrap(xi))

    def _evaluate_wrapped(self, xi: FloatArray) -> SurfacePoint:
        """:meth:`evaluate` at already wrapped (and checked) coordinates."""
        g = self._geometry(xi)
        x, y, n, dx, dy, dn = g.x, g.y, g.n, g.dx, g.dy, g.dn
        inv = (1.0 / g.len_u, 1.0 / g.len_v)
        curvature = [[_dot3(e, dn[k]) * inv[k] for k in range(2)] for e in (x, y)]
        torsion = [[_dot3(y, dx[k]) * inv[k] for k in range(2)]]
        return SurfacePoint(
            xi=xi,
            point=np.array(g.point),
            c_xi=np.array([[g.c_u[i], g.c_v[i]] for i in range(3)]),
            normal=np.array(n),
            normal_derivative=np.array([[dn[0][i], dn[1][i]] for i in range(3)]),
            gauss_frame=np.array([[x[i], y[i], n[i]] for i in range(3)]),
            gauss_frame_derivative=np.array(
                [[[dx[k][i], dy[k][i], dn[k][i]] for i in range(3)] for k in range(2)]
            ),
            metric=np.array([[g.len_u, 0.0], [0.0, g.len_v]]),
            curvature=np.array(curvature),
            torsion=np.array(torsion),
        )

    def _geometry(self, xi: FloatArray) -> _Geometry:
        """The first-order geometry at wrapped ``xi`` as lists of floats (see :meth:`evaluate`).

        The formulas of the module docstring written out on the 3-vectors' entries
        (``np.cross`` and friends cost tens of microseconds each on 3-vectors).
        """
        c, c_u, c_v, c_uu, c_uv, c_vv = self._chart_lists(xi)
        len_u, len_v = _norm3(c_u), _norm3(c_v)
        if len_u < 1e-12 or len_v < 1e-12:
            raise ChartDomainError(
                f"{type(self).__name__}: the chart is singular at xi = {xi.tolist()}"
            )
        x = [c / len_u for c in c_u]
        y = [c / len_v for c in c_v]
        m = _cross3(c_u, c_v)
        len_m = _norm3(m)
        n = [c / len_m for c in m]
        dm_u = _add3(_cross3(c_uu, c_v), _cross3(c_u, c_uv))
        dm_v = _add3(_cross3(c_uv, c_v), _cross3(c_u, c_vv))
        dx = (_unit_derivative(x, len_u, c_uu), _unit_derivative(x, len_u, c_uv))
        dy = (_unit_derivative(y, len_v, c_uv), _unit_derivative(y, len_v, c_vv))
        dn = (_unit_derivative(n, len_m, dm_u), _unit_derivative(n, len_m, dm_v))
        return _Geometry(
            point=c,
            c_u=c_u,
            c_v=c_v,
            len_u=len_u,
            len_v=len_v,
            x=x,
            y=y,
            n=n,
            dx=dx,
            dy=dy,
            dn=dn,
            omega=_frame_angular_jacobian(x, y, n, dx, dy, dn),
        )

    def _geometry_memo(self, xi: FloatArray) -> _Geometry:
        """:meth:`_geometry`, remembered for the last few ``xi`` (internal; do not mutate).

        A contact whose ``xi`` is frozen evaluates the same point every tick; the memo is
        keyed by the exact coordinates, so it returns what :meth:`_geometry` would.
        """
        memo: dict[tuple[float, ...], _Geometry] | None = self.__dict__.get("_wbqp_geometry")
        if memo is None:
            memo = self.__dict__["_wbqp_geometry"] = {}
        key = tuple(xi.tolist())
        g = memo.get(key)
        if g is None:
            g = self._geometry(xi)
            if len(memo) >= 16:
                memo.clear()
            memo[key] = g
        return g

    # -- atlases (surfaces covered by several charts) -----------------------------------------

    def needs_rechart(self, xi: FloatArray) -> bool:
        """Whether a sliding contact at ``xi`` should move to another chart (never, here).

        A surface covered by an atlas (:class:`RoundedBox`) says yes near the edge of its
        chart; :meth:`chart_for` then gives the chart to move to.
        """
        return False

    def chart_for(self, point: ArrayLike) -> Surface:
        """The chart of this surface's atlas best placed for a surface point (this one)."""
        return self

    def point(self, xi: ArrayLike) -> FloatArray:
        """``c(xi)`` in the object frame (3,)."""
        return self.chart_derivatives(self.wrap(xi)).c

    def normal(self, xi: ArrayLike) -> FloatArray:
        """Outward unit normal at ``xi`` (3,)."""
        return self.evaluate(xi).normal


def _zeros3() -> FloatArray:
    return np.zeros(3)


@dataclass(frozen=True)
class _Segment:
    """One piece of a rounded rectangle's boundary: a straight flat or a circular arc."""

    start_u: float
    length: float
    origin: tuple[float, float]  # start point (flat) or centre (arc)
    direction: tuple[float, float]  # unit direction (flat) or (start angle, radius) (arc)
    is_arc: bool


class RoundedRectangle(Surface):
    """A rounded rectangle in the object x-y plane, extruded along the object z axis.

    The boundary curve is C1 (curvature 0 on the flats, ``1/radius`` on the arcs). Chart:
    ``u`` is the arc length counter-clockwise from ``(half_x + radius, 0)`` (periodic, period
    the perimeter), ``v`` the height along z in ``[-height/2, height/2]``. The Gauss frame is
    ``R_co = [t, e_z, n]`` with ``t`` the unit tangent and ``n = t x e_z`` the outward normal.

    Args:
        flat_half_x: Half-length of the flats parallel to x (m), ``a``.
        flat_half_y: Half-length of the flats parallel to y (m), ``b``.
        radius: Corner radius (m), ``r``. Outer half-sizes are ``a + r`` and ``b + r``.
        height: Extrusion height along z (m).
    """

    def __init__(self, flat_half_x: float, flat_half_y: float, radius: float, height: float):
        a = as_scalar("flat_half_x", flat_half_x, nonnegative=True)
        b = as_scalar("flat_half_y", flat_half_y, nonnegative=True)
        r = as_scalar("radius", radius, positive=True)
        h = as_scalar("height", height, positive=True)
        self.flat_half_x, self.flat_half_y, self.radius, self.height = a, b, r, h
        quarter = math.pi * r / 2
        pieces = [  # (length, origin, direction-or-(angle, r), is_arc), counter-clockwise
            (b, (a + r, 0.0), (0.0, 1.0), False),
            (quarter, (a, b), (0.0, r), True),
            (2 * a, (a, b + r), (-1.0, 0.0), False),
            (quarter, (-a, b), (math.pi / 2, r), True),
            (2 * b, (-a - r, b), (0.0, -1.0), False),
            (quarter, (-a, -b), (math.pi, r), True),
            (2 * a, (-a, -b - r), (1.0, 0.0), False),
            (quarter, (a, -b), (3 * math.pi / 2, r), True),
            (b, (a + r, -b), (0.0, 1.0), False),
        ]
        segments, u = [], 0.0
        for length, origin, direction, is_arc in pieces:
            segments.append(_Segment(u, length, origin, direction, is_arc))
            u += length
        self._segments = tuple(s for s in segments if s.length > 0.0)
        self._starts = np.array([s.start_u for s in self._segments])
        self._start_list = [float(s.start_u) for s in self._segments]
        self.perimeter = u
        self.axes = (
            ChartAxis("u", 0.0, self.perimeter, periodic=True),
            ChartAxis("v", -h / 2, h / 2),
        )

    def curve(self, u: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Boundary point, unit tangent and ``dt/du`` at arc length ``u`` (2-D)."""
        px, py, tx, ty, dtx, dty = self._curve(u)
        return np.array([px, py]), np.array([tx, ty]), np.array([dtx, dty])

    def _curve(self, u: float) -> tuple[float, float, float, float, float, float]:
        """:meth:`curve` as six floats ``(p, t, dt/du)``."""
        index = bisect.bisect_right(self._start_list, u) - 1  # searchsorted(side="right")
        seg = self._segments[max(index, 0)]
        s = u - seg.start_u
        ox, oy = seg.origin
        if not seg.is_arc:
            dx, dy = seg.direction
            return ox + s * dx, oy + s * dy, dx, dy, 0.0, 0.0
        angle0, r = seg.direction
        angle = angle0 + s / r
        cos, sin = math.cos(angle), math.sin(angle)
        return ox + r * cos, oy + r * sin, -sin, cos, -cos / r, -sin / r

    def _curve_and_curvature(
        self, u: float
    ) -> tuple[float, float, float, float, float, float, float]:
        """:meth:`_curve` and the curvature ``k`` of the piece at ``u`` (0 or ``1/radius``)."""
        index = bisect.bisect_right(self._start_list, u) - 1
        is_arc = self._segments[max(index, 0)].is_arc
        return (*self._curve(u), 1.0 / self.radius if is_arc else 0.0)

    def _chart_lists(self, xi: FloatArray) -> tuple[list[float], ...]:
        """:meth:`chart_derivatives` as lists (without building the arrays)."""
        px, py, tx, ty, dtx, dty = self._curve(float(xi[0]))
        zero = [0.0, 0.0, 0.0]
        return [px, py, float(xi[1])], [tx, ty, 0.0], [0.0, 0.0, 1.0], [dtx, dty, 0.0], zero, zero

    def chart_derivatives(self, xi: FloatArray) -> ChartDerivatives:
        """Chart ``c(u, v) = (p(u), v)`` and its derivatives."""
        px, py, tx, ty, dtx, dty = self._curve(float(xi[0]))
        return ChartDerivatives(
            c=np.array([px, py, float(xi[1])]),
            c_u=np.array([tx, ty, 0.0]),
            c_v=np.array([0.0, 0.0, 1.0]),
            c_uu=np.array([dtx, dty, 0.0]),
            c_uv=_zeros3(),
            c_vv=_zeros3(),
        )

    def project(self, point: ArrayLike) -> FloatArray:
        """Arc length and height of the boundary point nearest to ``point``."""
        p = as_vector("point", point, 3)
        a, b, r = self.flat_half_x, self.flat_half_y, self.radius
        core = np.clip(p[:2], [-a, -b], [a, b])
        offset = p[:2] - core
        dist = float(np.linalg.norm(offset))
        if dist > 1e-12:
            boundary = core + r * offset / dist
        else:  # inside the core rectangle: the nearest flat
            gaps = [a - p[0], p[0] + a, b - p[1], p[1] + b]  # to x=+a, x=-a, y=+b, y=-b
            side = int(np.argmin(gaps))
            boundary = p[:2].copy()
            boundary[side // 2] = (1 if side % 2 == 0 else -1) * ([a, b][side // 2] + r)
        v = float(np.clip(p[2], -self.height / 2, self.height / 2))
        return np.array([self._arc_length(boundary), v])

    def _arc_length(self, boundary: FloatArray) -> float:
        best, best_u = np.inf, 0.0
        for seg in self._segments:
            if seg.is_arc:
                angle0, r = seg.direction
                rel = boundary - np.array(seg.origin)
                angle = (math.atan2(rel[1], rel[0]) - angle0) % (2 * math.pi)
                s = min(r * angle, seg.length) if angle < math.pi else 0.0
            else:
                s = float(
                    np.clip(
                        (boundary - np.array(seg.origin)) @ np.array(seg.direction), 0.0, seg.length
                    )
                )
            gap = float(np.linalg.norm(self.curve(seg.start_u + s)[0] - boundary))
            if gap < best:
                best, best_u = gap, seg.start_u + s
        return best_u % self.perimeter

    def nearest_in_plane(self, x: float, y: float) -> tuple[float, float, float]:
        """Signed gap to the boundary curve and its outward normal, on plain floats.

        For an in-plane point ``(x, y)`` (object frame): ``(gap, nx, ny)`` with ``gap`` the
        signed distance to the curve (negative inside) and ``(nx, ny)`` the outward normal at
        the nearest boundary point ``(x - gap nx, y - gap ny)``. Inside the core rectangle
        the nearest flat is taken. Used in hot loops (the PyBullet pads): no validation.
        """
        a, b, r = self.flat_half_x, self.flat_half_y, self.radius
        ex, ey = x - min(max(x, -a), a), y - min(max(y, -b), b)
        dist = math.hypot(ex, ey)
        if dist > 1e-12:
            return dist - r, ex / dist, ey / dist
        gaps = (a - x, x + a, b - y, y + b)  # to the flats x = +a, x = -a, y = +b, y = -b
        side = min(range(4), key=gaps.__getitem__)
        nx, ny = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))[side]
        return -gaps[side] - r, nx, ny

    def signed_distance_2d(self, point: ArrayLike) -> float:
        """Signed distance of an in-plane point to the boundary curve (negative inside)."""
        p = as_vector("point", point)[:2]
        a, b, r = self.flat_half_x, self.flat_half_y, self.radius
        q = np.abs(p) - np.array([a, b])
        outside = float(np.linalg.norm(np.maximum(q, 0.0)))
        return outside + min(max(q[0], q[1]), 0.0) - r


class Sphere(Surface):
    """A sphere of radius ``r`` centred at the object origin.

    Chart: longitude ``u`` (periodic, ``[-pi, pi)``) and latitude ``v`` in ``(-pi/2, pi/2)``;
    ``c = r (cos v cos u, cos v sin u, sin v)``. Singular at the poles.
    """

    def __init__(self, radius: float):
        self.radius = as_scalar("radius", radius, positive=True)
        self.axes = (
            ChartAxis("u", -math.pi, math.pi, periodic=True),
            ChartAxis("v", -math.pi / 2, math.pi / 2),
        )

    def _semi_axes(self) -> tuple[float, float]:
        return self.radius, self.radius

    def chart_derivatives(self, xi: FloatArray) -> ChartDerivatives:
        """Spheroidal chart ``(a cos v cos u, a cos v sin u, c sin v)``."""
        return ChartDerivatives(*(np.array(w) for w in self._chart_lists(xi)))

    def _chart_lists(self, xi: FloatArray) -> tuple[list[float], ...]:
        """:meth:`chart_derivatives` as lists (without building the arrays)."""
        a, c = self._semi_axes()
        cu, su, cv, sv = math.cos(xi[0]), math.sin(xi[0]), math.cos(xi[1]), math.sin(xi[1])
        return (
            [a * cv * cu, a * cv * su, c * sv],
            [-a * cv * su, a * cv * cu, 0.0],
            [-a * sv * cu, -a * sv * su, c * cv],
            [-a * cv * cu, -a * cv * su, 0.0],
            [a * sv * su, -a * sv * cu, 0.0],
            [-a * cv * cu, -a * cv * su, -c * sv],
        )

    def project(self, point: ArrayLike) -> FloatArray:
        """Longitude and latitude of the radial projection of ``point``."""
        p = as_vector("point", point, 3)
        a, c = self._semi_axes()
        if np.linalg.norm(p) < 1e-12:
            raise ChartDomainError("cannot project the centre of the surface onto it")
        return np.array([math.atan2(p[1], p[0]), math.atan2(p[2] / c, math.hypot(p[0], p[1]) / a)])


class Spheroid(Sphere):
    """An ellipsoid of revolution about the object z axis: semi-axes ``a, a, c``.

    The latitude chart is orthogonal (``c_u . c_v = 0``), see :class:`Sphere`. The projection
    uses the parametric latitude of the scaled point: it is the nearest point only on a sphere,
    close enough to start a Newton iteration (:meth:`Contact.initialize`).
    """

    def __init__(self, equatorial_radius: float, polar_radius: float):
        super().__init__(equatorial_radius)
        self.polar_radius = as_scalar("polar_radius", polar_radius, positive=True)

    def _semi_axes(self) -> tuple[float, float]:
        return self.radius, self.polar_radius


class Cylinder(Surface):
    """The lateral surface of a cylinder of radius ``r`` along the object z axis.

    Chart: angle ``u`` (periodic) and height ``v`` in ``[-height/2, height/2]``;
    ``c = (r cos u, r sin u, v)``; principal curvatures ``1/r`` and 0.
    """

    def __init__(self, radius: float, height: float):
        self.radius = as_scalar("radius", radius, positive=True)
        self.height = as_scalar("height", height, positive=True)
        self.axes = (
            ChartAxis("u", -math.pi, math.pi, periodic=True),
            ChartAxis("v", -self.height / 2, self.height / 2),
        )

    def chart_derivatives(self, xi: FloatArray) -> ChartDerivatives:
        """Cylindrical chart and its derivatives."""
        return ChartDerivatives(*(np.array(w) for w in self._chart_lists(xi)))

    def _chart_lists(self, xi: FloatArray) -> tuple[list[float], ...]:
        """:meth:`chart_derivatives` as lists (without building the arrays)."""
        r = self.radius
        cu, su = math.cos(xi[0]), math.sin(xi[0])
        zero = [0.0, 0.0, 0.0]
        return (
            [r * cu, r * su, float(xi[1])],
            [-r * su, r * cu, 0.0],
            [0.0, 0.0, 1.0],
            [-r * cu, -r * su, 0.0],
            zero,
            list(zero),
        )

    def project(self, point: ArrayLike) -> FloatArray:
        """Angle and (clamped) height of ``point``."""
        p = as_vector("point", point, 3)
        if math.hypot(p[0], p[1]) < 1e-12:
            raise ChartDomainError("cannot project a point on the cylinder axis onto it")
        half = self.height / 2
        return np.array([math.atan2(p[1], p[0]), float(np.clip(p[2], -half, half))])


_BELT_AXES = {"x": (1, 2, 0), "y": (2, 0, 1), "z": (0, 1, 2)}
"""Per belt axis, the object axes that are the chart's local x', y', z' (cyclic: right-handed)."""

_ATLAS_LATITUDE = math.asin(1.0 / math.sqrt(3.0))
"""At every point of a box some normal component is at most ``1/sqrt(3)``: the three belts
cover it when their latitude limit exceeds this (35.26 deg)."""


class RoundedBox(Surface):
    """A box with rounded edges and corners: the points at distance ``radius`` from a core box.

    The 3-D analogue of :class:`RoundedRectangle`: the core box has half-sizes ``(a, b, c)``
    (the flats' half-lengths along x, y, z), the outer half-sizes are ``a + r``, ``b + r``,
    ``c + r``. Flat faces, quarter-cylinder edges (curvature ``1/r`` across) and sphere-octant
    corners (``1/r``) meet tangentially: the surface is C1, its curvature jumps, as on the
    rounded rectangle.

    **Chart: one belt of an atlas of three.** This chart covers the belt around the object
    axis ``axis``: the four faces and four edges parallel to it, and the rims of the two caps
    (the other edges and the corners) up to the latitude ``latitude_limit``; the latitude is
    the angle of the outward normal out of the plane perpendicular to the axis. In local
    coordinates ``(x', y', z')``, the object's ``(x, y, z)``, ``(y, z, x)`` or ``(z, x, y)``
    for axis z, x or y (a cyclic permutation, so the chart stays right-handed)::

        c(u, v) = p(u) + (rho(v) - r) N(u) + z(v) e_z'
        |v| <= h:  rho = r, z = v                                       (sides, axial edges)
        |v| >  h:  phi = (|v| - h) / r, rho = r cos phi, z = sign(v) (h + r sin phi)  (rims)

    ``p(u)``, ``t(u)``, ``N(u) = t x e_z'`` are the boundary point, tangent and outward normal
    of the cross-section, the rounded rectangle of the two transverse flats and radius ``r``
    (``u`` its arc length from ``(a' + r, 0)``, counter-clockwise, periodic, exactly the
    chart of :class:`RoundedRectangle`), ``h`` the axial half-flat and ``v`` the arc length of
    the meridian. Then ``c_u = (rho / r on the corner arcs, 1 on the flats) t`` and
    ``c_v = rho' N + z' e_z'``: ``t`` is perpendicular to ``N`` and ``e_z'``, so the chart is
    orthogonal everywhere (a Monge moulding surface; its coordinate lines are lines of
    curvature), with outward normal ``n = cos phi N + sin phi e_z'`` and Gauss frame
    ``[t, meridian tangent, n]``. On ``|v| <= h`` it is the rounded rectangle's lateral chart.
    Domain: ``u`` in ``[0, perimeter)`` (periodic), ``v`` in ``[-v_max, v_max]``,
    ``v_max = h + r latitude_limit``; ``|c_u| >= cos(latitude_limit)`` (regular).

    **Why not one chart for the whole box.** A chart of a closed genus-0 surface is singular
    somewhere (the hairy-ball theorem: the sphere's chart has its poles). This sweep cannot be
    carried to the caps: at latitude 90 deg the corner arcs of the parallels shrink to the
    four corners of the flat cap (``c_u = 0`` there), and continuing the parallels into the
    cap as inward offsets of its rectangle folds them over each other at its diagonals. A
    conformal, hence orthogonal, chart with two poles exists (uniformisation) but has no closed
    form; a superellipsoid's usual chart is not orthogonal (``c_u . c_v`` is proportional to
    ``a^2 C(u) C'(u) + b^2 S(u) S'(u)``, zero only for a surface of revolution).

    **Atlas.** The belts of the three axes (:meth:`atlas`) cover the box: at every point some
    ``|n_k| <= 1/sqrt(3)``, so some belt sees it at latitude at most 35.26 deg; with the
    default ``latitude_limit`` of 60 deg that leaves at least 24.7 deg to the chart's edge.
    Each contact takes the chart its region lies in (:meth:`best_axis`); all three describe
    the same surface in the same object frame. A sliding contact whose latitude passes
    :attr:`switch_latitude` (halfway between 35.26 deg and the limit: 47.6 deg by default)
    moves to the best chart (:meth:`needs_rechart`, :meth:`chart_for`,
    :meth:`~wbqp.model.grasp.Grasp.rebased`), where its latitude is at most 35.26 deg.

    Args:
        flat_half_x: Half-length of the flats along object x (m), ``a >= 0``.
        flat_half_y: Half-length of the flats along object y (m), ``b >= 0``.
        flat_half_z: Half-length of the flats along object z (m), ``c >= 0``.
        radius: Edge and corner radius (m), ``r > 0``.
        axis: The belt's axis, ``"x"``, ``"y"`` or ``"z"``.
        latitude_limit: Largest latitude the chart reaches (rad), in ``(0, pi/2)``.

    Raises:
        InvalidInput: if a size is negative or not finite, the axis unknown or the latitude
            limit outside ``(0, pi/2)``.
    """

    def __init__(
        self,
        flat_half_x: float,
        flat_half_y: float,
        flat_half_z: float,
        radius: float,
        axis: str = "z",
        latitude_limit: float = math.pi / 3,
    ):
        halves = (
            as_scalar("flat_half_x", flat_half_x, nonnegative=True),
            as_scalar("flat_half_y", flat_half_y, nonnegative=True),
            as_scalar("flat_half_z", flat_half_z, nonnegative=True),
        )
        r = as_scalar("radius", radius, positive=True)
        if axis not in _BELT_AXES:
            raise InvalidInput(f"axis must be one of 'x', 'y', 'z', got {axis!r}")
        limit = as_scalar("latitude_limit", latitude_limit, positive=True)
        if not limit < math.pi / 2:
            raise InvalidInput(f"latitude_limit must be in (0, pi/2) rad, got {limit!r}")
        self.flat_half_x, self.flat_half_y, self.flat_half_z = halves
        self.radius, self.axis, self.latitude_limit = r, axis, limit
        perm = _BELT_AXES[axis]
        self._perm = perm  # local k is object axis perm[k]
        self._inverse = tuple(perm.index(k) for k in range(3))  # object k is local inverse[k]
        self._local_halves = tuple(halves[k] for k in perm)
        a, b, h = self._local_halves
        self._section = RoundedRectangle(a, b, r, 1.0)  # its curve only (height unused)
        self._half_height = h
        self.perimeter = self._section.perimeter
        self.switch_latitude = (
            0.5 * (_ATLAS_LATITUDE + limit) if limit > _ATLAS_LATITUDE else math.inf
        )
        """Latitude (rad) beyond which a sliding contact moves to the best chart (inf: never,
        the atlas does not cover the box with this limit)."""
        self._switch_v = h + r * self.switch_latitude
        self._siblings: dict[str, RoundedBox] = {axis: self}  # the atlas, shared
        v_max = h + r * limit
        self.axes = (
            ChartAxis("u", 0.0, self.perimeter, periodic=True),
            ChartAxis("v", -v_max, v_max),
        )

    # -- the atlas ----------------------------------------------------------------------------

    @property
    def flat_halves(self) -> tuple[float, float, float]:
        """``(a, b, c)``: the flats' half-lengths along object x, y, z (m)."""
        return self.flat_half_x, self.flat_half_y, self.flat_half_z

    def with_axis(self, axis: str) -> RoundedBox:
        """The chart of the same box around another axis (same latitude limit).

        The charts of one atlas are made once: asking again returns the same object.
        """
        chart = self._siblings.get(axis)
        if chart is None:
            chart = RoundedBox(*self.flat_halves, self.radius, axis, self.latitude_limit)
            chart._siblings = self._siblings
            self._siblings[axis] = chart
        return chart

    def needs_rechart(self, xi: FloatArray) -> bool:
        """Whether ``|latitude(xi)|`` exceeds :attr:`switch_latitude` (``|v|`` beyond it)."""
        return abs(float(xi[1])) > self._switch_v

    def chart_for(self, point: ArrayLike) -> RoundedBox:
        """The chart of the atlas in which ``point`` has the lowest latitude (:meth:`best_axis`)."""
        return self.with_axis(self.best_axis(point))

    def atlas(self) -> tuple[RoundedBox, RoundedBox, RoundedBox]:
        """The charts around x, y and z (they cover the box when the limit exceeds 35.26 deg)."""
        return self.with_axis("x"), self.with_axis("y"), self.with_axis("z")

    def best_axis(self, point: ArrayLike) -> str:
        """The belt axis in which the surface point nearest to ``point`` has the lowest latitude.

        Ties go to z, then y, then x.
        """
        _, normal = self.nearest(point)
        size = [abs(float(normal[k])) for k in range(3)]
        return min(("z", "y", "x"), key=lambda name: size["xyz".index(name)])

    def latitude(self, point: ArrayLike) -> float:
        """Latitude (rad) in this chart of the surface point nearest to ``point``."""
        _, normal = self.nearest(point)
        return math.asin(min(max(float(normal[self._perm[2]]), -1.0), 1.0))

    # -- geometry -----------------------------------------------------------------------------

    def nearest(self, point: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The surface point nearest to ``point`` and its outward normal (object frame).

        Inside the core box the nearest face is taken (ties: the first axis).
        """
        p = as_vector("point", point, 3)
        core, normal = self._core_and_normal([float(v) for v in p], self.flat_halves)
        r = self.radius
        return np.array([core[k] + r * normal[k] for k in range(3)]), np.array(normal)

    @staticmethod
    def _core_and_normal(
        p: list[float], halves: tuple[float, float, float]
    ) -> tuple[list[float], list[float]]:
        """Nearest core-box point and outward normal of the nearest surface point."""
        core = [min(max(p[k], -halves[k]), halves[k]) for k in range(3)]
        off = [p[k] - core[k] for k in range(3)]
        dist = _norm3(off)
        if dist > 1e-12:
            return core, [o / dist for o in off]
        gaps = [halves[k] - abs(p[k]) for k in range(3)]
        k = min(range(3), key=gaps.__getitem__)
        sign = 1.0 if p[k] >= 0.0 else -1.0
        core[k] = sign * halves[k]
        normal = [0.0, 0.0, 0.0]
        normal[k] = sign
        return core, normal

    def signed_distance(self, point: ArrayLike) -> float:
        """Signed distance of ``point`` (object frame) to the surface (m), negative inside."""
        p = as_vector("point", point, 3)
        q = np.abs(p) - np.array(self.flat_halves)
        outside = float(np.linalg.norm(np.maximum(q, 0.0)))
        return outside + min(float(q.max()), 0.0) - self.radius

    def _local_chart(self, u: float, v: float) -> tuple[list[float], ...]:
        """Chart and derivatives in local coordinates ``(x', y', z')`` (class docstring)."""
        px, py, tx, ty, dtx, dty, k = self._section._curve_and_curvature(u)
        nx, ny = ty, -tx  # N = t x e_z'
        r, h = self.radius, self._half_height
        if v > h or v < -h:
            sign = 1.0 if v > 0.0 else -1.0
            phi = (v - sign * h) / r
            cp, sp = math.cos(phi), math.sin(phi)
            rho, z = r * cp, sign * h + r * sp
            drho, dz, ddrho, ddz = -sp, cp, -cp / r, -sp / r
        else:
            rho, z, drho, dz, ddrho, ddz = r, v, 0.0, 1.0, 0.0, 0.0
        d = rho - r
        stretch = 1.0 + d * k  # rho / r on the corner arcs, 1 on the flats
        return (
            [px + d * nx, py + d * ny, z],
            [tx * stretch, ty * stretch, 0.0],
            [drho * nx, drho * ny, dz],
            [dtx * stretch, dty * stretch, 0.0],  # t' (1 + d k)
            [drho * k * tx, drho * k * ty, 0.0],  # rho' N' = rho' k t
            [ddrho * nx, ddrho * ny, ddz],
        )

    def _chart_lists(self, xi: FloatArray) -> tuple[list[float], ...]:
        """:meth:`chart_derivatives` as lists, in object coordinates."""
        i0, i1, i2 = self._inverse
        return tuple([w[i0], w[i1], w[i2]] for w in self._local_chart(float(xi[0]), float(xi[1])))

    def chart_derivatives(self, xi: FloatArray) -> ChartDerivatives:
        """The belt chart of the class docstring and its derivatives (object frame)."""
        c, c_u, c_v, c_uu, c_uv, c_vv = (np.array(w) for w in self._chart_lists(xi))
        return ChartDerivatives(c=c, c_u=c_u, c_v=c_v, c_uu=c_uu, c_uv=c_uv, c_vv=c_vv)

    def project(self, point: ArrayLike) -> FloatArray:
        """Chart coordinates of the surface point nearest to ``point``.

        A point whose nearest surface point lies beyond the latitude limit (on a cap) maps to
        the chart's edge at the same longitude.
        """
        p = as_vector("point", point, 3)
        local = [float(p[k]) for k in self._perm]
        core, n = self._core_and_normal(local, self._local_halves)  # type: ignore[arg-type]
        r, h, limit = self.radius, self._half_height, self.latitude_limit
        horizontal = math.hypot(n[0], n[1])
        if horizontal > 1e-12:
            boundary = np.array([core[0] + r * n[0] / horizontal, core[1] + r * n[1] / horizontal])
            u = self._section._arc_length(boundary)
        else:  # on a cap's flat face: the longitude of the nearest point of the cross-section
            u = float(self._section.project([local[0], local[1], 0.0])[0])
        if n[2] == 0.0:
            v = core[2]
        else:
            phi = min(math.atan2(abs(n[2]), horizontal), limit)
            v = math.copysign(h + r * phi, n[2])
        return np.array([u, v])
