"""The training loss of DCDNet-Att: pose, point distance and feature fitting.

For each iteration ``i`` with predicted ``T_i`` and truth ``T``:
- pose: ``||R_i - R||_F + ||t_i - t||`` (the Frobenius distance grows with the rotation
  angle and has no quaternion sign ambiguity);
- point: mean over source points ``p`` of ``||T_i p - T p||``, the registration error as the
  points feel it (it weighs rotation by the shape's extent);
- iteration losses are summed with weights ``discount^(n-1-i)``: the last counts most.
Feature fitting (the paper names it without a formula; our definition): the rotation
encoder's global feature of the source placed by the *true* pose should equal the template's,
``|| g(T p) / |g(T p)| - g(y) / |g(y)| ||^2``: the same geometry in the same pose must look
the same to the network, whatever the sampling, noise or partial view. It costs one extra
encoder pass per batch and is switched off with ``feature_weight=0`` (ablation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch

from bagreg.errors import ConfigError
from bagreg.models.dcdnet import DCDNetOutput
from bagreg.models.pointnetlk import RegistrationOutput


@dataclass(frozen=True)
class LossConfig:
    #: weight of the pose term (rotation Frobenius + translation norm)
    pose_weight: float = 1.0
    #: weight of the point-distance term
    point_weight: float = 1.0
    #: weight of the feature-fitting term (0 disables it and its extra encoder pass)
    feature_weight: float = 0.1
    #: weight of iteration i is discount ** (n - 1 - i)
    discount: float = 0.5

    def __post_init__(self) -> None:
        if min(self.pose_weight, self.point_weight, self.feature_weight) < 0:
            raise ConfigError("loss weights must be >= 0")
        if not 0 < self.discount <= 1:
            raise ConfigError(f"loss.discount must be in (0, 1], got {self.discount}")


class LossTerms(NamedTuple):
    total: torch.Tensor
    pose: torch.Tensor
    point: torch.Tensor
    feature: torch.Tensor


def aligned_source(source: torch.Tensor, T_gt: torch.Tensor) -> torch.Tensor:
    """The source placed by the true pose ``(B, N, 3)``: what feature fitting encodes."""
    R, t = T_gt[:, :3, :3].to(source.dtype), T_gt[:, :3, 3].to(source.dtype)
    return source @ R.transpose(1, 2) + t[:, None]


def dcdnet_loss(
    out: DCDNetOutput | RegistrationOutput,
    source: torch.Tensor,
    template: torch.Tensor,
    T_gt: torch.Tensor,
    cfg: LossConfig,
) -> LossTerms:
    """The loss of one batch: ``source`` ``(B, N, 3)``, ``template`` ``(B, M, 3)``, ``T_gt``
    ``(B, 4, 4)``. A DCDNet-Att ``out`` must carry ``aligned_features`` when
    ``feature_weight > 0`` (call the model with ``aligned_source=aligned_source(source,
    T_gt)``). The other networks (``RegistrationOutput``) put their own term in ``extra``
    (FMR: reconstruction and feature-metric residual), which takes the feature slot."""
    n = len(out.transforms)
    R, t = T_gt[:, :3, :3].float(), T_gt[:, :3, 3].float()
    src = source.float()
    target = src @ R.transpose(1, 2) + t[:, None]  # (B, N, 3): the source truly placed
    pose = point = src.new_zeros(())
    for i, T in enumerate(out.transforms):
        w = cfg.discount ** (n - 1 - i)
        Ri, ti = T[:, :3, :3], T[:, :3, 3]
        pose = pose + w * ((Ri - R).flatten(1).norm(dim=1) + (ti - t).norm(dim=1)).mean()
        moved = src @ Ri.transpose(1, 2) + ti[:, None]
        point = point + w * (moved - target).norm(dim=-1).mean()
    feature = src.new_zeros(())
    if isinstance(out, RegistrationOutput):
        if out.extra is not None and cfg.feature_weight > 0:
            feature = out.extra.float()
    elif cfg.feature_weight > 0:
        feats = out.aligned_features
        if feats is None:
            raise ValueError("feature fitting needs the model run with aligned_source")
        a = torch.nn.functional.normalize(feats.gx.float(), dim=-1)
        b = torch.nn.functional.normalize(feats.gy.float(), dim=-1)
        feature = (a - b).square().sum(dim=-1).mean()
    total = cfg.pose_weight * pose + cfg.point_weight * point + cfg.feature_weight * feature
    return LossTerms(total, pose.detach(), point.detach(), feature.detach())
