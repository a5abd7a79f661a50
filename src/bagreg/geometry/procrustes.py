"""Weighted rigid alignment of corresponding points (Kabsch / Umeyama without scale)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from bagreg.geometry._array import numpy_in_numpy_out
from bagreg.geometry.se3 import make_transform

if TYPE_CHECKING:
    import torch


@numpy_in_numpy_out
def weighted_procrustes(
    source: torch.Tensor,
    target: torch.Tensor,
    weights: torch.Tensor | None = None,
    eps: float = 1e-12,
) -> torch.Tensor:
    """Least-squares rigid transform ``T_target_source`` ``(B, 4, 4)`` for correspondences.

    Minimises ``sum_i w_i ||R s_i + t - t_i||^2`` over rotations (det +1) and translations.

    Args:
        source: ``(B, N, 3)`` points; ``source[b, i]`` corresponds to ``target[b, i]``.
        target: ``(B, N, 3)``.
        weights: ``(B, N)`` non-negative weights; ``None`` means all ones.

    The reflection fix (flipping the sign of the smallest singular direction when
    ``det(V U^T) < 0``) keeps the result a proper rotation for degenerate or noisy input.
    Differentiable (SVD backward), as DCP's head needs.

    >>> s = torch.rand(1, 10, 3); T = weighted_procrustes(s, s + 1.0)
    >>> torch.allclose(T[0, :3, 3], torch.ones(3), atol=1e-5)
    True
    """
    import torch

    if source.shape != target.shape or source.shape[-1] != 3 or source.dim() != 3:
        raise ValueError(
            f"source and target must both be (B, N, 3); got {tuple(source.shape)} "
            f"and {tuple(target.shape)}"
        )
    if weights is None:
        weights = source.new_ones(source.shape[:2])
    w = weights / (weights.sum(dim=1, keepdim=True) + eps)  # (B, N)
    mu_s = (w[..., None] * source).sum(dim=1)  # (B, 3)
    mu_t = (w[..., None] * target).sum(dim=1)  # (B, 3)
    s_c = source - mu_s[:, None]  # (B, N, 3)
    t_c = target - mu_t[:, None]
    H = (s_c * w[..., None]).transpose(1, 2) @ t_c  # (B, 3, 3) cross-covariance
    U, _, Vh = torch.linalg.svd(H)
    V = Vh.transpose(1, 2)
    d = torch.sign(torch.linalg.det(V @ U.transpose(1, 2)))  # (B,)
    d = torch.where(d == 0, torch.ones_like(d), d)
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    R = V @ D @ U.transpose(1, 2)  # (B, 3, 3)
    t = mu_t - (R @ mu_s[..., None])[..., 0]
    return make_transform(R, t)
