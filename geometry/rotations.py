"""Rotation matrices and unit quaternions (numpy only), for single rotations at microsecond cost.

Quaternion order is named in each function: ``xyzw`` as ROS messages carry it, ``wxyz`` as MuJoCo
takes it.
"""

from __future__ import annotations

import numpy as np


def rot_z(angle_rad: float) -> np.ndarray:
    """3x3 rotation about +z by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_axis(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """3x3 rotation about ``axis`` (any length) by ``angle_rad`` (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1 - np.cos(angle_rad)) * k @ k


def quat_xyzw(R: np.ndarray) -> np.ndarray:
    """(x, y, z, w) unit quaternion of a rotation matrix: the largest of the trace and the diagonal picks
    the well-conditioned formula (Shepperd's method, as scipy's ``Rotation.from_matrix``, which costs
    milliseconds per call in scipy 1.17 against microseconds here)."""
    R = np.asarray(R, dtype=np.float64)
    decision = (R[0, 0], R[1, 1], R[2, 2], R[0, 0] + R[1, 1] + R[2, 2])
    choice = int(np.argmax(decision))
    q = np.empty(4)
    if choice != 3:
        i, j, k = choice, (choice + 1) % 3, (choice + 2) % 3
        q[i] = 1.0 - decision[3] + 2.0 * R[i, i]
        q[j] = R[j, i] + R[i, j]
        q[k] = R[k, i] + R[i, k]
        q[3] = R[k, j] - R[j, k]
    else:
        q[0] = R[2, 1] - R[1, 2]
        q[1] = R[0, 2] - R[2, 0]
        q[2] = R[1, 0] - R[0, 1]
        q[3] = 1.0 + decision[3]
    return q / np.linalg.norm(q)


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) unit quaternion of a rotation matrix (``quat_xyzw`` reordered)."""
    return np.roll(quat_xyzw(R), 1)


def matrix_from_quat_xyzw(q) -> np.ndarray:
    """Rotation matrix of an (x, y, z, w) quaternion (normalised first)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(np.asarray(q, dtype=np.float64))
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.array([[x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)],
                     [2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)],
                     [2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2]])


def fit_rigid(src: np.ndarray, dst: np.ndarray):
    """Least-squares proper rigid motion (Kabsch) taking point sets ``src`` to ``dst``.

    ``src`` (..., V, 3) stacks of point sets, ``dst`` (V, 3) or (..., V, 3) with the same V and
    corresponding rows.  Returns ``(R (..., 3, 3), t (..., 3), rmsd (...))`` with
    ``dst ~ src @ R.T + t`` and ``rmsd`` the root-mean-square residual (no reflections)."""
    src = np.asarray(src, float)
    dst = np.broadcast_to(np.asarray(dst, float), src.shape)
    cs, cd = src.mean(axis=-2, keepdims=True), dst.mean(axis=-2, keepdims=True)
    X, Y = src - cs, dst - cd
    U, _, Vt = np.linalg.svd(np.swapaxes(X, -1, -2) @ Y)
    V, Ut = np.swapaxes(Vt, -1, -2), np.swapaxes(U, -1, -2)
    d = np.sign(np.linalg.det(V @ Ut))
    D = np.zeros(U.shape)
    D[..., 0, 0] = D[..., 1, 1] = 1.0
    D[..., 2, 2] = np.where(d == 0, 1.0, d)
    R = V @ D @ Ut
    t = cd[..., 0, :] - np.einsum("...ij,...j->...i", R, cs[..., 0, :])
    res = X @ np.swapaxes(R, -1, -2) - Y
    return R, t, np.sqrt((res ** 2).sum(axis=-1).mean(axis=-1))
