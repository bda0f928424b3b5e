"""Rotation parametrizations: axis-angle (so(3) exp/log), 6D (Zhou et al. 2019), 9D via SVD, random.

Matrices act on column vectors; every function accepts a single rotation. Torch variants (for gradient-based
refinement and the detector) take batched inputs with a leading dimension.
"""

from __future__ import annotations

import numpy as np
import torch


def axis_angle_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vector (3,) (axis * angle, radians) -> (3, 3)."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    theta = float(np.linalg.norm(rotvec))
    if theta < 1e-12:
        return np.eye(3)
    k = rotvec / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * Kx @ Kx


def matrix_to_axis_angle(R: np.ndarray) -> np.ndarray:
    """so(3) log: rotation (3, 3) -> rotation vector (3,) (axis * angle, angle in [0, pi])."""
    R = np.asarray(R, dtype=np.float64)
    theta = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-6:
        return 0.5 * w
    if np.pi - theta < 1e-4:  # sin(theta) ~ 0: the axis is the eigenvector of R + I
        B = 0.5 * (R + np.eye(3))
        k = B[:, int(np.argmax(np.diag(B)))]
        return theta * k / np.linalg.norm(k)
    return theta / (2.0 * np.sin(theta)) * w


def interpolate_rotation(R0: np.ndarray, R1: np.ndarray, w: float) -> np.ndarray:
    """The rotation (3, 3) a fraction ``w`` of the way from ``R0`` to ``R1`` along the geodesic (slerp):
    ``R0 exp(w log(R0^T R1))``; w = 0 gives R0, w = 1 gives R1."""
    R0 = np.asarray(R0, dtype=np.float64)
    return R0 @ axis_angle_to_matrix(float(w) * matrix_to_axis_angle(R0.T @ np.asarray(R1, dtype=np.float64)))


def rotation_about_y(angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about +y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    """Geodesic angle in degrees between two rotations (3, 3)."""
    cos = (np.trace(R1 @ R2.T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius) to a (3, 3) matrix, via SVD with det correction (the 9D mapping)."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly distributed rotation (3, 3) from a unit quaternion."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def ray_rotation(direction: np.ndarray) -> np.ndarray:
    """The smallest rotation taking the camera's optical axis +z onto a viewing ray: (..., 3) -> (..., 3, 3).

    ``direction``: camera-frame vectors (any length, z > -|d|, e.g. an object's translation). Used for the
    allocentric rotation of a detected object, ``R_allo = ray_rotation(t).T @ R`` (Kundu et al. 2018): what a
    convolutional detector sees of an object depends on its rotation relative to the ray through it, not on
    where in the image it sits.
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    # Rodrigues with axis * sin = e_z x d = (-y, x, 0) and cos = z: R = I + [a]x + [a]x^2 / (1 + cos).
    k = 1.0 / np.maximum(1.0 + z, 1e-12)
    R = np.empty(d.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1.0 - k * x * x
    R[..., 0, 1] = -k * x * y
    R[..., 0, 2] = x
    R[..., 1, 0] = -k * x * y
    R[..., 1, 1] = 1.0 - k * y * y
    R[..., 1, 2] = y
    R[..., 2, 0] = -x
    R[..., 2, 1] = -y
    R[..., 2, 2] = z
    return R


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """World-from-camera rotation (3, 3) of an OpenCV camera at ``eye`` looking at ``target``.

    Columns are the camera axes in world coordinates: x right, y down, z forward; ``up`` is the world up.
    """
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def sixd_to_matrix_torch(d6: torch.Tensor) -> torch.Tensor:
    """6D representation (..., 6) -> rotation (..., 3, 3) by Gram-Schmidt; the 6 numbers are the first two columns."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_sixd_torch(R: torch.Tensor) -> torch.Tensor:
    """Rotation (..., 3, 3) -> 6D (..., 6): its first two columns, concatenated."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def axis_angle_to_matrix_torch(rotvec: torch.Tensor) -> torch.Tensor:
    """so(3) exponential, differentiable at 0: rotation vectors (..., 3) -> (..., 3, 3)."""
    theta2 = (rotvec * rotvec).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    theta = torch.sqrt(theta2 + 1e-12)
    x, y, z = rotvec.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*rotvec.shape[:-1], 3, 3)
    small = theta2 < 1e-8
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / (theta2 + 1e-12))
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand_as(K)
    return eye + a * K + b * (K @ K)


def svd_to_so3_torch(m9: torch.Tensor) -> torch.Tensor:
    """9D representation (..., 9) or (..., 3, 3) -> nearest rotation (..., 3, 3) by SVD (Levinson et al. 2020)."""
    M = m9.reshape(*m9.shape[: -1 if m9.shape[-1] == 9 else -2], 3, 3)
    U, _, Vh = torch.linalg.svd(M)
    det = torch.det(U @ Vh)
    D = torch.diag_embed(torch.stack([torch.ones_like(det), torch.ones_like(det), det], dim=-1))
    return U @ D @ Vh
