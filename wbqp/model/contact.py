"""One fingertip-object contact: the extended finger's closure map and its differential (eqs. 4-10).

Contact variables ``eta = (xi, theta) = (u, v, theta1, theta2, theta3)``: surface coordinates
of the contact point and the XYZ Euler angles of the contact frame in the fingertip frame
(a passive ball-and-socket pair). ``dl`` is the pad compression, ``l`` its rest length.
``R_F``, ``o_F`` are the pose of the frame the pad is fixed in: the fingertip frame, or its
pad frame when the robot profile gives one (:class:`~wbqp.model.grasp.Grasp` passes it).

Closure map (docs/math.md), the object pose seen through the extended finger::

    R_o = R_F R_cf(theta) R_co(xi)^T,   R_cf(theta) = R_base Rx(theta1) Ry(theta2) Rz(theta3)
    o_o = o_F - R_o (c(xi) + (l - dl) n(xi))

``R_base`` (:attr:`Contact.theta_base`, identity by default) is a fixed rotation per contact.
``det H = cos(theta2)``: where all three angles vary, a contact whose ``|cos(theta2)|`` falls
below :data:`REBASE_THRESHOLD` is re-based (:meth:`Contact.rebased`): ``R_base <- R_base
R(theta)``, ``theta <- 0``. ``R_cf`` and so the closure map do not change; every Jacobian
block but ``J_theta`` is unchanged, and ``J_theta`` is re-expressed in the new angles
(``J_theta' = J_theta (R_base H(theta))^-1 R_base' H(theta')``, the same angular velocities).

Differential (eq. 9, with the corrections of docs/math.md)::

    J_F qdot + J_eta etadot + J_dl dldot = G_i^T v_o
    G_i^T = [[I, -S(o_F - o_o)], [0, I]]
    J_eta = [-(J_xi + J'_xi), J_theta]
    J_xi = [R_o c_xi; R_o Omega(xi)],  J'_xi = [(l - dl) R_o dn/dxi; 0]
    J_theta = [0; R_F R_base H(theta)], J_dl = [R_o n; 0]
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_matrix, as_scalar, as_vector
from ..errors import InvalidInput
from .kernels import ROW_FIELDS
from .rotations import euler_xyz, euler_xyz_from_matrix, rot_x
from .surfaces import Surface

ETA_NAMES = ("u", "v", "theta1", "theta2", "theta3")

REBASE_THRESHOLD = 0.5
"""``|cos(theta2)|`` below which a contact whose three angles vary is re-based.

