"""The one rotation module of genhoi: 6D <-> matrix <-> quaternion <-> axis-angle.

Every function is batched over leading dimensions, differentiable, and accepts
either torch tensors or numpy arrays (numpy in -> numpy out).

Conventions (reference.md §3):
* Rotation matrices act on column vectors: ``v_world = R @ v_local``.
* The 6D representation (Zhou et al. 2019) is the first two *columns* of the
  matrix, stored as ``R[..., :, :2]`` flattened row-major:
  ``[r00, r01, r10, r11, r20, r21]``.
* Quaternions inside genhoi and in ROS messages are ``x, y, z, w`` (scalar last).
  MuJoCo uses ``w, x, y, z``; :func:`quat_xyzw_to_wxyz` / :func:`quat_wxyz_to_xyzw`
  are the only place that conversion happens.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

_EPS = 1e-8  # guards divisions by vector norms


def _numpy_compatible(fn):
    """Run ``fn`` on torch tensors; convert numpy inputs to torch and back."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        is_numpy = any(isinstance(a, np.ndarray) for a in args)
        if not is_numpy:
            return fn(*args, **kwargs)
        dtype = next(a.dtype for a in args if isinstance(a, np.ndarray))
        torch_args = [torch.as_tensor(np.asarray(a, dtype=np.float64)) if isinstance(a, np.ndarray) else a
                      for a in args]
        out = fn(*torch_args, **kwargs)
        return out.detach().cpu().numpy().astype(dtype if dtype.kind == "f" else np.float64)

    return wrapper


@_numpy_compatible
def rot6d_to_matrix(rot6d):
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt on the two stored columns."""
    if rot6d.shape[-1] != 6:
        raise ValueError(f"rot6d must have last dimension 6, got shape {tuple(rot6d.shape)}")
    cols = rot6d.reshape(*rot6d.shape[:-1], 3, 2)
    a1, a2 = cols[..., 0], cols[..., 1]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    a2_orth = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2_orth / a2_orth.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


@_numpy_compatible
def matrix_to_rot6d(matrix):
    """(..., 3, 3) -> (..., 6): the first two columns, row-major."""
    _check_matrix(matrix)
    return matrix[..., :, :2].reshape(*matrix.shape[:-2], 6)


@_numpy_compatible
def axis_angle_to_matrix(axis_angle):
    """(..., 3) rotation vectors (radians) -> (..., 3, 3), Rodrigues' formula."""
    if axis_angle.shape[-1] != 3:
        raise ValueError(f"axis_angle must have last dimension 3, got shape {tuple(axis_angle.shape)}")
    angle = axis_angle.norm(dim=-1, keepdim=True)
    # Taylor expansions keep the gradient finite at angle 0.
    small = angle < 1e-4
    safe_angle = torch.where(small, torch.ones_like(angle), angle)
    sin_over = torch.where(small, 1.0 - angle**2 / 6.0, torch.sin(safe_angle) / safe_angle)
    one_minus_cos_over = torch.where(small, 0.5 - angle**2 / 24.0, (1.0 - torch.cos(safe_angle)) / safe_angle**2)
    k = _skew(axis_angle)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device).expand(k.shape)
    return eye + sin_over[..., None] * k + one_minus_cos_over[..., None] * (k @ k)


@_numpy_compatible
def matrix_to_axis_angle(matrix):
    """(..., 3, 3) -> (..., 3) rotation vectors, via the quaternion (stable near pi)."""
    quat = matrix_to_quat_xyzw(matrix)
    xyz, w = quat[..., :3], quat[..., 3:]
    # Canonical hemisphere w >= 0 gives angles in [0, pi].
    sign = torch.where(w < 0, -torch.ones_like(w), torch.ones_like(w))
    xyz, w = xyz * sign, w * sign
    sin_half = xyz.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(sin_half, w)
    small = sin_half < 1e-6
    scale = torch.where(small, 2.0 / w.clamp_min(_EPS), angle / sin_half.clamp_min(_EPS))
    return xyz * scale


@_numpy_compatible
def quat_xyzw_to_matrix(quat):
    """(..., 4) quaternions x,y,z,w (any norm > 0) -> (..., 3, 3)."""
    if quat.shape[-1] != 4:
        raise ValueError(f"quaternion must have last dimension 4 (x, y, z, w), got shape {tuple(quat.shape)}")
    q = quat / quat.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    x, y, z, w = q.unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ]
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


