"""Actuated coordinates: joint couplings ``q = S q_a + o`` on a Pinocchio model.

A coupled joint follows another one linearly, ``q_joint = ratio * q_driver + offset`` (a URDF
``<mimic>`` tag, or a profile's coupling where the tags are broken, as on Alex's fingers). The
controller's coordinates ``q_a`` are the model's joints less the coupled ones, in model order;
free-flyer and other multi-coordinate joints are kept whole. With ``S`` the (model nv, nv)
selection-and-ratio matrix, a model velocity is ``v = S v_a`` and every model Jacobian maps to
the controller's columns by the chain rule ``J_a = J S`` (:meth:`ActuationMap.actuated_columns`).
A coupled joint's limits bound its driver too: ``lo <= ratio q_d + offset <= hi``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .._validate import FloatArray
from ..errors import InvalidInput, UnknownJoint
from . import kernels

__all__ = ["ActuationMap", "JointCoupling"]

IntArray = np.ndarray[tuple[int], np.dtype[np.intp]]


@dataclass(frozen=True)
class JointCoupling:
    """``q_joint = ratio * q_driver + offset`` (rad or m).

    Attributes:
        joint: The coupled (driven) joint; it leaves the controller's coordinates.
        driver: The joint it follows (an actuated 1-DOF joint).
        ratio: ``dq_joint / dq_driver`` (dimensionless), non-zero.
        offset: ``q_joint`` when ``q_driver = 0`` (rad or m).

    Raises:
        InvalidInput: for a zero or non-finite ratio, a non-finite offset, or a joint that
            drives itself.
    """

    joint: str
    driver: str
    ratio: float = 1.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ratio) and self.ratio != 0.0):
            raise InvalidInput(
                f"coupling of {self.joint!r}: ratio must be finite and non-zero, got {self.ratio}"
            )
        if not math.isfinite(self.offset):
            raise InvalidInput(
                f"coupling of {self.joint!r}: offset must be finite, got {self.offset}"
            )
        if self.joint == self.driver:
            raise InvalidInput(f"coupling of {self.joint!r}: a joint cannot drive itself")


class ActuationMap:
    """The controller's coordinates of a model with couplings (identity when there are none).

    Args:
        model: The Pinocchio model.
        couplings: The couplings; each coupled joint and its driver must be 1-DOF joints of
            the model (``nq = nv = 1``), a coupled joint cannot drive another, and a joint is
            coupled at most once.

    Attributes:
        nq, nv: Sizes of the controller's configuration and velocity.
        joint_ids: Model joint ids of the controller's joints, in model order.
        couplings: The couplings, in model order of the coupled joints.
        identity: True when there is no coupling (controller = model coordinates).
        selection: ``S`` (model nv, nv), read-only.

    Raises:
        UnknownJoint: for a coupling naming a joint the model does not have.
        InvalidInput: for a coupling that breaks one of the rules above.
    """

    def __init__(self, model: pin.Model, couplings: Sequence[JointCoupling] = ()):
        names = [str(n) for n in list(model.names)]
        ids = {name: j for j, name in enumerate(names) if j > 0}
        by_joint: dict[int, JointCoupling] = {}
        for coupling in couplings:
            for role, name in (("joint", coupling.joint), ("driver", coupling.driver)):
                if name not in ids:
                    raise UnknownJoint(name, names[1:])
                joint = model.joints[ids[name]]
                if int(joint.nq) != 1 or int(joint.nv) != 1:
                    raise InvalidInput(
                        f"coupling {coupling.joint!r} <- {coupling.driver!r}: the {role} "
                        f"{name!r} must be a 1-DOF joint, it has nq={joint.nq}, nv={joint.nv}"
                    )
            if ids[coupling.joint] in by_joint:
                raise InvalidInput(f"joint {coupling.joint!r} is coupled twice")
            by_joint[ids[coupling.joint]] = coupling
        driven = {c.driver for c in by_joint.values()} & {c.joint for c in by_joint.values()}
        if driven:
            raise InvalidInput(
                f"a coupled joint cannot drive another: {sorted(driven)} (chain the ratios)"
            )
        self.model_nq, self.model_nv = int(model.nq), int(model.nv)
        self.joint_ids: tuple[int, ...] = tuple(
            j for j in range(1, int(model.njoints)) if j not in by_joint
        )
        self.couplings: tuple[JointCoupling, ...] = tuple(by_joint[j] for j in sorted(by_joint))
        self.identity = not self.couplings
        kept_q: list[int] = []
        kept_v: list[int] = []
        for j in self.joint_ids:
            joint = model.joints[j]
            kept_q.extend(range(int(joint.idx_q), int(joint.idx_q) + int(joint.nq)))
            kept_v.extend(range(int(joint.idx_v), int(joint.idx_v) + int(joint.nv)))
        self.nq, self.nv = len(kept_q), len(kept_v)
        self._kept_q = np.array(kept_q, dtype=np.intp)
        self._kept_v = np.array(kept_v, dtype=np.intp)
        q_of_model = {m: a for a, m in enumerate(kept_q)}
        v_of_model = {m: a for a, m in enumerate(kept_v)}
        self._coupled_q = np.array(
            [int(model.joints[ids[c.joint]].idx_q) for c in self.couplings], dtype=np.intp
        )
        self._coupled_v = np.array(
            [int(model.joints[ids[c.joint]].idx_v) for c in self.couplings], dtype=np.intp
        )
        self._driver_q = np.array(
            [q_of_model[int(model.joints[ids[c.driver]].idx_q)] for c in self.couplings],
            dtype=np.intp,
        )
        self._driver_v = np.array(
            [v_of_model[int(model.joints[ids[c.driver]].idx_v)] for c in self.couplings],
            dtype=np.intp,
        )
        self._ratios = np.array([c.ratio for c in self.couplings], dtype=float)
        self._distinct_drivers = len(set(self._driver_v.tolist())) == self._driver_v.size
        self._offsets = np.array([c.offset for c in self.couplings], dtype=float)
        selection = np.zeros((self.model_nv, self.nv))
        selection[self._kept_v, np.arange(self.nv)] = 1.0
        selection[self._coupled_v, self._driver_v] = self._ratios
        selection.setflags(write=False)
        self.selection: FloatArray = selection

    def model_configuration(self, q: FloatArray) -> FloatArray:
        """The model configuration ``S q_a + o`` (model nq,) of a controller configuration."""
        if self.identity:
            return q
        q_model = np.empty(self.model_nq)
        q_model[self._kept_q] = q
        q_model[self._coupled_q] = self._ratios * q[self._driver_q] + self._offsets
        return q_model

    def model_velocity(self, v: FloatArray) -> FloatArray:
        """The model velocity ``S v_a`` (model nv,) of a controller velocity."""
        if self.identity:
            return v
        v_model = np.empty(self.model_nv)
        v_model[self._kept_v] = v
        v_model[self._coupled_v] = self._ratios * v[self._driver_v]
        return v_model

    def reduce_configuration(self, q_model: FloatArray) -> FloatArray:
        """The controller's entries of a model configuration (the coupled joints dropped)."""
        return q_model if self.identity else q_model[self._kept_q]

    def reduce_velocity(self, v_model: FloatArray) -> FloatArray:
        """The controller's entries of a model velocity (the coupled joints dropped)."""
        return v_model if self.identity else v_model[self._kept_v]

    def model_columns(self, columns: IntArray) -> IntArray:
        """The model velocity index of each controller velocity index in ``columns``."""
        return columns if self.identity else self._kept_v[columns]

    def actuated_columns(self, J: FloatArray) -> FloatArray:
        """The chain rule ``J S``: a (k, model nv) Jacobian in the controller's columns.

        Returns ``J`` itself when there is no coupling.
        """
        if self.identity:
            return J
        if kernels.ENABLED and J.ndim == 2 and J.dtype == np.float64:
            transposed: FloatArray = kernels.coupled_columns(
                J, self._kept_v, self._coupled_v, self._driver_v, self._ratios
            )
            return transposed.T  # Fortran order, as numpy's J[:, kept]
        out = J[:, self._kept_v]
        if self._distinct_drivers:  # one coupled joint per driver: one vectorised update
            out[:, self._driver_v] += J[:, self._coupled_v] * self._ratios
            return out
        for coupled, driver, ratio in zip(self._coupled_v, self._driver_v, self._ratios):
            out[:, driver] += ratio * J[:, coupled]
        return out

    def position_limits(
        self, lower: FloatArray, upper: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Controller limits (nq,): each driver's own, intersected with its coupled joints'.

        ``lo_c <= ratio q_d + offset <= hi_c`` bounds ``q_d`` by ``(lo_c - offset) / ratio``
        and ``(hi_c - offset) / ratio`` (swapped for a negative ratio).

        Raises:
            InvalidInput: when a coupled joint's range does not meet its driver's.
        """
        lo = np.array(lower[self._kept_q], dtype=float)
        hi = np.array(upper[self._kept_q], dtype=float)
        for c, coupled, driver in zip(self.couplings, self._coupled_q, self._driver_q):
            a = (float(lower[coupled]) - c.offset) / c.ratio
            b = (float(upper[coupled]) - c.offset) / c.ratio
            lo[driver] = max(lo[driver], min(a, b))
            hi[driver] = min(hi[driver], max(a, b))
            if lo[driver] > hi[driver]:
                raise InvalidInput(
                    f"coupling {c.joint!r} <- {c.driver!r}: the coupled joint's range "
                    f"[{lower[coupled]}, {upper[coupled]}] leaves {c.driver!r} no range"
                )
        return lo, hi

    def velocity_limits(self, velocity: FloatArray) -> FloatArray:
        """Controller velocity limits (nv,): ``min(v_d, v_c / |ratio|)`` over coupled joints."""
        limits = np.array(velocity[self._kept_v], dtype=float)
        for coupled, driver, ratio in zip(self._coupled_v, self._driver_v, self._ratios):
            bound = float(velocity[coupled])
            if math.isfinite(bound) and bound > 0.0:  # <= 0: unspecified in the URDF
                limits[driver] = min(limits[driver], bound / abs(ratio))
        return limits