``0.5`` is ``|theta2| > 60 deg``: ``H(theta)`` then still has singular values of at least
``sqrt(1 - sin 60 deg) = 0.37`` (``H^T H`` has eigenvalues ``1, 1 +- sin(theta2)``), and a
re-based contact (``theta = 0``) turns 60 deg before it needs the next one."""

_THETA_INDICES = (2, 3, 4)
_ROTATION_TOLERANCE = 1e-9

Row3 = tuple[float, float, float]
Rotation3 = tuple[Row3, Row3, Row3]
"""A rotation matrix as a tuple of its rows (hashable, so a frozen dataclass can hold it)."""


class ContactType(Enum):
    """Which contact variables vary (eq. 10 text): the others stay at their initial values.

    - ``SLIDING``: point contact sliding on the surface; ``xi`` and ``theta`` free.
    - ``FIXED``: point contact that does not slide; only ``theta`` free.
    - ``PLANAR_SLIDING``: the in-plane variables of a sliding contact on an extruded surface:
      arc length ``u`` and the in-plane rotation ``theta2``.
    - ``PLANAR_FIXED``: a fixed contact in the plane: only ``theta2``.
    """

    SLIDING = "sliding"
    FIXED = "fixed"
    PLANAR_SLIDING = "planar_sliding"
    PLANAR_FIXED = "planar_fixed"

    @property
    def free(self) -> tuple[int, ...]:
        """Indices into ``eta = (u, v, theta1, theta2, theta3)`` of the free variables."""
        return _FREE[self]

    @property
    def planar(self) -> bool:
        """Whether the contact lives in the x-y plane (theta1 = pi/2, theta3 = 0 fixed)."""
        return self in (ContactType.PLANAR_SLIDING, ContactType.PLANAR_FIXED)

    @property
    def sliding(self) -> bool:
        """Whether the contact point may move on the surface."""
        return self in (ContactType.SLIDING, ContactType.PLANAR_SLIDING)

    @property
    def spatial_rotation(self) -> bool:
        """Whether all three Euler angles vary (so ``theta2 = +-pi/2`` is singular)."""
        return _SPATIAL[self]


_FREE = {
    ContactType.SLIDING: (0, 1, 2, 3, 4),
    ContactType.FIXED: (2, 3, 4),
    ContactType.PLANAR_SLIDING: (0, 3),
    ContactType.PLANAR_FIXED: (3,),
}
_SPATIAL = {kind: all(k in free for k in _THETA_INDICES) for kind, free in _FREE.items()}


class ContactKinematics:
    """Everything eqs. 4-10 give for one contact at one configuration (world frame).

    Read-only; the arrays are built from the computed floats on first access (a tick reads
    only a few of them), each access returns the same array.

    Attributes:
        rotation_object: ``R_o`` through this extended finger (3, 3).
        position_object: ``o_o`` through this extended finger (3,).
        contact_point: ``o_c = o_o + R_o c(xi)``, on the surface (3,).
        contact_normal: ``R_o n(xi)``, outward (3,).
        point_object_frame: ``c(xi)`` (3,).
        normal_object_frame: ``n(xi)`` (3,).
        c_xi: ``dc/dxi`` in the object frame (3, 2).
        dn_xi: ``dn/dxi`` in the object frame (3, 2).
        grasp_transpose: ``G_i^T`` (6, 6).
        eta_jacobian: ``J_eta`` over all five contact variables (6, 5).
        compression_jacobian: ``J_dl`` (6,).
    """

    __slots__ = (
        "_arrays",
        "_c",
        "_c_u",
        "_c_v",
        "_dn_u",
        "_dn_v",
        "_eta_rows",
        "_lever",
        "_n",
        "_normal",
        "_omega",
        "_point",
        "_position",
        "_rotation",
        "_row",
    )

    def __init__(
        self,
        rotation: tuple[tuple[float, float, float], ...],
        position: tuple[float, float, float],
        point: tuple[float, float, float],
        normal: tuple[float, float, float],
        c: list[float],
        n: list[float],
        c_u: list[float],
        c_v: list[float],
        dn_u: list[float],
        dn_v: list[float],
        lever: tuple[float, float, float],
        eta_rows: list[tuple[float, float, float, float, float]],
        omega: Sequence[Sequence[float]] = (),
    ):
        self._rotation = rotation
        self._position = position
        self._point = point
        self._normal = normal
        self._c = c
        self._n = n
        self._c_u = c_u
        self._c_v = c_v
        self._dn_u = dn_u
        self._dn_v = dn_v
        self._lever = lever  # o_F - o_o
        self._eta_rows = eta_rows
        self._omega = omega  # the surface's Omega (3, 2) as rows, object frame
        self._arrays: dict[str, FloatArray] = {}
        self._row: FloatArray | None = None

    @classmethod
    def _from_row(cls, row: FloatArray) -> ContactKinematics:
        """From one row of :func:`wbqp.model.kernels.contact_rows` (read-only, kept as is).

        The floats of :meth:`__init__` are read from the row on first use of any of them
        (:meth:`__getattr__`), the arrays straight from it.
        """
        self = cls.__new__(cls)
        self._row = row
        self._arrays = {}
        return self

    def __getattr__(self, name: str) -> Any:
        """The floats of :meth:`__init__`, unpacked from the kernel's row on first use."""
        row = object.__getattribute__(self, "_row")  # AttributeError before __init__
        if row is None or name not in _UNPACKED:
            raise AttributeError(name)
        r, f = row.tolist(), ROW_FIELDS
        R = r[f["rotation_object"]]
        self._rotation = (tuple(R[0:3]), tuple(R[3:6]), tuple(R[6:9]))
        self._position = tuple(r[f["position_object"]])
        self._point = tuple(r[f["contact_point"]])
        self._normal = tuple(r[f["contact_normal"]])
        self._c, self._n = r[f["point_object_frame"]], r[f["normal_object_frame"]]
        self._c_u, self._c_v = r[f["c_u"]], r[f["c_v"]]
        self._dn_u, self._dn_v = r[f["dn_u"]], r[f["dn_v"]]
        self._lever = tuple(r[f["lever"]])
        eta = r[f["eta_jacobian"]]
        self._eta_rows = [tuple(eta[j : j + 5]) for j in range(0, 30, 5)]
        omega = r[f["omega"]]
        self._omega = (omega[0:2], omega[2:4], omega[4:6])
        return object.__getattribute__(self, name)

    def _array(self, name: str) -> FloatArray:
        array = self._arrays.get(name)
        if array is None:
            array = self._arrays[name] = self._build(name)
            array.flags.writeable = False
        return array

    def _build(self, name: str) -> FloatArray:
        row = self._row
        if row is not None:
            return _from_kernel_row(row, name)
        if name == "rotation_object":
            return np.array(self._rotation)
        if name == "position_object":
            return np.array(self._position)
        if name == "contact_point":
            return np.array(self._point)
        if name == "contact_normal":
            return np.array(self._normal)
        if name == "point_object_frame":
            return np.array(self._c)
        if name == "normal_object_frame":
            return np.array(self._n)
        if name == "c_xi":
            (cu0, cu1, cu2), (cv0, cv1, cv2) = self._c_u, self._c_v
            return np.array(((cu0, cv0), (cu1, cv1), (cu2, cv2)))
        if name == "dn_xi":
            (du0, du1, du2), (dv0, dv1, dv2) = self._dn_u, self._dn_v
            return np.array(((du0, dv0), (du1, dv1), (du2, dv2)))
        if name == "grasp_transpose":
            r0, r1, r2 = self._lever
            G_T = np.eye(6)
            G_T[:3, 3:] = ((0.0, r2, -r1), (-r2, 0.0, r0), (r1, -r0, 0.0))  # -S(o_F - o_o)
            return G_T
        if name == "eta_jacobian":
            return np.array(self._eta_rows)
        nw0, nw1, nw2 = self._normal  # compression_jacobian
        return np.array((nw0, nw1, nw2, 0.0, 0.0, 0.0))

    @property
    def rotation_object(self) -> FloatArray:
        """``R_o`` (3, 3)."""
        return self._array("rotation_object")

    @property
    def position_object(self) -> FloatArray:
        """``o_o`` (3,)."""
        return self._array("position_object")

    @property
    def contact_point(self) -> FloatArray:
        """``o_c`` (3,), world."""
        return self._array("contact_point")

    @property
    def contact_normal(self) -> FloatArray:
        """``R_o n(xi)`` (3,)."""
        return self._array("contact_normal")

    @property
    def point_object_frame(self) -> FloatArray:
        """``c(xi)`` (3,)."""
        return self._array("point_object_frame")

    @property
    def normal_object_frame(self) -> FloatArray:
        """``n(xi)`` (3,)."""
        return self._array("normal_object_frame")

    @property
    def c_xi(self) -> FloatArray:
        """``dc/dxi`` (3, 2), object frame."""
        return self._array("c_xi")

    @property
    def dn_xi(self) -> FloatArray:
        """``dn/dxi`` (3, 2), object frame."""
        return self._array("dn_xi")

    @property
    def grasp_transpose(self) -> FloatArray:
        """``G_i^T`` (6, 6)."""
        return self._array("grasp_transpose")

    @property
    def eta_jacobian(self) -> FloatArray:
        """``J_eta`` (6, 5)."""
        return self._array("eta_jacobian")

    @property
    def compression_jacobian(self) -> FloatArray:
        """``J_dl`` (6,)."""
        return self._array("compression_jacobian")


