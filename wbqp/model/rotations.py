"""Small rotation helpers: skew matrices, XYZ Euler angles and their velocity map ``H``."""

from __future__ import annotations

import math

import numpy as np

from .._validate import FloatArray


def skew(a: FloatArray) -> FloatArray:
    """Skew-symmetric matrix ``S(a)`` with ``S(a) b = a x b``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def rot_x(angle: float) -> FloatArray:
    """Rotation about x by ``angle`` (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> FloatArray:
    """Rotation about y by ``angle`` (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> FloatArray:
    """Rotation about z by ``angle`` (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_xyz(theta: FloatArray) -> FloatArray:
    """``R(theta) = Rx(theta1) Ry(theta2) Rz(theta3)`` (the ball-and-socket pair of eq. 6)."""
    return rot_x(theta[0]) @ rot_y(theta[1]) @ rot_z(theta[2])


def euler_xyz_rate_matrix(theta: FloatArray) -> FloatArray:
    """``H(theta) = [e_x, Rx e_y, Rx Ry e_z]``: ``omega = H(theta) thetadot`` (eq. 6).

    ``omega`` is the angular velocity of ``R(theta)`` expressed in the frame ``R`` is relative
    to; ``det H = cos(theta2)``.
    """
    Rx = rot_x(theta[0])
    return np.column_stack([[1.0, 0.0, 0.0], Rx[:, 1], (Rx @ rot_y(theta[1]))[:, 2]])


def euler_xyz_from_matrix(R: FloatArray, near: FloatArray | None = None) -> FloatArray:
    """XYZ Euler angles of ``R``; of the two solutions, the one nearest ``near`` if given.

    Near the singularity ``theta2 = +-pi/2`` the split between ``theta1`` and ``theta3`` is
    arbitrary; ``theta3`` is then kept at its ``near`` value (0 without a hint).
    """
    sin_b = float(np.clip(R[0, 2], -1.0, 1.0))
    cos_b = math.hypot(R[1, 2], R[2, 2])
    if cos_b < 1e-9:
        c = 0.0 if near is None else float(near[2])
        b = math.copysign(math.pi / 2, sin_b)
        # R = Rx(a) Ry(+-pi/2) Rz(c): R[1, 0], R[1, 1] are sin, cos of a + c (or c - a)
        s = math.atan2(R[1, 0], R[1, 1])
        a = s - c if sin_b > 0 else c - s
        return np.array([a, b, c])
    first = np.array(
        [math.atan2(-R[1, 2], R[2, 2]), math.atan2(sin_b, cos_b), math.atan2(-R[0, 1], R[0, 0])]
    )
    if near is None:
        return first
    second = np.array([first[0] + math.pi, math.pi - first[1], first[2] + math.pi])
    candidates = [_unwrap_near(first, near), _unwrap_near(second, near)]
    return min(candidates, key=lambda c: float(np.linalg.norm(c - near)))


def _unwrap_near(angles: FloatArray, near: FloatArray) -> FloatArray:
    return near + (angles - near + math.pi) % (2 * math.pi) - math.pi


def log3(R: FloatArray) -> FloatArray:
    """Rotation vector (axis times angle) of ``R``, angle in ``[0, pi]``."""
    cos_angle = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cos_angle)
    vee = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * vee
    if math.pi - angle < 1e-6:  # near pi: the axis from the symmetric part
        B = (R + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(B)))
        axis = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
        return angle * axis
    return angle / (2.0 * math.sin(angle)) * vee
