"""Rigid transforms as homogeneous ``(*, 4, 4)`` matrices named by their frames.

``T_a_b`` maps points expressed in frame b into frame a: ``p_a = R_a_b @ p_b + t_a_b``.
Composition reads left to right through the frames: ``T_a_c = compose(T_a_b, T_b_c)``.
Points are row-major ``(*, N, 3)``. All functions take torch tensors or numpy arrays.
"""

from __future__ import annotations

import torch

from bagreg.geometry._array import numpy_in_numpy_out
from bagreg.geometry.so3 import is_rotation_matrix, matrix_to_quaternion, quaternion_to_matrix


@numpy_in_numpy_out
def make_transform(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Rotation ``(*, 3, 3)`` and translation ``(*, 3)`` -> ``(*, 4, 4)``."""
    batch = torch.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = R.new_zeros(*batch, 4, 4)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


@numpy_in_numpy_out
def transform_from_quaternion(q_wxyz: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Quaternion ``(*, 4)`` (w, x, y, z) and translation ``(*, 3)`` -> ``(*, 4, 4)``."""
    return make_transform(quaternion_to_matrix(q_wxyz), t)


@numpy_in_numpy_out
def transform_to_quaternion(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(*, 4, 4)`` -> (quaternion ``(*, 4)`` w-first with w >= 0, translation ``(*, 3)``)."""
    return matrix_to_quaternion(T[..., :3, :3]), T[..., :3, 3]


@numpy_in_numpy_out
def compose(T_a_b: torch.Tensor, T_b_c: torch.Tensor) -> torch.Tensor:
    """``T_a_c = T_a_b @ T_b_c`` for ``(*, 4, 4)`` transforms."""
    return T_a_b @ T_b_c


@numpy_in_numpy_out
def inverse(T_a_b: torch.Tensor) -> torch.Tensor:
    """``T_b_a`` from ``T_a_b`` ``(*, 4, 4)``, using R^T (exact for rigid transforms)."""
    R = T_a_b[..., :3, :3]
    t = T_a_b[..., :3, 3:]
    Rt = R.transpose(-1, -2)
    return make_transform(Rt, -(Rt @ t)[..., 0])


@numpy_in_numpy_out
def apply(T_a_b: torch.Tensor, points_b: torch.Tensor) -> torch.Tensor:
    """Maps points ``(*, N, 3)`` from frame b to frame a with ``T_a_b`` ``(*, 4, 4)``."""
    R = T_a_b[..., :3, :3]
    t = T_a_b[..., None, :3, 3]  # (*, 1, 3)
    return points_b @ R.transpose(-1, -2) + t


def identity(*batch: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Identity transforms ``(*batch, 4, 4)``."""
    return torch.eye(4, dtype=dtype).expand(*batch, 4, 4).clone()


@numpy_in_numpy_out
def is_rigid_transform(T: torch.Tensor, atol: float = 1e-6) -> torch.Tensor:
    """``(*,)`` bool: rotation block orthonormal with det +1 and last row ``[0, 0, 0, 1]``."""
    last = T.new_tensor([0.0, 0.0, 0.0, 1.0])
    return is_rotation_matrix(T[..., :3, :3], atol) & (
        (T[..., 3, :] - last).abs().amax(dim=-1) <= atol
    )
