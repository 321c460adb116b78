"""The set of contacts of a grasp: stacked kinematics (eq. 11), classification, residuals.

The extended configuration is ``q~ = [q; eta_free]``: the active joints followed by the free
contact variables of the active contacts, contact after contact, in ``eta`` order. With the
pad compressions held at ``dl_d`` (eq. 10), the stacked differential kinematics is
``J~ q~dot = G^T v~_o`` (eq. 11), ``J~ = [J  J_eta]``.

Pad frames: each contact's extended finger starts at its fingertip's pad frame, a fixed
placement ``(R_pad, p_pad)`` in the fingertip frame (``robot.profile.pad_frame(tip)``)::

    R_P = R_F R_pad,   o_P = o_F + R_F p_pad,   J_P = [[I, -S(R_F p_pad)], [0, I]] J_F

(``J_F``, ``J_P`` ``LOCAL_WORLD_ALIGNED``: the origin's velocity and the angular velocity in
world coordinates). ``J_P`` is the ``J`` block of ``J~`` and the lever of ``G_i^T`` is
``o_P - o_o``. Without a pad (or with the identity) the fingertip frame is used as it is.

For a ball-and-socket contact ``R_pad`` only re-parametrises ``theta`` (``R_cf`` absorbs
it), but it puts the Euler singularity where it cannot be reached: ``theta = 0`` is the
contact frame aligned with the pad frame, and ``sin(theta2) = R_cf[0, 2] = x_P . n`` is
``+-1`` only where the surface normal is perpendicular to the pad normal (a pad tilted 90 deg
from the surface). Planar contact types keep the fingertip frame's rotation: their fixed
``theta1 = pi/2``, ``theta3 = 0`` need its z axis normal to the plane (the offset applies).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import accumulate
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._validate import FloatArray, as_scalar
from ..errors import InvalidInput, UnknownFrame
from . import kernels
from .contact import (
    ETA_NAMES,
    REBASE_THRESHOLD,
    Contact,
    ContactKinematics,
    ContactType,
    _check_threshold,
)
from .profile import PadFrame
from .rotations import _log3_list, shift_to_point
from .state import SystemState
from .surfaces import Cylinder, RoundedRectangle, Sphere, Spheroid, Surface

if TYPE_CHECKING:
    from .robot import Robot

IntArray = np.ndarray[Any, np.dtype[np.intp]]

PLANAR_TWIST_ROWS = (0, 1, 5)
"""Rows of a world twist ``[v; omega]`` that a planar task keeps: x, y and yaw."""

SPATIAL_TWIST_ROWS = (0, 1, 2, 3, 4, 5)


@dataclass(frozen=True)
class GraspKinematics:
    """Kinematics of every active contact at one state (cached per :class:`SystemState`).

    Attributes:
        contacts: ``ContactKinematics`` of each active contact, in grasp order.
        fingertip_jacobians: ``J_P_i`` (6, nv) of each active contact's pad frame (the
            fingertip frame's ``J_F_i`` when its pad has no offset), ``LOCAL_WORLD_ALIGNED``.
        jacobian: ``J~`` (6 n_active, n) over ``q~`` (eq. 11).
        grasp_transpose: ``G^T`` (6 n_active, 6), the ``G_i^T`` stacked.
    """

    contacts: tuple[ContactKinematics, ...]
    fingertip_jacobians: tuple[FloatArray, ...]
    jacobian: FloatArray
    grasp_transpose: FloatArray
    _kernel_rows: FloatArray | None = field(default=None, repr=False, compare=False)
    """The rows of :func:`~wbqp.model.kernels.contact_rows` (compiled path), else None."""

    def object_frame_points(self) -> tuple[FloatArray, FloatArray]:
        """The contact points ``c(xi)`` and outward normals ``n(xi)`` (n_active, 3) each.

        Object frame; the same floats as the contacts' ``point_object_frame`` and
        ``normal_object_frame`` (read from the kernel's rows where there are some).
        """
        rows = self._kernel_rows
        if rows is not None:
            return (
                np.ascontiguousarray(rows[:, kernels.ROW_FIELDS["point_object_frame"]]),
                np.ascontiguousarray(rows[:, kernels.ROW_FIELDS["normal_object_frame"]]),
            )
        points = np.array([ck.point_object_frame for ck in self.contacts]).reshape(-1, 3)
        normals = np.array([ck.normal_object_frame for ck in self.contacts]).reshape(-1, 3)
        return points, normals


@dataclass(frozen=True)
class GraspClass:
    """Kinematic classification of a grasp (section II-C).

    Attributes:
        redundant: ``null([J_F_i  J_eta_i]) != {0}`` for some finger i.
        indeterminate: the intersection over i of ``null([-J_eta_i  G_i^T])`` is non-trivial
            (object and passive motions possible with the active joints locked).
        finger_redundancy: ``dim null([J_F_i  J_eta_i])`` per active finger.
        indeterminacy: dimension of that intersection.
    """

    redundant: bool
    indeterminate: bool
    finger_redundancy: tuple[int, ...]
    indeterminacy: int

    @property
    def label(self) -> str:
        """``"redundant, determinate"`` and the like."""
        return (
            f"{'redundant' if self.redundant else 'non-redundant'}, "
            f"{'indeterminate' if self.indeterminate else 'determinate'}"
        )


class Grasp:
    """The contacts of a robot with one object, with which of them are active.

    Args:
        robot: The robot whose fingertips touch the object.
        contacts: Every contact that may become active in the task, in a fixed order.
        active: Which contacts are active (default: all).
        twist_rows: Rows of the 6-D twists kept by tasks: :data:`PLANAR_TWIST_ROWS` for the
            planar case, all six (:data:`SPATIAL_TWIST_ROWS`, six closure rows per contact)
            otherwise.
        pads: The pad frame of each fingertip (module docstring). None takes the robot
            profile's (``robot.profile.pad_frame``; the identity without a profile); a mapping
            gives them by fingertip name, the identity for the tips it leaves out. Planar
            contact types use only the pads' offsets.

    Raises:
        UnknownFrame: if a contact (or ``pads``) names a frame that is not a fingertip of the
            robot.
    """

    def __init__(
        self,
        robot: Robot,
        contacts: Sequence[Contact],
        active: Sequence[bool] | None = None,
        twist_rows: Sequence[int] = SPATIAL_TWIST_ROWS,
        pads: Mapping[str, PadFrame] | None = None,
    ):
        self.robot = robot
        self.contacts = tuple(contacts)
        for contact in self.contacts:
            if contact.tip not in robot.fingertips:
                raise UnknownFrame(contact.tip, robot.fingertips)
        for name in pads or ():
            if name not in robot.fingertips:
                raise UnknownFrame(name, robot.fingertips)
        self._pads_given = pads
        self.pad_frames: tuple[PadFrame, ...] = tuple(
            _pad_of(robot, c.tip, pads) for c in self.contacts
        )
        """The pad frame of each contact's fingertip (identity where none is given)."""
        # per contact: R_pad (None: identity, and for planar types) and p_pad (None: zero)
        self._pad_rotations = tuple(
            None
            if c.contact_type.planar or np.array_equal(p.rotation, np.eye(3))
            else np.array(p.rotation, dtype=float)
            for c, p in zip(self.contacts, self.pad_frames)
        )
        self._pad_offsets = tuple(
            None if not np.any(p.offset) else np.array(p.offset, dtype=float)
            for p in self.pad_frames
        )
        flags = [True] * len(self.contacts) if active is None else [bool(a) for a in active]
        if len(flags) != len(self.contacts):
            raise InvalidInput(
                f"active must have one flag per contact ({len(self.contacts)}), got {len(flags)}"
            )
        self.active = tuple(flags)
        self.twist_rows = tuple(int(r) for r in twist_rows)
        self.active_indices = tuple(i for i, a in enumerate(self.active) if a)
        offsets, layout, start = {}, [], robot.nv
        for i in self.active_indices:
            offsets[i] = start
            for k in self.contacts[i].free:
                layout.append((i, k))
            start += len(self.contacts[i].free)
        self.eta_offsets: dict[int, int] = offsets
        self.eta_layout: tuple[tuple[int, int], ...] = tuple(layout)
        # the layout as index arrays of eta (each free variable once)
        self._free_eta = (
            np.array([i for i, _ in layout], dtype=np.intp),
            np.array([k for _, k in layout], dtype=np.intp),
        )
        self.n_eta = len(layout)
        self.n = robot.nv + self.n_eta
        self._active_rows = list(self.active_indices)
        self._free_columns = {
            i: np.array(self.contacts[i].free, dtype=np.intp) for i in self.active_indices
        }
        self._rows = np.array(
            [6 * r + k for r in range(len(self.active_indices)) for k in self.twist_rows], dtype=int
        )
        self._stacked_identity = np.tile(np.eye(6), (len(self.active_indices), 1))
        self._tip_frames = tuple(robot.frame_id(self.contacts[i].tip) for i in self.active_indices)
        self._has_pad = tuple(
            self._pad_rotations[i] is not None or self._pad_offsets[i] is not None
            for i in self.active_indices
        )
        # what rebased() watches: (contact, whether its chart may change) per spatial contact
        self._rebase_watch = tuple(
            (i, c.contact_type.sliding and type(c.surface).needs_rechart is not _NEVER_RECHART)
            for i, c in ((i, self.contacts[i]) for i in self.active_indices)
            if c.contact_type.spatial_rotation
        )
        # where evaluate() writes the free J_eta columns and the -S(o_F - o_o) blocks of G^T
        eta_rows, eta_cols = [], []
        for r, i in enumerate(self.active_indices):
            for a in range(6):
                for j in range(len(self.contacts[i].free)):
                    eta_rows.append(6 * r + a)
                    eta_cols.append(offsets[i] + j)
        self._eta_index = (np.array(eta_rows, dtype=np.intp), np.array(eta_cols, dtype=np.intp))
        tops = np.repeat(6 * np.arange(len(self.active_indices)), 6)
        self._lever_index = (
            tops + np.tile([0, 0, 1, 1, 2, 2], len(self.active_indices)),
            np.tile([4, 5, 3, 5, 3, 4], len(self.active_indices)),
        )

    # -- configuration changes ----------------------------------------------------------------

    @property
    def tips(self) -> tuple[str, ...]:
        """Fingertip frame of each contact."""
        return tuple(c.tip for c in self.contacts)

    def index(self, tip: str) -> int:
        """Index of the contact of fingertip ``tip``."""
        if tip not in self.tips:
            raise UnknownFrame(tip, self.tips)
        return self.tips.index(tip)

    def with_active(self, tip: str, active: bool) -> Grasp:
        """A grasp with contact ``tip`` switched on or off."""
        flags = list(self.active)
        flags[self.index(tip)] = active
        return Grasp(self.robot, self.contacts, flags, self.twist_rows, self._pads_given)

    def with_type(self, tip: str, contact_type: ContactType) -> Grasp:
        """A grasp with the contact of ``tip`` given another contact type."""
        contacts = list(self.contacts)
        i = self.index(tip)
        contacts[i] = contacts[i].with_type(contact_type)
        return Grasp(self.robot, contacts, self.active, self.twist_rows, self._pads_given)

    def with_contact(self, tip: str, contact: Contact) -> Grasp:
        """A grasp with the contact of ``tip`` replaced (same tip; e.g. another chart)."""
        i = self.index(tip)
        if contact.tip != tip:
            raise InvalidInput(f"with_contact({tip!r}, ...) got a contact of {contact.tip!r}")
        contacts = list(self.contacts)
        contacts[i] = contact
        return Grasp(self.robot, contacts, self.active, self.twist_rows, self._pads_given)

    def rebased(
        self, state: SystemState, threshold: float = REBASE_THRESHOLD
    ) -> tuple[Grasp, SystemState]:
        """Re-base the active contacts' coordinates before they become singular.

        - Euler angles near ``det H = cos(theta2) = 0``: every active contact whose three
          angles vary and whose ``|cos(theta2)|`` is below ``threshold`` gets
          ``R_base <- R_base R(theta)`` and ``theta <- 0`` (:meth:`Contact.rebased`). The
          object pose through every chain is unchanged (to round-off), so are ``G^T``, the
          joint and ``xi`` columns of ``J~``; the ``theta`` columns are re-expressed in the new
          angles.
        - Charts near their edge: a sliding contact on a surface covered by an atlas
          (:class:`~wbqp.model.surfaces.RoundedBox`) whose ``xi`` passes the chart's switch
          line (:meth:`Surface.needs_rechart`) moves to the best chart
          (:meth:`Contact.recharted`: same point, same ``R_cf R_co^T``, ``theta = 0``).

        Call it between control ticks (not inside a Runge-Kutta step): the controller then
        continues with the returned pair.

        Returns:
            ``(grasp, state)``: ``self`` and ``state`` themselves when no contact needs it
            (planar contact types never do), else a new grasp and a state with the new
            ``eta`` (and an empty cache).

        Raises:
            InvalidInput: if ``threshold`` is not in (0, 1).
        """
        if threshold != REBASE_THRESHOLD:
            _check_threshold(threshold)
        if not self._rebase_watch:
            return self, state
        eta_all = state.eta
        theta2 = eta_all[:, 3].tolist()
        angles, charts = [], []
        for i, atlas in self._rebase_watch:
            if atlas and self.contacts[i].surface.needs_rechart(eta_all[i, :2]):
                charts.append(i)
            elif abs(math.cos(theta2[i])) < threshold:
                angles.append(i)
        if not angles and not charts:
            return self, state
        contacts = list(self.contacts)
        eta = eta_all.copy()
        for i in angles:
            contacts[i], eta[i] = contacts[i].rebased(eta[i])
        for i in charts:
            c = contacts[i]
            chart = c.surface.chart_for(c.surface.point(eta[i, :2]))
            contacts[i], eta[i] = c.recharted(eta[i], chart)
        grasp = Grasp(self.robot, contacts, self.active, self.twist_rows, self._pads_given)
        return grasp, state.replace(eta=eta)

    def variable_names(self) -> list[str]:
        """Names of the entries of ``q~``: joint names, then ``tip_1.u``-style names."""
        names = list(self.robot.joint_names)
        names += [f"{self.contacts[i].tip}.{ETA_NAMES[k]}" for i, k in self.eta_layout]
        return names

    # -- q~ <-> state -----------------------------------------------------------------------

    def pack(self, state: SystemState) -> FloatArray:
        """``q~ = [q; eta_free]`` of a state."""
        return np.concatenate([state.q, state.eta[self._free_eta]])

    def unpack(self, state: SystemState, q_ext: FloatArray) -> SystemState:
        """A state with ``q`` and the free contact variables taken from ``q~``.

        Raises:
            InvalidInput: for a ``q~`` that is not of shape (n,).
        """
        q_ext = np.asarray(q_ext, dtype=float)
        if q_ext.shape != (self.n,):
            raise InvalidInput(f"q~ must have shape ({self.n},), got {q_ext.shape}")
        eta = state.eta.copy()
        nv = self.robot.nv
        eta[self._free_eta] = q_ext[nv:]
        for i in self.active_indices:
            eta[i, :2] = self.contacts[i].surface.wrap(eta[i, :2])
        return state.replace(q=np.array(q_ext[:nv]), eta=eta)

    def integrate(self, state: SystemState, delta: FloatArray) -> SystemState:
        """The state moved by ``delta`` (n,) in ``q~``: ``q (+) delta_q``, ``eta + delta_eta``.

        The joints move with :meth:`Robot.integrate` (``pinocchio.integrate`` where the robot
        has a free flyer; ``q + delta`` otherwise, the same float operations as
        ``unpack(state, pack(state) + delta)``), the free contact variables add.

        Raises:
            InvalidInput: for a ``delta`` that is not of shape (n,).
        """
        if delta.shape != (self.n,):
            raise InvalidInput(f"delta must have shape ({self.n},), got {delta.shape}")
        nv = self.robot.nv
        eta = state.eta.copy()
        eta[self._free_eta] += delta[nv:]  # each entry once: elementwise
        for i in self.active_indices:
            eta[i, :2] = self.contacts[i].surface.wrap(eta[i, :2])
        return state.replace(q=self.robot.integrate(state.q, delta[:nv]), eta=eta)

    def check_state(self, state: SystemState) -> None:
        """Shapes and finiteness of a state against this grasp and robot.

        Raises:
            InvalidInput: naming the offending entry.
        """
        if state.q.shape != (self.robot.nq,):
            raise InvalidInput(f"q must have shape ({self.robot.nq},), got {state.q.shape}")
        n = len(self.contacts)
        if state.eta.shape != (n, 5) or state.compression.shape != (n,):
            raise InvalidInput(
                f"eta must have shape ({n}, 5) and compression ({n},), got "
                f"{state.eta.shape} and {state.compression.shape}"
            )
        if self.active_indices and np.isfinite(state.eta[self._active_rows]).all():
            return
        for i in self.active_indices:
            if not np.all(np.isfinite(state.eta[i])):
                raise InvalidInput(
                    f"eta of active contact {self.contacts[i].tip} is not finite: "
                    f"{state.eta[i].tolist()}"
                )

    def initial_eta(
        self,
        q: FloatArray,
        object_rotation: FloatArray,
        object_position: FloatArray,
        previous: FloatArray | None = None,
    ) -> FloatArray:
        """Contact variables (N, 5) of every contact from the geometry (docs/math.md).

        Each contact's ``eta`` is found from its pad frame's pose at ``q`` against the object
        pose (:meth:`Contact.initialize`, in the contact's Euler base), starting from
        ``previous`` where given (so that a re-initialisation stays on the same Euler branch
        and chart sheet). The angles may come out near ``cos(theta2) = 0``: :meth:`rebased`.
        """
        self.robot.update(q)
        eta = np.full((len(self.contacts), 5), np.nan)
        for i, contact in enumerate(self.contacts):
            R_F, o_F = self.pad_pose(contact.tip)
            guess = None
            if previous is not None and np.all(np.isfinite(previous[i])):
                guess = previous[i]
            eta[i] = contact.initialize(R_F, o_F, object_rotation, object_position, guess)
        return eta

    # -- kinematics ---------------------------------------------------------------------------

    def pad_pose(self, tip: str, q: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """World pose ``(R_P, o_P)`` of a contact's pad frame at the last update (or at ``q``).

        ``R_P = R_F R_pad`` (its z axis is the outward pad normal), ``o_P = o_F + R_F p_pad``:
        the frame the contact's extended finger starts from. For a planar contact type
        ``R_P = R_F`` (module docstring).
        """
        i = self.index(tip)
        if q is not None:
            self.robot.update(q)
        R_F, o_F, _ = self.robot._frame(self.robot.frame_id(tip))
        R, p, _ = self._pad_frame_kinematics(i, R_F, o_F, None)
        return np.array(R), np.array(p)

    def pad_jacobian(self, tip: str, q: FloatArray | None = None) -> FloatArray:
        """``J_P`` (6, nv) of a contact's pad frame, ``LOCAL_WORLD_ALIGNED`` (module docstring)."""
        i = self.index(tip)
        if q is not None:
            self.robot.update(q)
        R_F, o_F, J_F = self.robot._frame(self.robot.frame_id(tip))
        J = self._pad_frame_kinematics(i, R_F, o_F, J_F)[2]
        return np.array(J)

    def _pad_frame_kinematics(
        self, i: int, R_F: FloatArray, o_F: FloatArray, J_F: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, Any]:
        """``(R_P, o_P, J_P)`` of contact ``i`` from its fingertip's ``(R_F, o_F, J_F)``.

        The arrays themselves where the pad is the identity; ``J_P`` is None when ``J_F`` is.
        """
        rotation, offset = self._pad_rotations[i], self._pad_offsets[i]
        R, p, J = R_F, o_F, J_F
        if offset is not None:
            lever = R_F @ offset
            p = o_F + lever
            if J_F is not None:
                J = J_F.copy()
                shift_to_point(J, lever)  # v_P = v_F + omega x (R_F p_pad)
        if rotation is not None:
            R = R_F @ rotation
        return R, p, J

    def evaluate(self, state: SystemState) -> GraspKinematics:
        """Contact kinematics, ``J~`` and ``G^T`` of every active contact (cached in ``state``)."""
        return state.memo("grasp", self, lambda: self._evaluate(state), object_free=True)

    def _evaluate(self, state: SystemState) -> GraspKinematics:
        if kernels.ENABLED and self.active_indices:
            evaluated = self._evaluate_compiled(state)
            if evaluated is not None:
                return evaluated
        return self._evaluate_reference(state)

    def _kernel_plan(self) -> _KernelPlan:
        """The constant inputs of :func:`~wbqp.model.kernels.contact_rows` (built once)."""
        plan: _KernelPlan | None = self.__dict__.get("_wbqp_kernel_plan")
        if plan is not None:
            return plan
        contacts = [self.contacts[i] for i in self.active_indices]
        K = len(contacts)
        base = np.tile(np.eye(3), (K, 1, 1))
        has_base = np.zeros(K, dtype=np.int64)
        kind = np.zeros(K, dtype=np.int64)
        rr = np.zeros((K, 5))
        segments: list[list[float]] = []
        for r, contact in enumerate(contacts):
            if contact.__dict__["_base"] is not None:
                base[r] = contact.__dict__["_base"]
                has_base[r] = 1
            surface = contact.surface
            if type(surface) is RoundedRectangle:
                kind[r] = kernels.ROUNDED_RECTANGLE
                v_axis = surface.axes[1]
                first = len(segments)
                for seg in surface._segments:
                    segments.append(
                        [seg.start_u, *seg.origin, *seg.direction, 1.0 if seg.is_arc else 0.0]
                    )
                rr[r] = (surface.perimeter, v_axis.lower, v_axis.upper, first, len(segments))
        free = [k for c in contacts for k in c.free]
        given = tuple(r for r in range(K) if kind[r] == kernels.CHART_GIVEN)
        plan = _KernelPlan(
            base=base,
            has_base=has_base,
            rest=np.array([c.rest_length for c in contacts], dtype=float),
            kind=kind,
            given=given,
            rr=rr,
            segments=np.array(segments, dtype=float).reshape(len(segments), 6),
            free=np.array(free, dtype=np.int64),
            columns=np.array([self.eta_offsets[i] for i in self.active_indices], dtype=np.int64),
            active=np.array(self.active_indices, dtype=np.int64),
            chart=np.zeros((K, 18)),
            free_start=np.array([0, *accumulate(len(c.free) for c in contacts)], dtype=np.int64),
            given_kernel=self._given_chart_plan(given),
        )
        self.__dict__["_wbqp_kernel_plan"] = plan
        return plan

    def _given_chart_plan(
        self, given: tuple[int, ...]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], FloatArray,
               FloatArray] | None:  # fmt: skip
        """The inputs of :func:`~wbqp.model.kernels.given_charts` for the given contacts.

        None when a given surface is not a sphere, spheroid or cylinder (Python gives them).
        """
        if not given:
            return None
        index, kind, params, axes = [], [], [], []
        for r in given:
            i = self.active_indices[r]
            surface = self.contacts[i].surface
            if isinstance(surface, Sphere) and type(surface) in (Sphere, Spheroid):
                kind.append(kernels.SPHEROID_CHART)
                params.append(surface._semi_axes())
            elif type(surface) is Cylinder:
                kind.append(kernels.CYLINDER_CHART)
                params.append((surface.radius, 0.0))
            else:
                return None
            index.append(i)
            axes.append(
                [v for a in surface.axes for v in (a.lower, a.upper, a.period, float(a.periodic))]
            )
        return (
            np.array(index, dtype=np.int64),
            np.array(given, dtype=np.int64),
            np.array(kind, dtype=np.int64),
            np.array(params, dtype=float),
            np.array(axes, dtype=float),
        )

    def _evaluate_compiled(self, state: SystemState) -> GraspKinematics | None:
        """:meth:`_evaluate` through the kernel (None: take the reference path, which raises).

        The same kinematics as ``Contact._kinematics`` (``tests/model/test_row_kernels.py``
        compares them): one kernel call gives every contact's rows, ``J~`` and ``G^T``. The
        kernel checks that ``eta`` and the compressions of the active contacts are finite.
        """
        q, eta_all, compression = state.q, state.eta, state.compression
        n_contacts = len(self.contacts)
        if (
            q.shape != (self.robot.nq,)
            or eta_all.shape != (n_contacts, 5)
            or compression.shape != (n_contacts,)
        ):
            return None  # check_state raises
        robot = self.robot
        try:
            robot.update(q)
        except InvalidInput:
            return None  # the reference path raises, in its order of checks
        plan = self._kernel_plan()
        rotations, positions, jacobians = [], [], []
        for i, frame_id, has_pad in zip(self.active_indices, self._tip_frames, self._has_pad):
            R_F, o_F, J_F = robot._frame(frame_id)
            if has_pad:
                R_F, o_F, J_F = self._pad_frame_kinematics(i, R_F, o_F, J_F)
            rotations.append(R_F)
            positions.append(o_F)
            jacobians.append(J_F)
        chart = plan.chart
        if plan.given:
            chart = np.zeros(chart.shape)
            inputs = plan.given_kernel
            if inputs is None or kernels.given_charts(eta_all, *inputs, chart) != 0:
                # a surface the kernel does not know, or a coordinate not finite or out of
                # its interval: the charts in Python (None or the domain's error, as before)
                for r in plan.given:
                    i = self.active_indices[r]
                    if not np.isfinite(eta_all[i, :2]).all():
                        return None
                    surface = self.contacts[i].surface
                    xi = surface.wrap(eta_all[i, :2])
                    c, c_u, c_v, c_uu, c_uv, c_vv = surface._chart_lists(xi)
                    chart[r] = c + c_u + c_v + c_uu + c_uv + c_vv
        out, J, G_T, status = kernels.contact_rows(
            np.array(rotations), np.array(positions), np.concatenate(jacobians), plan.base,
            plan.has_base, eta_all, compression, plan.active, plan.rest, plan.kind, chart,
            plan.rr, plan.segments, plan.free, plan.free_start, plan.columns, self.n,
        )  # fmt: skip
        if status != 0:
            return None
        kinematics = tuple(ContactKinematics._from_row(row) for row in out)
        return GraspKinematics(kinematics, tuple(jacobians), J, G_T, out)

    def _evaluate_reference(self, state: SystemState) -> GraspKinematics:
        """:meth:`_evaluate` in Python, contact by contact (the reference path)."""
        self.check_state(state)
        robot = self.robot
        robot.update(state.q)
        kinematics, jacobians = [], []
        eta_values: list[float] = []
        lever_values: list[float] = []
        eta_all = state.eta
        for i, frame_id, has_pad in zip(self.active_indices, self._tip_frames, self._has_pad):
            contact = self.contacts[i]
            R_F, o_F, J_F = robot._frame(frame_id)
            if has_pad:
                R_F, o_F, J_F = self._pad_frame_kinematics(i, R_F, o_F, J_F)
            dl = float(state.compression[i])
            if not math.isfinite(dl):
                as_scalar("compression", dl)  # raises InvalidInput
            # check_state checked eta; the robot gives finite (3, 3) and (3,) arrays
            ck = contact._kinematics(R_F, o_F, np.array(eta_all[i], dtype=float), dl)
            free = contact.free
            eta_values += [r[k] for r in ck._eta_rows for k in free]  # free columns of J_eta
            r0, r1, r2 = ck._lever
            lever_values += (r2, -r1, -r2, r0, r1, -r0)  # -S(o_F - o_o), row by row
            kinematics.append(ck)
            jacobians.append(J_F)
        J = np.zeros((6 * len(self.active_indices), self.n))
        G_T = self._stacked_identity.copy()
        if jacobians:
            J[:, : robot.nv] = np.concatenate(jacobians)
            J[self._eta_index] = eta_values
            G_T[self._lever_index] = lever_values
        return GraspKinematics(tuple(kinematics), tuple(jacobians), J, G_T)

    def object_pose_errors(self, state: SystemState) -> FloatArray:
        """Pose error ``e~_o`` (6 n_active,) between the desired pose and each chain's (eq. 12).

        Per active contact: ``[o_d - o_o_i; log(R_d R_o_i^T)]``, the orientation error as the
        rotation vector in the world frame.
        """
        return state.memo("object_pose_errors", self, lambda: self._pose_errors(state)).copy()

    def _pose_targets(self, state: SystemState, gain: float) -> FloatArray | None:
        """``G^T (v~_od + K_o e~_o)`` (6 n_active,) through the kernel (None: not compiled).

        The object-pose task's targets (eq. 12); the errors are cached for
        :meth:`object_pose_errors` on the way.
        """
        rows = self.evaluate(state)._kernel_rows
        if rows is None:
            return None
        errors, targets = kernels.pose_rows(
            rows, state.object_rotation, state.object_position, state.object_velocity, gain
        )
        state.memo("object_pose_errors", self, lambda: errors)
        return targets

    def _pose_errors(self, state: SystemState) -> FloatArray:
        gk = self.evaluate(state)
        if gk._kernel_rows is not None:
            compiled: FloatArray = kernels.pose_rows(
                gk._kernel_rows,
                state.object_rotation,
                state.object_position,
                state.object_velocity,
                0.0,
            )[0]
            return compiled
        errors: list[float] = []
        d0, d1, d2 = state.object_position.tolist()
        R_d = state.object_rotation
        for ck in gk.contacts:
            o0, o1, o2 = ck._position
            errors += (d0 - o0, d1 - o1, d2 - o2)
            errors += _log3_list(R_d @ ck.rotation_object.T)
        return np.array(errors, dtype=float)

    def rows(self) -> IntArray:
        """Indices of the rows of ``J~`` (and of the stacked errors) that tasks keep."""
        return self._rows.copy()

    # -- classification (section II-C) ----------------------------------------------------------

    def classify(self, state: SystemState, tolerance: float = 1e-9) -> GraspClass:
        """Redundant / indeterminate classification of the active grasp.

        Both tests use the kept twist rows (six per contact in 3-D); ranks count singular
        values above ``tolerance`` times the largest one (or 1). ``J_F_i`` is the pad frame's
        Jacobian restricted to the joints of finger i's chain (actuated coordinates: a
        coupled finger counts its driver once).
        """
        gk = self.evaluate(state)
        rows = np.array(self.twist_rows)
        redundancy = []
        blocks = []
        for r, i in enumerate(self.active_indices):
            contact = self.contacts[i]
            chain = self.robot.chain_indices(contact.tip)
            J_eta = gk.contacts[r].eta_jacobian[np.ix_(rows, np.array(contact.free))]
            finger = np.hstack([gk.fingertip_jacobians[r][np.ix_(rows, chain)], J_eta])
            redundancy.append(finger.shape[1] - _rank(finger, tolerance))
            blocks.append((J_eta, gk.contacts[r].grasp_transpose[np.ix_(rows, rows)]))
        n_eta = sum(b[0].shape[1] for b in blocks)
        n_obj = len(rows)
        stacked = np.zeros((len(rows) * len(blocks), n_eta + n_obj))
        col = 0
        for r, (J_eta, G_T) in enumerate(blocks):
            block = slice(len(rows) * r, len(rows) * (r + 1))
            stacked[block, col : col + J_eta.shape[1]] = -J_eta
            stacked[block, n_eta:] = G_T
            col += J_eta.shape[1]
        indeterminacy = stacked.shape[1] - _rank(stacked, tolerance) if blocks else 0
        return GraspClass(
            redundant=any(d > 0 for d in redundancy),
            indeterminate=indeterminacy > 0,
            finger_redundancy=tuple(redundancy),
            indeterminacy=indeterminacy,
        )

    # -- frictionless-equilibrium residuals (eqs. 22-23) -------------------------------------

    def residual_vectors(
        self, state: SystemState, moment_scale: float = 1.0
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``f = sum_i n_i``, ``m = sum_i c_i x n_i / L`` and their Jacobians over ``q~``.

        Object frame, active contacts only (eqs. 22-23). ``moment_scale`` is the characteristic
        length ``L`` (m) that makes ``m`` dimensionless like ``f`` (1 gives the paper's ``m``).
        The Jacobians (3, n) are non-zero only in the free ``xi`` columns:
        ``df/dxi_i = dn_i/dxi``, ``dm/dxi_i = (S(c_i) dn_i/dxi - S(n_i) dc_i/dxi) / L``.
        """
        f, J_f, m, J_m = state.memo(
            "residual_vectors", self, lambda: self._residual_sums(state), object_free=True
        )
        if moment_scale != 1.0:
            if isinstance(m, np.ndarray):  # the kernel's arrays (the same divisions)
                m, J_m = m / moment_scale, J_m / moment_scale
            else:
                m = [v / moment_scale for v in m]
                J_m = [[v / moment_scale for v in row] for row in J_m]
        return np.array(f), np.array(J_f), np.array(m), np.array(J_m)

    def _residual_sums(
        self, state: SystemState
    ) -> tuple[list[float], list[list[float]], list[float], list[list[float]]]:
        """``f``, ``J_f``, ``m`` and ``J_m`` of :meth:`residual_vectors` at ``L = 1``, as lists.

        (As arrays from :func:`~wbqp.model.kernels.residual_sums` on the compiled path.)

        The same sums on floats (``tests/model/test_fast_paths.py`` checks them against the
        array formulas); the moment of another ``L`` is this one divided by ``L``.
        """
        gk = self.evaluate(state)
        if gk._kernel_rows is not None:
            plan = self._kernel_plan()
            return kernels.residual_sums(  # type: ignore[no-any-return,unused-ignore]
                gk._kernel_rows, self.n, plan.columns, plan.free, plan.free_start
            )
        f0 = f1 = f2 = m0 = m1 = m2 = 0.0
        J_f = [[0.0] * self.n for _ in range(3)]
        J_m = [[0.0] * self.n for _ in range(3)]
        for r, i in enumerate(self.active_indices):
            ck = gk.contacts[r]
            c0, c1, c2 = ck._c
            n0, n1, n2 = ck._n
            f0, f1, f2 = f0 + n0, f1 + n1, f2 + n2
            m0 += c1 * n2 - c2 * n1
            m1 += c2 * n0 - c0 * n2
            m2 += c0 * n1 - c1 * n0
            start = self.eta_offsets[i]
            free = self.contacts[i].free
            if not any(k < 2 for k in free):
                continue
            dn, dc = (ck._dn_u, ck._dn_v), (ck._c_u, ck._c_v)  # columns of dn/dxi, dc/dxi
            for j, k in enumerate(free):
                if k < 2:
                    col = start + j
                    d0, d1, d2 = dn[k]
                    e0, e1, e2 = dc[k]
                    J_f[0][col], J_f[1][col], J_f[2][col] = d0, d1, d2
                    # c x dn - n x dc
                    J_m[0][col] = (c1 * d2 - c2 * d1) - (n1 * e2 - n2 * e1)
                    J_m[1][col] = (c2 * d0 - c0 * d2) - (n2 * e0 - n0 * e2)
                    J_m[2][col] = (c0 * d1 - c1 * d0) - (n0 * e1 - n1 * e0)
        return [f0, f1, f2], J_f, [m0, m1, m2], J_m

    def residuals(self, state: SystemState, moment_scale: float = 1.0) -> tuple[float, float]:
        """``(eps_f, eps_m) = (|f|^2 / 2, |m|^2 / 2)`` (eqs. 22-23) over the active contacts.

        Zero residuals mean frictionless force closure, which takes contacts: with none
        active the sums are empty and their zero would read as closure, so this raises, as
        TSID and Drake refuse to evaluate a contact quantity without a contact. (A run
        record holds NaN for such ticks: the record's "does not apply".)

        Raises:
            InvalidInput: if no contact is active.
        """
        if not self.active_indices:
            raise InvalidInput(
                "residuals need at least one active contact (the empty sums' zero would read "
                f"as force closure); active: none of {', '.join(self.tips)}"
            )
        f, _, m, _ = self.residual_vectors(state, moment_scale)
        return 0.5 * float(f @ f), 0.5 * float(m @ m)

    def residual_gradients(
        self, state: SystemState, moment_scale: float = 1.0
    ) -> tuple[FloatArray, FloatArray]:
        """Gradients over ``q~`` of ``eps_f`` and ``eps_m``: ``J_f^T f`` and ``J_m^T m``."""
        f, J_f, m, J_m = self.residual_vectors(state, moment_scale)
        return J_f.T @ f, J_m.T @ m


@dataclass(frozen=True)
class _KernelPlan:
    """The constant inputs of :func:`~wbqp.model.kernels.contact_rows` for one grasp."""

    base: FloatArray  # (K, 3, 3) Euler bases (identity where none)
    has_base: NDArray[np.int64]  # (K,) 1 where a base applies
    rest: FloatArray  # (K,) rest lengths
    kind: NDArray[np.int64]  # (K,) surface kind of each contact
    given: tuple[int, ...]  # contacts whose chart Python evaluates (kind CHART_GIVEN)
    rr: FloatArray  # (K, 5) rounded-rectangle parameters
    segments: FloatArray  # (T, 6) boundary pieces of the rounded rectangles
    free: NDArray[np.int64]  # free variables, contact after contact
    free_start: NDArray[np.int64]  # (K + 1,) where each contact's free variables start
    columns: NDArray[np.int64]  # (K,) first q~ column of each contact's free variables
    active: NDArray[np.int64]  # (K,) the active contacts
    chart: FloatArray  # (K, 18) zeros, never written: the charts when Python gives none
    # the given charts through kernels.given_charts (None: a surface it does not know)
    given_kernel: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], FloatArray,
                        FloatArray] | None  # fmt: skip


_NEVER_RECHART = Surface.needs_rechart  # a surface of one chart keeps it


def _pad_of(robot: Robot, tip: str, pads: Mapping[str, PadFrame] | None) -> PadFrame:
    """The pad frame of ``tip``: from ``pads`` if given, else from the robot's profile."""
    if pads is not None:
        return pads.get(tip, PadFrame.identity())
    profile = getattr(robot, "profile", None)
    if profile is None or tip not in profile.fingertips:
        return PadFrame.identity()
    return profile.pad_frame(tip)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a x b`` of two 3-vectors (``np.cross`` costs tens of microseconds on these)."""
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _rank(matrix: FloatArray, tolerance: float) -> int:
    if matrix.size == 0:
        return 0
    s = np.linalg.svd(matrix, compute_uv=False)
    return int(np.sum(s > tolerance * max(float(s[0]), 1.0)))
