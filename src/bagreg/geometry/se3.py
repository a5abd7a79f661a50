"""Rigid transforms as homogeneous ``(*, 4, 4)`` matrices named by their frames.

``T_a_b`` maps points expressed in frame b into frame a: ``p_a = R_a_b @ p_b + t_a_b``.
Composition reads left to right through the frames: ``T_a_c = compose(T_a_b, T_b_c)``.
Points are row-major ``(*, N, 3)``. All functions take torch tensors or numpy arrays (numpy
in, float64 numpy out, without torch; ``bagreg.geometry._array``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from bagreg.geometry._array import array_function, ops
from bagreg.geometry.so3 import is_rotation_matrix, matrix_to_quaternion, quaternion_to_matrix

if TYPE_CHECKING:
    import torch


@array_function
def make_transform(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Rotation ``(*, 3, 3)`` and translation ``(*, 3)`` -> ``(*, 4, 4)``."""
    xp = ops(R)
    batch = xp.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = xp.zeros((*batch, 4, 4), R)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


@array_function
def transform_from_quaternion(q_wxyz: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Quaternion ``(*, 4)`` (w, x, y, z) and translation ``(*, 3)`` -> ``(*, 4, 4)``."""
    return make_transform(quaternion_to_matrix(q_wxyz), t)


@array_function
def transform_to_quaternion(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(*, 4, 4)`` -> (quaternion ``(*, 4)`` w-first with w >= 0, translation ``(*, 3)``)."""
    return matrix_to_quaternion(T[..., :3, :3]), T[..., :3, 3]


@array_function
def compose(T_a_b: torch.Tensor, T_b_c: torch.Tensor) -> torch.Tensor:
    """``T_a_c = T_a_b @ T_b_c`` for ``(*, 4, 4)`` transforms."""
    return T_a_b @ T_b_c


@array_function
def inverse(T_a_b: torch.Tensor) -> torch.Tensor:
    """``T_b_a`` from ``T_a_b`` ``(*, 4, 4)``, using R^T (exact for rigid transforms)."""
    R = T_a_b[..., :3, :3]
    t = T_a_b[..., :3, 3:]
    Rt = ops(R).mT(R)
    return make_transform(Rt, -(Rt @ t)[..., 0])


@array_function
def apply(T_a_b: torch.Tensor, points_b: torch.Tensor) -> torch.Tensor:
    """Maps points ``(*, N, 3)`` from frame b to frame a with ``T_a_b`` ``(*, 4, 4)``."""
    R = T_a_b[..., :3, :3]
    t = T_a_b[..., None, :3, 3]  # (*, 1, 3)
    return points_b @ ops(R).mT(R) + t


def identity(*batch: int, dtype: torch.dtype | None = None) -> torch.Tensor:
    """Identity transforms ``(*batch, 4, 4)``, torch tensors (float64 unless ``dtype``)."""
    import torch

    dtype = torch.float64 if dtype is None else dtype
    return torch.eye(4, dtype=dtype).expand(*batch, 4, 4).clone()


@array_function
def is_rigid_transform(T: torch.Tensor, atol: float = 1e-6) -> torch.Tensor:
    """``(*,)`` bool: rotation block orthonormal with det +1 and last row ``[0, 0, 0, 1]``."""
    xp = ops(T)
    last = xp.const([0.0, 0.0, 0.0, 1.0], T)
    return is_rotation_matrix(T[..., :3, :3], atol) & (
        xp.amax(abs(T[..., 3, :] - last), -1) <= atol
    )
