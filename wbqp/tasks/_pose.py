"""Shared pieces of the frame tasks: pose targets, row masks, the pose error and its Jacobian.

The pose error of a frame ``(R, p)`` to a target ``(R_t, p_t)`` lives in ``R^3 x so(3)``
(position and orientation separately, not ``log6``, so that a row mask keeps a meaning):

- ``"world"`` axes (the reference frame's axes): ``e = [p_t - p; log3(R_t R^T)]``;
- ``"local"`` axes (the moving frame's own axes): ``e = [R^T (p_t - p); log3(R^T R_t)]``.

With ``[v; omega]`` the velocity of the frame origin and its angular velocity, both in the
reference axes, the exact derivative at a fixed target is ``edot = -J [v; omega]``:

- world: ``J = [[I, 0], [0, Jr^-1(e_R)]]`` where ``Jr^-1 = pinocchio.Jlog3(R_t R^T)``,
  because ``d/dt (R_t R^T) = (R_t R^T) [-omega]_x`` (a right perturbation);
- local: ``J = [[R^T, -R^T [p_t - p]_x], [0, Jl^-1(e_R) R^T]]`` with
  ``Jl^-1(e_R) = Jr^-1(e_R)^T = pinocchio.Jlog3(R^T R_t)^T``, because
  ``d/dt (R^T R_t) = [-R^T omega]_x (R^T R_t)`` (a left perturbation) and the position
  error's axes turn with the frame.

Both are exact at any error (not only near the target), so the closed loop ``J qdot = K e``
makes every kept row decay as ``exp(-K t)``.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from .._validate import FloatArray, as_matrix, as_vector
from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.rotations import log3, skew
from ..model.state import SystemState
from .base import Task, TaskRows

IntArray = np.ndarray[Any, np.dtype[np.intp]]

POSE_ROW_NAMES = ("x", "y", "z", "rx", "ry", "rz")
"""The six rows of a pose error, in order: position then rotation vector."""

_ROTATION_TOLERANCE = 1e-6


def as_pose(name: str, target: Any) -> tuple[FloatArray, FloatArray]:
    """A target pose as a read-only ``(R (3, 3), p (3,))``.

    Args:
        name: Argument name for messages.
        target: A ``pinocchio.SE3`` or a pair ``(R, p)`` (rotation matrix, position in m).

    Raises:
        InvalidInput: if ``target`` is neither, has the wrong shapes, a non-finite entry, or
            ``R`` is not a rotation (``|R^T R - I| > 1e-6`` or ``det R <= 0``).
    """
    if isinstance(target, pin.SE3):
        R = np.array(target.rotation, dtype=float)
        p = np.array(target.translation, dtype=float)
    elif isinstance(target, (tuple, list)) and len(target) == 2:
        R = np.array(as_matrix(f"{name} rotation", target[0], (3, 3)))
        p = np.array(as_vector(f"{name} position", target[1], 3))
    else:
        raise InvalidInput(
            f"{name} must be a pinocchio.SE3 or a pair (R, p), got {type(target).__name__}"
        )
    if not (np.isfinite(R).all() and np.isfinite(p).all()):
        raise InvalidInput(f"{name} has a non-finite entry")
    orthogonality = float(np.abs(R.T @ R - np.eye(3)).max())
    determinant = float(np.linalg.det(R))
    if orthogonality > _ROTATION_TOLERANCE or determinant <= 0.0:
        raise InvalidInput(
            f"{name} rotation is not a rotation matrix: max |R^T R - I| = {orthogonality:.2e}, "
            f"det R = {determinant:.6f}"
        )
    R.setflags(write=False)
    p.setflags(write=False)
    return R, p


def as_mask(name: str, mask: Sequence[Any] | Any, names: Sequence[str]) -> IntArray:
    """The kept row indices of a per-row mask (booleans, or 0/1), read-only.

    Args:
        name: Argument name for messages.
        mask: One flag per row.
        names: The row names (their count is the mask's length).

    Raises:
        InvalidInput: on a wrong length, a flag that is not a boolean or 0/1, or a mask that
            keeps no row.
    """
    try:
        array = np.asarray(mask)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be {len(names)} booleans, got {mask!r}") from exc
    if array.shape != (len(names),):
        raise InvalidInput(
            f"{name} must have {len(names)} entries, one per row {list(names)}, "
            f"got shape {array.shape}"
        )
    if array.dtype != np.bool_:
        if array.dtype.kind not in "iuf" or not np.isin(array, (0, 1)).all():
            raise InvalidInput(f"{name} entries must be booleans (or 0/1), got {mask!r}")
        array = array.astype(bool)
    kept = np.flatnonzero(array).astype(np.intp)
    if kept.size == 0:
        raise InvalidInput(f"{name} keeps no row: at least one of {list(names)} must be true")
    kept.setflags(write=False)
    return kept


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """``value`` if it is one of ``choices``.

    Raises:
        InvalidInput: naming the value and the choices otherwise.
    """
    if not isinstance(value, str) or value not in choices:
        raise InvalidInput(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return value


def check_frame_name(name: str, value: Any) -> str:
    """A frame name argument (checked against a robot only when the task is evaluated).

    Raises:
        InvalidInput: if ``value`` is not a non-empty string.
    """
    if not isinstance(value, str) or not value:
        raise InvalidInput(f"{name} must be a frame name (a non-empty string), got {value!r}")
    return value


def pose_error_and_jacobian(
    R: FloatArray,
    p: FloatArray,
    jacobian: FloatArray,
    target_rotation: FloatArray,
    target_position: FloatArray,
    local: bool,
) -> tuple[FloatArray, FloatArray]:
    """The six-row pose error ``e`` and its Jacobian ``J`` (``edot = -J qdot``), see the module.

    Args:
        R: Orientation of the frame (3, 3) in the reference axes.
        p: Position of its origin (3,) in the reference axes (m).
        jacobian: ``[v; omega]`` Jacobian (6, nv) of the frame, in the reference axes.
        target_rotation: ``R_t`` (3, 3).
        target_position: ``p_t`` (3,) (m).
        local: Express the error in the frame's own axes instead of the reference axes.

    Returns:
        ``(e (6,), J (6, nv))``.
    """
    J_linear, J_angular = jacobian[:3], jacobian[3:]
    offset = target_position - p
    error = np.empty(6)
    J = np.empty((6, jacobian.shape[1]))
    if local:
        rotation_error = R.T @ target_rotation
        error[:3] = R.T @ offset
        J[:3] = R.T @ (J_linear - skew(offset) @ J_angular)
        J[3:] = np.asarray(pin.Jlog3(rotation_error)).T @ (R.T @ J_angular)
    else:
        rotation_error = target_rotation @ R.T
        error[:3] = offset
        J[:3] = J_linear
        J[3:] = np.asarray(pin.Jlog3(rotation_error)) @ J_angular
    error[3:] = log3(rotation_error)
    return error, J


def pad_columns(rows: FloatArray, n: int) -> FloatArray:
    """Joint-column rows (k, nv) widened to the ``q~`` columns (k, n) with zeros on ``eta``."""
    J = np.zeros((rows.shape[0], n))
    J[:, : rows.shape[1]] = rows
    return J


class PoseTask(Task):
    """Common part of :class:`FrameTask` and :class:`RelativeFrameTask`: target, mask, axes.

    Subclasses give :meth:`_kinematics`, the pose ``(R, p)`` of the moving frame and its
    ``[v; omega]`` Jacobian (6, nv), all in the reference axes (the world, or a root frame).

    Args:
        name: Name in the stack.
        target: Target pose (``pinocchio.SE3`` or ``(R, p)``) in the reference frame, or
            None (set it later with :meth:`set_target`).
        gain: ``K`` (1/s).
        mask: Six flags, one per error row ``[x, y, z, rx, ry, rz]``: the kept rows.
        axes: ``reference`` (the reference frame's axes) or ``"local"`` (the frame's own).
        reference: The name of the reference axes in ``axes`` (``"world"`` or ``"root"``).
    """

    def __init__(
        self,
        name: str,
        target: Any,
        gain: float,
        mask: Sequence[Any],
        axes: str,
        reference: str,
    ):
        super().__init__(name, gain)
        self.axes = check_choice(f"{name}.axes", axes, (reference, "local"))
        self.rows = as_mask(f"{name}.mask", mask, POSE_ROW_NAMES)
        self.mask = tuple(bool(r in self.rows) for r in range(6))
        self._target: tuple[FloatArray, FloatArray] | None = None
        if target is not None:
            self.set_target(target)

    # -- target -------------------------------------------------------------------------------

    @property
    def target(self) -> pin.SE3 | None:
        """The target pose in the reference frame (a copy), or None before one is set."""
        if self._target is None:
            return None
        return pin.SE3(self._target[0].copy(), self._target[1].copy())

    def set_target(self, target: Any) -> None:
        """Set the target pose: a ``pinocchio.SE3`` or ``(R, p)`` in the reference frame.

        Raises:
            InvalidInput: if it is not a pose (see :func:`as_pose`).
        """
        self._target = as_pose(f"{self.name}.target", target)

    def _require_target(self) -> tuple[FloatArray, FloatArray]:
        if self._target is None:
            raise InvalidInput(f"{self.name} has no target: call set_target() first")
        return self._target

    # -- kinematics ---------------------------------------------------------------------------

    @abstractmethod
    def _kinematics(
        self, grasp: Grasp, state: SystemState
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(R, p, J)`` of the moving frame in the reference axes; ``J`` is ``[v; omega]``."""

    def pose(self, grasp: Grasp, state: SystemState) -> tuple[FloatArray, FloatArray]:
        """Current pose ``(R, p)`` of the frame in the reference frame (copies)."""
        R, p, _ = self._kinematics(grasp, state)
        return np.array(R), np.array(p)

    def position(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Position (3,) of the frame origin in the reference axes (m)."""
        return np.array(self._kinematics(grasp, state)[1])

    def position_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``dp/dq~`` (3, n) of :meth:`position` (zero on the contact variables)."""
        return pad_columns(self._kinematics(grasp, state)[2][:3], grasp.n)

    def _error_and_jacobian(
        self, grasp: Grasp, state: SystemState
    ) -> tuple[FloatArray, FloatArray]:
        R_t, p_t = self._require_target()
        R, p, J6 = self._kinematics(grasp, state)
        error, J = pose_error_and_jacobian(R, p, J6, R_t, p_t, self.axes == "local")
        return error[self.rows], pad_columns(J[self.rows], grasp.n)

    # -- task contract ------------------------------------------------------------------------

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Pose error ``e`` (kept rows; the formulas are in the class docstring)."""
        return self._error_and_jacobian(grasp, state)[0]

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Exact ``J`` (kept rows, n columns) with ``edot = -J q~dot`` at a fixed target."""
        return self._error_and_jacobian(grasp, state)[1]

    def compute_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """``J q~dot = K e`` (one kinematics pass for both)."""
        error, J = self._error_and_jacobian(grasp, state)
        extra = self.feedforward(grasp, state)
        target = self.gain * error if extra is None else self.gain * error + extra
        return TaskRows(J, target, target)
