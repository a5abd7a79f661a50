"""DeepGMR (Yuan et al., ECCV 2020): both clouds as Gaussian mixtures whose components a
network assigns from rotation-invariant features, registered in closed form.

- Features: each point's ``k`` neighbours on the xyz graph give rotation-invariant edge
  attributes ``(|p|, |q|, cos(p, q), |p - q|)`` with ``p``, ``q`` relative to the cloud's
  centroid (a reduced form of DeepGMR's RRI features: it drops RRI's signed azimuth), an
  edge MLP max-pooled over neighbours, and a PointNet segmentation head (local + global
  features) that gives each point soft memberships ``gamma (N, J)`` of ``J`` components.
- Mixture: weights ``pi_j = mean_i gamma_ij``, means ``mu_j = sum_i gamma_ij x_i / sum_i
  gamma_ij``.
- Pose: the weighted Procrustes solution between the source and template means with the
  source weights (DeepGMR's closed form for isotropic components).

The features do not change under rotation, so the result does not depend on the initial
rotation at all: DeepGMR is global. It relies on the two clouds having the same centroid
and extent (full overlap); on partial views the mixtures differ. ``iterations`` is accepted
for the common interface; one pass is the method (more passes repeat the same answer).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from bagreg.errors import ConfigError
from bagreg.geometry import weighted_procrustes
from bagreg.models.layers import PointMLP, check_call, knn_graph
from bagreg.models.pointnetlk import RegistrationOutput, _move


@dataclass(frozen=True)
class DeepGMRConfig:
    """Architecture of DeepGMR. Presets: ``DeepGMRConfig.preset("paper" | "cpu" | "tiny")``."""

    num_points: int = 1024
    k: int = 20
    #: mixture components J
    components: int = 16
    #: widths of the edge MLP on the invariant attributes
    edge_widths: tuple[int, ...] = (64, 128)
    #: widths of the point MLP whose max is the global feature
    point_widths: tuple[int, ...] = (128, 256, 1024)
    #: hidden widths of the segmentation head
    head_widths: tuple[int, ...] = (512, 256)

    def __post_init__(self) -> None:
        if not 1 <= self.k <= self.num_points:
            raise ConfigError(f"k={self.k} must be between 1 and num_points={self.num_points}")
        if self.components < 3:
            raise ConfigError(f"components={self.components}: a pose needs at least 3")

    @staticmethod
    def preset(name: str) -> DeepGMRConfig:
        """``paper``: DeepGMR's sizes (J 16, global feature 1024). ``cpu``: global feature
        256. ``tiny``: for tests."""
        if name == "paper":
            return DeepGMRConfig()
        if name == "cpu":
            return DeepGMRConfig(
                k=16, edge_widths=(32, 64), point_widths=(64, 128, 256), head_widths=(128, 64)
            )
        if name == "tiny":
            return DeepGMRConfig(
                num_points=64,
                k=8,
                components=8,
                edge_widths=(16,),
                point_widths=(16, 32),
                head_widths=(16,),
            )
        raise ConfigError(f"unknown preset {name!r}; choose paper, cpu or tiny")


def invariant_edges(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rotation-invariant attributes ``(B, N, k, 4)`` of the graph ``idx`` on ``x``."""
    p = x - x.mean(dim=1, keepdim=True)
    batch = torch.arange(x.shape[0], device=x.device)[:, None, None]
    q = p[batch, idx]  # (B, N, k, 3)
    pc = p[:, :, None].expand_as(q)
    rp, rq = pc.norm(dim=-1), q.norm(dim=-1)
    cos = (pc * q).sum(-1) / (rp * rq).clamp_min(1e-8)
    return torch.stack([rp, rq, cos, (pc - q).norm(dim=-1)], dim=-1)


class DeepGMR(nn.Module):
    """DeepGMR. ``forward(source (B, N, 3), template (B, M, 3), iterations)``."""

    model_type: ClassVar[str] = "deepgmr"

    def __init__(self, cfg: DeepGMRConfig | None = None) -> None:
        super().__init__()
        self.cfg = c = cfg or DeepGMRConfig()
        self.edge = PointMLP((4, *c.edge_widths))
        self.point = PointMLP((c.edge_widths[-1], *c.point_widths))
        self.head = nn.Sequential(
            PointMLP((c.edge_widths[-1] + c.point_widths[-1], *c.head_widths)),
            nn.Linear(c.head_widths[-1], c.components),
        )

    def mixture(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Component weights ``(B, J)`` and means ``(B, J, 3)`` of clouds ``(B, N, 3)``."""
        with torch.autocast(x.device.type, enabled=False):
            e = invariant_edges(x, knn_graph(x, self.cfg.k))
        local = self.edge(e).max(dim=2).values  # (B, N, C)
        glob = self.point(local).max(dim=1, keepdim=True).values  # (B, 1, G)
        logits = self.head(torch.cat([local, glob.expand(-1, x.shape[1], -1)], dim=-1))
        with torch.autocast(x.device.type, enabled=False):
            gamma = torch.softmax(logits.float(), dim=-1)  # (B, N, J)
            mass = gamma.sum(dim=1)  # (B, J)
            means = gamma.transpose(1, 2) @ x / mass[..., None].clamp_min(1e-8)
            return mass / x.shape[1], means

    def forward(
        self,
        source: torch.Tensor,
        template: torch.Tensor,
        iterations: int = 1,
        detach_between: bool = True,
        aligned_source: torch.Tensor | None = None,
    ) -> RegistrationOutput:
        check_call(source, template, iterations)
        B = source.shape[0]
        source, template = source.float(), template.float()
        _, mu_y = self.mixture(template)
        T = torch.eye(4, device=source.device).repeat(B, 1, 1)
        transforms = []
        for _ in range(iterations):
            Tin = T.detach() if detach_between else T
            pi_x, mu_x = self.mixture(_move(source, Tin))
            with torch.autocast(source.device.type, enabled=False):
                T = weighted_procrustes(mu_x, mu_y, pi_x) @ Tin
            transforms.append(T)
        return RegistrationOutput(transforms)