@dataclass(frozen=True)
class Contact:
    """A fingertip in contact with (or about to touch) an object surface.

    Args:
        tip: Name of the fingertip frame (the rigid tip point, centre of the pad).
        surface: The object's surface chart.
        contact_type: Which contact variables vary.
        rest_length: Pad rest length ``l`` (m).
        stiffness: Pad stiffness ``k`` (N/m): ``dl = f_n / k`` at steady state (eq. 10).
        damping: Pad damping (N s/m).
        theta_base: ``R_base`` (3, 3), the fixed rotation the Euler angles are measured from:
            ``R_cf = R_base R(theta)``. None is the identity (planar contact types need it).
            Stored as a tuple of rows; set by :meth:`rebased`.
    """

    tip: str
    surface: Surface
    contact_type: ContactType = ContactType.SLIDING
    rest_length: float = 0.005
    stiffness: float = 5e4
    damping: float = 5.0
    theta_base: Rotation3 | None = None

    def __post_init__(self) -> None:
        as_scalar("rest_length", self.rest_length, positive=True)
        as_scalar("stiffness", self.stiffness, positive=True)
        as_scalar("damping", self.damping, nonnegative=True)
        if not isinstance(self.contact_type, ContactType):
            raise InvalidInput(
                f"contact_type must be a ContactType, got {self.contact_type!r} "
                f"(known: {', '.join(t.value for t in ContactType)})"
            )
        if self.theta_base is None:
            object.__setattr__(self, "_base", None)
            return
        base = _as_rotation("theta_base", self.theta_base)
        if self.contact_type.planar:
            raise InvalidInput(
                f"theta_base must be None for the planar contact type "
                f"{self.contact_type.value!r} (its theta1 = pi/2, theta3 = 0 are fixed)"
            )
        object.__setattr__(self, "theta_base", _rows(base))
        base.setflags(write=False)
        object.__setattr__(self, "_base", base)

    @property
    def free(self) -> tuple[int, ...]:
        """Indices of the free entries of ``eta``."""
        return self.contact_type.free

    @property
    def base_rotation(self) -> FloatArray:
        """``R_base`` (3, 3) as an array (the identity when :attr:`theta_base` is None)."""
        base: FloatArray | None = self.__dict__["_base"]
        return np.eye(3) if base is None else base.copy()

    def with_type(self, contact_type: ContactType) -> Contact:
        """The same contact with another contact type (a planar type drops the base)."""
        base = None if contact_type.planar else self.theta_base
        return dataclasses.replace(self, contact_type=contact_type, theta_base=base)

    def with_theta_base(self, rotation: ArrayLike | None) -> Contact:
        """The same contact with another ``R_base`` (None: the identity)."""
        if rotation is None:
            return dataclasses.replace(self, theta_base=None)
        return dataclasses.replace(self, theta_base=_rows(_as_rotation("theta_base", rotation)))

    # -- re-basing the Euler angles ---------------------------------------------------------

    def needs_rebase(self, eta: ArrayLike, threshold: float = REBASE_THRESHOLD) -> bool:
        """Whether ``|cos(theta2)| < threshold`` while all three angles vary (:meth:`rebased`)."""
        if not self.contact_type.spatial_rotation:
            return False
        theta2 = float(np.asarray(eta, dtype=float)[3])
        return abs(math.cos(theta2)) < _check_threshold(threshold)

    def rebased(self, eta: ArrayLike) -> tuple[Contact, FloatArray]:
        """The same contact rotation ``R_cf`` in angles far from the singularity.

        ``R_base' = R_base R(theta)`` and ``theta' = 0`` (``cos(theta2') = 1``, the farthest
        from ``det H = cos(theta2) = 0``); ``xi`` is unchanged. The closure map is the same
        (to round-off) and so is every Jacobian block but ``J_theta``; ``J_theta'`` spans the
        same angular velocities (module docstring).

        Returns:
            ``(contact', eta')``: the contact with the new base and its ``eta`` (5,).

        Raises:
            InvalidInput: for a planar contact type (its angles are not spatial) or a bad eta.
        """
        values = as_vector("eta", eta, 5)
        if self.contact_type.planar:
            raise InvalidInput(
                f"a {self.contact_type.value!r} contact is never re-based (one angle varies)"
            )
        base = self.__dict__["_base"]
        rotation = euler_xyz(values[2:])
        new_base = rotation if base is None else base @ rotation
        new_eta = values.copy()
        new_eta[2:] = 0.0
        return self.with_theta_base(new_base), new_eta

    def recharted(self, eta: ArrayLike, surface: Surface) -> tuple[Contact, FloatArray]:
        """The same contact point and contact rotation in another chart of the same surface.

        ``xi' = surface.project(c(xi))`` (the same point), and the Euler angles re-based so
        that ``R_cf' R_co'(xi')^T = R_cf R_co(xi)^T``: ``R_base' = R_cf R_co(xi)^T R_co'(xi')``,
        ``theta' = 0``. The closure map is unchanged (to round-off); the ``xi`` and ``theta``
        columns of ``J_eta`` are those of the new coordinates.

        Returns:
            ``(contact', eta')``.

        Raises:
            InvalidInput: for a contact type whose three angles do not all vary.
            ChartDomainError: if the point is outside the new chart's domain.
        """
        values = as_vector("eta", eta, 5)
        if not self.contact_type.spatial_rotation:
            raise InvalidInput(
                f"only contacts whose three angles vary change charts, not "
                f"{self.contact_type.value!r}"
            )
        old = self.surface.evaluate(values[:2])
        xi = surface.wrap(surface.project(old.point))
        new = surface.evaluate(xi)
        R_cf = euler_xyz(values[2:])
        base = self.__dict__["_base"]
        if base is not None:
            R_cf = base @ R_cf
        new_base = R_cf @ old.gauss_frame.T @ new.gauss_frame
        contact = dataclasses.replace(self, surface=surface, theta_base=_rows(new_base))
        return contact, np.array([xi[0], xi[1], 0.0, 0.0, 0.0])

    def compression(self, normal_force: float) -> float:
        """Pad compression ``dl = f_n / k`` (m) for a normal force (N) (eq. 10 text)."""
        return float(normal_force) / self.stiffness

    # -- the closure map and its differential ---------------------------------------------------

    def object_pose(
        self,
        fingertip_rotation: FloatArray,
        fingertip_position: FloatArray,
        eta: ArrayLike,
        compression: float,
    ) -> tuple[FloatArray, FloatArray]:
        """Object pose ``(R_o, o_o)`` through the extended finger (the closure map)."""
        eta = as_vector("eta", eta, 5)
        sp = self.surface.evaluate(eta[:2])
        R_cf = euler_xyz(eta[2:])
        base = self.__dict__["_base"]
        if base is not None:
            R_cf = base @ R_cf
        R_o = fingertip_rotation @ R_cf @ sp.gauss_frame.T
        lever = sp.point + (self.rest_length - compression) * sp.normal
        return R_o, fingertip_position - R_o @ lever

    def kinematics(
        self,
        fingertip_rotation: ArrayLike,
        fingertip_position: ArrayLike,
        eta: ArrayLike,
        compression: float,
    ) -> ContactKinematics:
        """Closure map and its differential (eqs. 4-10) at one configuration.

        Args:
            fingertip_rotation: ``R_F`` (3, 3), world frame (of the pad frame, if any).
            fingertip_position: ``o_F`` (3,), world frame (of the pad frame, if any).
            eta: All five contact variables (u, v, theta1, theta2, theta3).
            compression: Pad compression ``dl`` (m).
        """
        R_F = as_matrix("fingertip_rotation", fingertip_rotation, (3, 3))
        o_F = as_vector("fingertip_position", fingertip_position, 3)
        eta = as_vector("eta", eta, 5)
        dl = as_scalar("compression", compression)
        return self._kinematics(R_F, o_F, eta, dl)

    def _kinematics(
        self, R_F: FloatArray, o_F: FloatArray, eta: FloatArray, dl: float
    ) -> ContactKinematics:
        """:meth:`kinematics` on checked inputs: float arrays (3, 3), (3,), (5,), finite.

        The same formulas on lists of floats (3 x 3 numpy operations cost microseconds each);
        ``tests/model/test_fast_paths.py`` checks it against the array formulas. A base
        enters as ``R_F R_base`` in place of ``R_F`` (both ``R_o`` and ``J_theta`` have it).
        """
        g = self.surface._geometry_memo(self.surface.wrap(eta[:2]))
        if self.theta_base is not None:
            R_F = R_F @ self.__dict__["_base"]
        t1, t2, t3 = eta[2:].tolist()
        c1, s1, c2, s2 = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2)
        c3, s3 = math.cos(t3), math.sin(t3)
        # E = euler_xyz(theta), H = euler_xyz_rate_matrix(theta), written out
        e00, e01, e02 = c2 * c3, -c2 * s3, s2
        e10, e11, e12 = s1 * s2 * c3 + c1 * s3, c1 * c3 - s1 * s2 * s3, -s1 * c2
        e20, e21, e22 = s1 * s3 - c1 * s2 * c3, c1 * s2 * s3 + s1 * c3, c1 * c2
        h12, h22 = -s1 * c2, c1 * c2  # H = [[1, 0, s2], [0, c1, h12], [0, s1, h22]]
        (f00, f01, f02), (f10, f11, f12), (f20, f21, f22) = R_F.tolist()
        x0, x1, x2 = g.x
        y0, y1, y2 = g.y
        n0, n1, n2 = g.n
        Ro = []
        for a0, a1, a2 in ((f00, f01, f02), (f10, f11, f12), (f20, f21, f22)):
            # row of R_F E, then of (R_F E) R_co^T with R_co = [x y n]
            b0 = a0 * e00 + a1 * e10 + a2 * e20
            b1 = a0 * e01 + a1 * e11 + a2 * e21
            b2 = a0 * e02 + a1 * e12 + a2 * e22
            Ro.append(
                (
                    b0 * x0 + b1 * y0 + b2 * n0,
                    b0 * x1 + b1 * y1 + b2 * n1,
                    b0 * x2 + b1 * y2 + b2 * n2,
                )
            )
        arm = self.rest_length - dl
        p0, p1, p2 = g.point
        l0, l1, l2 = p0 + arm * n0, p1 + arm * n1, p2 + arm * n2  # c + arm n
        oF0, oF1, oF2 = o_F.tolist()
        (u0, u1, u2), (v0, v1, v2), (w0, w1, w2) = Ro
        oo0 = oF0 - (u0 * l0 + u1 * l1 + u2 * l2)
        oo1 = oF1 - (v0 * l0 + v1 * l1 + v2 * l2)
        oo2 = oF2 - (w0 * l0 + w1 * l1 + w2 * l2)
        r0, r1, r2 = oF0 - oo0, oF1 - oo1, oF2 - oo2

        # J_eta = [-J_xi, J_theta], J_xi = [R_o (c_xi + arm dn); R_o Omega], J_theta = [0; R_F H]
        (du0, du1, du2), (dv0, dv1, dv2) = g.dn
        cu0, cu1, cu2 = g.c_u
        cv0, cv1, cv2 = g.c_v
        a_u = (cu0 + arm * du0, cu1 + arm * du1, cu2 + arm * du2)
        a_v = (cv0 + arm * dv0, cv1 + arm * dv1, cv2 + arm * dv2)
        (om00, om01), (om10, om11), (om20, om21) = g.omega
        rows = []
        for q0, q1, q2 in Ro:
            rows.append(
                (
                    -(q0 * a_u[0] + q1 * a_u[1] + q2 * a_u[2]),
                    -(q0 * a_v[0] + q1 * a_v[1] + q2 * a_v[2]),
                    0.0,
                    0.0,
                    0.0,
                )
            )
        for (q0, q1, q2), (a0, a1, a2) in zip(
            Ro, ((f00, f01, f02), (f10, f11, f12), (f20, f21, f22))
        ):
            rows.append(
                (
                    -(q0 * om00 + q1 * om10 + q2 * om20),
                    -(q0 * om01 + q1 * om11 + q2 * om21),
                    a0,
                    a1 * c1 + a2 * s1,
                    a0 * s2 + a1 * h12 + a2 * h22,
                )
            )
        nw0 = u0 * n0 + u1 * n1 + u2 * n2
        nw1 = v0 * n0 + v1 * n1 + v2 * n2
        nw2 = w0 * n0 + w1 * n1 + w2 * n2
        return ContactKinematics(
            (Ro[0], Ro[1], Ro[2]),
            (oo0, oo1, oo2),
            (
                oo0 + (u0 * p0 + u1 * p1 + u2 * p2),
                oo1 + (v0 * p0 + v1 * p1 + v2 * p2),
                oo2 + (w0 * p0 + w1 * p1 + w2 * p2),
            ),
            (nw0, nw1, nw2),
            g.point,
            g.n,
            g.c_u,
            g.c_v,
            g.dn[0],
            g.dn[1],
            (r0, r1, r2),
            rows,
            g.omega,
        )

    # -- initialisation from the geometry -------------------------------------------------------

    def initialize(
        self,
        fingertip_rotation: ArrayLike,
        fingertip_position: ArrayLike,
        object_rotation: ArrayLike,
        object_position: ArrayLike,
        eta_guess: ArrayLike | None = None,
        tolerance: float = 1e-13,
        max_iterations: int = 50,
    ) -> FloatArray:
        """Contact variables ``eta`` of a fingertip pose against an object pose.

        ``xi`` is the foot of the perpendicular from the fingertip to the surface (Newton on
        ``(o_F - o_o - R_o c) . c_u = 0`` and ``. c_v = 0`` from the surface's projection or
        ``eta_guess``); ``theta`` solves ``R_base R(theta) = R_F^T R_o R_co(xi)``. For planar
        contact types ``theta1 = pi/2`` and ``theta3 = 0``, and ``theta2`` is unrestricted in
        range. Of the two Euler solutions, the one nearest ``eta_guess`` is taken. The angles
        found may be near the singularity: :meth:`needs_rebase` tells, :meth:`rebased` fixes.

        Raises:
            ChartDomainError: if the foot point leaves the chart domain.
        """
        R_F = as_matrix("fingertip_rotation", fingertip_rotation, (3, 3))
        o_F = as_vector("fingertip_position", fingertip_position, 3)
        R_o = as_matrix("object_rotation", object_rotation, (3, 3))
        o_o = as_vector("object_position", object_position, 3)
        guess = None if eta_guess is None else as_vector("eta_guess", eta_guess, 5)
        local = R_o.T @ (o_F - o_o)
        xi = self.surface.project(local) if guess is None else self.surface.wrap(guess[:2])
        xi = self._foot_point(local, xi, tolerance, max_iterations)
        R_cf = R_F.T @ R_o @ self.surface.evaluate(xi).gauss_frame
        if self.contact_type.planar:
            M = rot_x(-math.pi / 2) @ R_cf
            theta2 = math.atan2(M[0, 2], M[0, 0])
            if guess is not None:
                theta2 = guess[3] + (theta2 - guess[3] + math.pi) % (2 * math.pi) - math.pi
            theta = np.array([math.pi / 2, theta2, 0.0])
        else:
            base = self.__dict__["_base"]
            if base is not None:
                R_cf = base.T @ R_cf
            theta = euler_xyz_from_matrix(R_cf, None if guess is None else guess[2:])
        return np.concatenate([xi, theta])

    def _foot_point(
        self, local: FloatArray, xi: FloatArray, tolerance: float, max_iterations: int
    ) -> FloatArray:
        for _ in range(max_iterations):
            d = self.surface.chart_derivatives(xi)
            gap = local - d.c
            residual = np.array([d.c_u @ gap, d.c_v @ gap])
            jac = np.array(
                [
                    [d.c_uu @ gap - d.c_u @ d.c_u, d.c_uv @ gap - d.c_u @ d.c_v],
                    [d.c_uv @ gap - d.c_v @ d.c_u, d.c_vv @ gap - d.c_v @ d.c_v],
                ]
            )
            step = np.linalg.lstsq(jac, -residual, rcond=None)[0]
            xi = self._clamped(xi + step)
            if np.linalg.norm(step) < tolerance:
                break
        return xi

    def _clamped(self, xi: FloatArray) -> FloatArray:
        """Wrap periodic axes; a non-periodic axis is held at its end (a face edge)."""
        values = xi.copy()
        for k, axis in enumerate(self.surface.axes):
            if not axis.periodic:
                values[k] = min(max(values[k], axis.lower), axis.upper)
        return self.surface.wrap(values)