@_numpy_compatible
def matrix_to_quat_xyzw(matrix):
    """(..., 3, 3) -> (..., 4) unit quaternions x,y,z,w with w >= 0.

    Shepperd's method: pick the largest of the four candidate denominators so the
    division is always well conditioned.
    """
    _check_matrix(matrix)
    m = matrix
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    candidates = torch.stack([
        1 + m00 - m11 - m22,  # 4x^2
        1 - m00 + m11 - m22,  # 4y^2
        1 - m00 - m11 + m22,  # 4z^2
        1 + m00 + m11 + m22,  # 4w^2
    ], dim=-1)
    best = candidates.argmax(dim=-1, keepdim=True)
    roots = 0.5 * torch.sqrt(candidates.clamp_min(_EPS))
    # Each row: the quaternion computed when that component is the largest.
    qx_big = torch.stack([roots[..., 0], (m[..., 0, 1] + m[..., 1, 0]) / (4 * roots[..., 0]),
                          (m[..., 0, 2] + m[..., 2, 0]) / (4 * roots[..., 0]),
                          (m[..., 2, 1] - m[..., 1, 2]) / (4 * roots[..., 0])], dim=-1)
    qy_big = torch.stack([(m[..., 0, 1] + m[..., 1, 0]) / (4 * roots[..., 1]), roots[..., 1],
                          (m[..., 1, 2] + m[..., 2, 1]) / (4 * roots[..., 1]),
                          (m[..., 0, 2] - m[..., 2, 0]) / (4 * roots[..., 1])], dim=-1)
    qz_big = torch.stack([(m[..., 0, 2] + m[..., 2, 0]) / (4 * roots[..., 2]),
                          (m[..., 1, 2] + m[..., 2, 1]) / (4 * roots[..., 2]), roots[..., 2],
                          (m[..., 1, 0] - m[..., 0, 1]) / (4 * roots[..., 2])], dim=-1)
    qw_big = torch.stack([(m[..., 2, 1] - m[..., 1, 2]) / (4 * roots[..., 3]),
                          (m[..., 0, 2] - m[..., 2, 0]) / (4 * roots[..., 3]),
                          (m[..., 1, 0] - m[..., 0, 1]) / (4 * roots[..., 3]), roots[..., 3]], dim=-1)
    all_q = torch.stack([qx_big, qy_big, qz_big, qw_big], dim=-2)
    quat = torch.gather(all_q, -2, best[..., None].expand(*best.shape[:-1], 1, 4)).squeeze(-2)
    quat = quat / quat.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    return torch.where(quat[..., 3:] < 0, -quat, quat)


def quat_xyzw_to_wxyz(quat):
    """ROS/genhoi order -> MuJoCo order. The single place this reordering happens."""
    return quat[..., [3, 0, 1, 2]]


def quat_wxyz_to_xyzw(quat):
    """MuJoCo order -> ROS/genhoi order."""
    return quat[..., [1, 2, 3, 0]]


@_numpy_compatible
def rotation_angle(rot_a, rot_b):
    """Geodesic angle (radians) between two batches of rotation matrices."""
    rel = rot_a @ rot_b.transpose(-1, -2)
    cos = ((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0).clamp(-1.0, 1.0)
    return torch.acos(cos)


@_numpy_compatible
def slerp_matrix(rot_a, rot_b, weight):
    """Spherical interpolation R(w) = R_a exp(w log(R_a^T R_b)); ``weight`` broadcasts over (...)."""
    rel = matrix_to_axis_angle(rot_a.transpose(-1, -2) @ rot_b)
    weight = torch.as_tensor(weight, dtype=rel.dtype, device=rel.device)
    return rot_a @ axis_angle_to_matrix(rel * weight[..., None])


def nearest_rotation(matrix: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> the nearest proper rotations (Frobenius norm; SVD polar factor with det +1).

    Used to average rotations (project the mean matrix) and to re-orthonormalise drifted ones.
    """
    u, _, vt = np.linalg.svd(np.asarray(matrix, np.float64))
    u[..., :, 2] *= np.where(np.linalg.det(u @ vt) < 0.0, -1.0, 1.0)[..., None]  # det +1: flip the last axis
    return u @ vt


_AXES = np.eye(3)
_GIMBAL_EPS = 1e-9  # |cos(ry)| below this counts as gimbal lock


def matrix_to_euler_xyz(matrix: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) intrinsic XYZ angles (rx, ry, rz), radians.

    ``R = Rx(rx) Ry(ry) Rz(rz)``; then ``R[0, 2] = sin(ry)``,
    ``R[1, 2] = -sin(rx) cos(ry)``, ``R[2, 2] = cos(rx) cos(ry)``,
    ``R[0, 1] = -cos(ry) sin(rz)``, ``R[0, 0] = cos(ry) cos(rz)``. ``ry`` uses
    ``atan2(R02, hypot(R00, R01))`` rather than ``asin`` so it stays accurate near
    +-90 degrees.
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have trailing shape (3, 3), got {m.shape}")
    cos_ry = np.hypot(m[..., 0, 0], m[..., 0, 1])
    ry = np.arctan2(m[..., 0, 2], cos_ry)
    rx = np.arctan2(-m[..., 1, 2], m[..., 2, 2])
    rz = np.arctan2(-m[..., 0, 1], m[..., 0, 0])
    locked = cos_ry < _GIMBAL_EPS
    if np.any(locked):
        # ry = +-90 deg: only rx + -rz is defined; put it all in rx (rz = 0), where
        # R = [[0, 0, s], [s sa, ca, 0], [-s ca, sa, 0]] with s = sin(ry).
        rx = np.where(locked, np.arctan2(m[..., 2, 1], m[..., 1, 1]), rx)
        rz = np.where(locked, 0.0, rz)
    return np.stack([rx, ry, rz], axis=-1)


def euler_xyz_to_matrix(angles: np.ndarray) -> np.ndarray:
    """(..., 3) intrinsic XYZ angles -> (..., 3, 3), ``Rx(rx) @ Ry(ry) @ Rz(rz)``."""
    a = np.asarray(angles, dtype=np.float64)
    if a.shape[-1] != 3:
        raise ValueError(f"Euler angles must have last dimension 3, got {a.shape}")
    result = None
    for k in range(3):
        axis = np.broadcast_to(_AXES[k], a.shape)
        rot = axis_angle_to_matrix(np.ascontiguousarray(axis * a[..., k:k + 1]))
        result = rot if result is None else result @ rot
    return result


def _skew(v):
    zero = torch.zeros_like(v[..., 0])
    x, y, z = v.unbind(-1)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*v.shape[:-1], 3, 3)


def _check_matrix(matrix):
    if matrix.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have trailing shape (3, 3), got {tuple(matrix.shape)}")
