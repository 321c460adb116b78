"""Small rotation helpers: skew matrices, XYZ Euler angles and their velocity map ``H``."""

from __future__ import annotations

import math

import numpy as np

from .._validate import FloatArray


def skew(a: FloatArray) -> FloatArray:
    """Skew-symmetric matrix ``S(a)`` with ``S(a) b = a x b``."""
    x, y, z = (float(v) for v in a)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def shift_to_point(J: FloatArray, lever: FloatArray) -> None:
    """Move a twist Jacobian ``[J_v; J_w]`` (6, n) to the point ``lever`` away (in place).

    ``v_P = v_F + omega x lever``: ``J_v -= S(lever) J_w`` (``lever`` in the world frame).
    """
    J[:3] -= skew(lever) @ J[3:]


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
    t1, t2, t3 = (float(t) for t in theta)
    c1, s1, c2, s2 = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2)
    c3, s3 = math.cos(t3), math.sin(t3)
    return np.array(  # the product written out
        [
            [c2 * c3, -c2 * s3, s2],
            [s1 * s2 * c3 + c1 * s3, c1 * c3 - s1 * s2 * s3, -s1 * c2],
            [s1 * s3 - c1 * s2 * c3, c1 * s2 * s3 + s1 * c3, c1 * c2],
        ]
    )


def euler_xyz_rate_matrix(theta: FloatArray) -> FloatArray:
    """``H(theta) = [e_x, Rx e_y, Rx Ry e_z]``: ``omega = H(theta) thetadot`` (eq. 6).

    ``omega`` is the angular velocity of ``R(theta)`` expressed in the frame ``R`` is relative
    to; ``det H = cos(theta2)``.
    """
    c1, s1 = math.cos(float(theta[0])), math.sin(float(theta[0]))
    c2, s2 = math.cos(float(theta[1])), math.sin(float(theta[1]))
    return np.array([[1.0, 0.0, s2], [0.0, c1, -s1 * c2], [0.0, s1, c1 * c2]])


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
    return np.array(_log3_list(R))


def exp3(w: FloatArray) -> FloatArray:
    """Rotation matrix of a rotation vector ``w`` (Rodrigues), the inverse of :func:`log3`."""
    w = np.asarray(w, dtype=float)
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3) + skew(w)
    K = skew(w / angle)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _log3_list(R: FloatArray) -> list[float]:
    """:func:`log3` as a list of floats (internal)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    cos_angle = min(max((r00 + r11 + r22 - 1.0) / 2.0, -1.0), 1.0)
    angle = math.acos(cos_angle)
    v0, v1, v2 = r21 - r12, r02 - r20, r10 - r01
    if angle < 1e-6:
        return [0.5 * v0, 0.5 * v1, 0.5 * v2]
    if math.pi - angle < 1e-6:  # near pi: the axis from the symmetric part
        B = (np.asarray(R, dtype=float) + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(B)))
        axis = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
        return (angle * axis).tolist()
    scale = angle / (2.0 * math.sin(angle))
    return [scale * v0, scale * v1, scale * v2]


def quaternion_from_matrix(R: FloatArray) -> FloatArray:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix, ``w >= 0``."""
    trace = float(np.trace(R))
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = np.array(
            [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
        )
    else:
        k = int(np.argmax(np.diag(R)))
        i, j = (k + 1) % 3, (k + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[k, k] - R[i, i] - R[j, j], 1e-300))
        q = np.zeros(4)
        q[k] = 0.25 * s
        q[i] = (R[i, k] + R[k, i]) / s
        q[j] = (R[j, k] + R[k, j]) / s
        q[3] = (R[j, i] - R[i, j]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quaternion(q: FloatArray) -> FloatArray:
    """Rotation matrix of a quaternion ``(x, y, z, w)`` (normalised first)."""
    x, y, z, w = (np.asarray(q, dtype=float) / np.linalg.norm(q)).tolist()  # floats: faster
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