_UNPACKED = frozenset(
    (
        "_c", "_c_u", "_c_v", "_dn_u", "_dn_v", "_eta_rows", "_lever", "_n", "_normal",
        "_omega", "_point", "_position", "_rotation",
    )
)  # fmt: skip
"""The fields of :class:`ContactKinematics` a kernel row holds."""


def _from_kernel_row(row: FloatArray, name: str) -> FloatArray:
    """The array ``name`` of :class:`ContactKinematics` from a kernel row (its layout)."""
    fields = ROW_FIELDS
    if name in ("position_object", "contact_point", "contact_normal", "point_object_frame",
                "normal_object_frame"):  # fmt: skip
        return row[fields[name]].copy()
    if name == "rotation_object":
        return row[fields[name]].reshape(3, 3).copy()
    if name == "c_xi":
        return np.stack((row[fields["c_u"]], row[fields["c_v"]]), axis=1)
    if name == "dn_xi":
        return np.stack((row[fields["dn_u"]], row[fields["dn_v"]]), axis=1)
    if name == "grasp_transpose":
        r0, r1, r2 = row[fields["lever"]].tolist()
        G_T = np.eye(6)
        G_T[:3, 3:] = ((0.0, r2, -r1), (-r2, 0.0, r0), (r1, -r0, 0.0))  # -S(o_F - o_o)
        return G_T
    if name == "eta_jacobian":
        return row[fields[name]].reshape(6, 5).copy()
    J_dl = np.zeros(6)  # compression_jacobian
    J_dl[:3] = row[fields["contact_normal"]]
    return J_dl


def _as_rotation(name: str, value: ArrayLike) -> FloatArray:
    """``value`` as a (3, 3) rotation matrix (``R^T R = I`` within 1e-9, ``det R = +1``)."""
    R = as_matrix(name, value, (3, 3))
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if not (error <= _ROTATION_TOLERANCE and det > 0.0):
        raise InvalidInput(
            f"{name} must be a rotation matrix (R^T R = I within {_ROTATION_TOLERANCE:g}, "
            f"det R = +1), got |R^T R - I|_max = {error:.3g}, det R = {det:.6g}"
        )
    return np.array(R, dtype=float)


def _rows(R: FloatArray) -> Rotation3:
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    return ((a, b, c), (d, e, f), (g, h, i))


def _check_threshold(threshold: float) -> float:
    value = as_scalar("threshold", threshold, positive=True)
    if not value < 1.0:
        raise InvalidInput(f"threshold is a bound on |cos(theta2)| in (0, 1), got {value!r}")
    return value
