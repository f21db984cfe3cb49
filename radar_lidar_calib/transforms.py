"""Rigid transforms as 4 x 4 matrices (REP 103 frames; ``T_a_b`` maps points of frame b into a).

Mountings and poses are written as ``[x, y, z, roll, pitch, yaw]`` (m, rad), with
``R = Rz(yaw) Ry(pitch) Rx(roll)``, as ROS ``static_transform_publisher`` and URDF do.
Quaternions are ``[x, y, z, w]`` (ROS order). Every function takes stacks ``(..., 4, 4)``.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .linalg import matmul


def matrix(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` from rotation matrices ``(..., 3, 3)`` and translations ``(..., 3)``."""
    rotation, translation = np.asarray(rotation, float), np.asarray(translation, float)
    out = np.zeros(np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1]) + (4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def matrix_from_xyzrpy(v) -> np.ndarray:
    """``T`` from ``[x, y, z, roll, pitch, yaw]`` (m, rad), shape ``(..., 6)`` -> ``(..., 4, 4)``."""
    v = np.asarray(v, float)
    rot = Rotation.from_euler("ZYX", v.reshape(-1, 6)[:, [5, 4, 3]]).as_matrix()
    return matrix(rot.reshape(v.shape[:-1] + (3, 3)), v[..., :3])


def xyzrpy_from_matrix(T: np.ndarray) -> np.ndarray:
    """``[x, y, z, roll, pitch, yaw]`` of ``T`` (``(..., 4, 4)`` -> ``(..., 6)``)."""
    T = np.asarray(T, float)
    ypr = Rotation.from_matrix(T[..., :3, :3].reshape(-1, 3, 3)).as_euler("ZYX")
    return np.concatenate([T[..., :3, 3], ypr[:, ::-1].reshape(T.shape[:-2] + (3,))], axis=-1)


def matrix_from_quaternion(q, translation) -> np.ndarray:
    """``T`` from quaternions ``[x, y, z, w]`` ``(..., 4)`` and translations ``(..., 3)``."""
    q = np.asarray(q, float)
    rot = Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))
    return matrix(rot, translation)


def quaternion(T: np.ndarray) -> np.ndarray:
    """Quaternion ``[x, y, z, w]`` (w >= 0) of the rotation of ``T`` (``(..., 4, 4)`` -> ``(..., 4)``)."""
    T = np.asarray(T, float)
    q = Rotation.from_matrix(T[..., :3, :3].reshape(-1, 3, 3)).as_quat()
    q = np.where(q[:, 3:] < 0, -q, q)
    return q.reshape(T.shape[:-2] + (4,))


def inverse(T: np.ndarray) -> np.ndarray:
    """``T^-1`` of rigid transforms ``(..., 4, 4)``."""
    T = np.asarray(T, float)
    rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return matrix(rt, -np.einsum("...ij,...j->...i", rt, T[..., :3, 3]))


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``T * p`` for points ``(..., 3)``; ``T`` is one ``(4, 4)`` or one per point ``(..., 4, 4)``."""
    T = np.asarray(T, float)
    return np.einsum("...ij,...j->...i", T[..., :3, :3], points) + T[..., :3, 3]


def planar(T: np.ndarray) -> np.ndarray:
    """``[x, y, yaw]`` of ``T`` projected to the plane: yaw of the rotated x axis, in (-pi, pi]."""
    T = np.asarray(T, float)
    return np.stack([T[..., 0, 3], T[..., 1, 3], np.arctan2(T[..., 1, 0], T[..., 0, 0])], axis=-1)


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (rad) of rotation matrices ``(..., 3, 3)``."""
    R = np.asarray(R, float)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


# --------------------------------------------------------------------------- SE(3) exp / log

def hat(w: np.ndarray) -> np.ndarray:
    """Skew matrices ``(..., 3, 3)`` of vectors ``(..., 3)``: ``hat(w) @ v = w x v``."""
    w = np.asarray(w, float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def _v_coefficients(theta: np.ndarray):
    """(1 - cos t) / t^2 and (t - sin t) / t^3, with their series near 0."""
    small = theta < 1e-4
    t2 = np.where(small, 1.0, theta ** 2)
    a = np.where(small, 0.5 - theta ** 2 / 24.0, (1 - np.cos(theta)) / t2)
    b = np.where(small, 1.0 / 6.0 - theta ** 2 / 120.0, (theta - np.sin(theta)) / (t2 * np.where(small, 1.0, theta)))
    return a, b


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """``exp`` of twists ``xi`` ``(..., 6)`` = [rho (translation part), phi (rotation vector)] -> ``(..., 4, 4)``."""
    xi = np.asarray(xi, float)
    rho, phi = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(phi, axis=-1)
    rot = Rotation.from_rotvec(phi.reshape(-1, 3)).as_matrix().reshape(phi.shape[:-1] + (3, 3))
    a, b = _v_coefficients(theta)
    W = hat(phi)
    V = np.eye(3) + a[..., None, None] * W + b[..., None, None] * matmul(W, W)
    return matrix(rot, np.einsum("...ij,...j->...i", V, rho))


def se3_log(T: np.ndarray) -> np.ndarray:
    """``log`` of rigid transforms ``(..., 4, 4)`` -> twists ``(..., 6)`` = [rho, phi] (inverse of :func:`se3_exp`)."""
    T = np.asarray(T, float)
    phi = rotation_log(T[..., :3, :3])
    theta = np.linalg.norm(phi, axis=-1)
    W = hat(phi)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    c = np.where(small, 1.0 / 12.0 + theta ** 2 / 720.0,
                 (1 - t * np.sin(t) / (2 * np.where(small, 1.0, 1 - np.cos(t)))) / t ** 2)
    V_inv = np.eye(3) - 0.5 * W + c[..., None, None] * matmul(W, W)
    return np.concatenate([np.einsum("...ij,...j->...i", V_inv, T[..., :3, 3]), phi], axis=-1)


def matrix_from_planar(x: float, y: float, yaw: float) -> np.ndarray:
    """The 4 x 4 of a planar transform (z, roll and pitch zero): ``p' = R(yaw) p + [x, y, 0]``."""
    return matrix_from_xyzrpy([x, y, 0.0, 0.0, 0.0, yaw])
