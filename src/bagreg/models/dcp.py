"""DCP-v2 (Wang and Solomon, ICCV 2019): DGCNN features, a transformer that lets each cloud
see the other, soft correspondences and a differentiable SVD head.

- Encoder (DGCNN as DCP uses it): edge features ``[x_j - x_i, x_i]`` on the xyz k-NN graph,
  four shared MLP layers applied in sequence on the edges, each layer max-pooled over the
  neighbours, the four pooled maps concatenated and projected to ``emb`` channels.
- Attention: ``Phi_x = F_x + T(F_x, F_y)`` and ``Phi_y = F_y + T(F_y, F_x)`` with one shared
  transformer decoder layer (self-attention, then attention to the other cloud).
- Head: ``m(x_i) = softmax(Phi_x,i Phi_y^T / sqrt(d)) Y``, then the Procrustes solution
  between the source and its soft matches (float32).

DCP assumes every source point has a counterpart in the template (full overlap): on partial
or cropped views the soft matches of unmatched points pull the solution. It is one-shot;
``iterations > 1`` reapplies it to the moved source (DCP's paper reports one pass).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from bagreg.errors import ConfigError
from bagreg.geometry import weighted_procrustes
from bagreg.models.layers import check_call, knn_graph
from bagreg.models.pointnetlk import RegistrationOutput, _move


@dataclass(frozen=True)
class DCPConfig:
    """Architecture of DCP-v2. Presets: ``DCPConfig.preset("paper" | "cpu" | "tiny")``."""

    num_points: int = 1024
    k: int = 20
    #: widths of the four edge MLP layers
    edge_widths: tuple[int, ...] = (64, 64, 128, 256)
    emb: int = 512
    heads: int = 4
    ff: int = 1024
    #: start from the translation that aligns the centroids
    centroid_init: bool = True

    def __post_init__(self) -> None:
        if not 1 <= self.k <= self.num_points:
            raise ConfigError(f"k={self.k} must be between 1 and num_points={self.num_points}")
        if self.emb % self.heads:
            raise ConfigError(f"emb={self.emb} must be a multiple of heads={self.heads}")
        if not self.edge_widths or min(self.edge_widths) < 1:
            raise ConfigError(f"edge_widths must be positive, got {self.edge_widths}")

    @staticmethod
    def preset(name: str) -> DCPConfig:
        """``paper``: DCP-v2 as published (emb 512, k 20, 4 heads). ``cpu``: emb 128, k 16.
        ``tiny``: for tests."""
        if name == "paper":
            return DCPConfig()
        if name == "cpu":
            return DCPConfig(k=16, edge_widths=(32, 32, 64, 128), emb=128, heads=4, ff=256)
        if name == "tiny":
            return DCPConfig(num_points=64, k=8, edge_widths=(16, 16), emb=32, heads=2, ff=64)
        raise ConfigError(f"unknown preset {name!r}; choose paper, cpu or tiny")


class DGCNNEncoder(nn.Module):
    """Per-point features ``(B, N, emb)`` from xyz ``(B, N, 3)`` and its graph ``(B, N, k)``."""

    def __init__(self, cfg: DCPConfig) -> None:
        super().__init__()
        widths = (6, *cfg.edge_widths)
        self.layers = nn.ModuleList(
            nn.Sequential(nn.Linear(a, b, bias=False), nn.LayerNorm(b), nn.LeakyReLU(0.2))
            for a, b in itertools.pairwise(widths)
        )
        self.out = nn.Sequential(
            nn.Linear(sum(cfg.edge_widths), cfg.emb, bias=False),
            nn.LayerNorm(cfg.emb),
            nn.LeakyReLU(0.2),
        )

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        B, N, k = idx.shape
        batch = torch.arange(B, device=x.device)[:, None, None]
        nb = x[batch, idx]  # (B, N, k, 3), the neighbours of each point
        centre = x[:, :, None].expand(B, N, k, 3)
        h = torch.cat([nb - centre, centre], dim=-1)  # (B, N, k, 6)
        pooled = []
        for layer in self.layers:
            h = layer(h)
            pooled.append(h.max(dim=2).values)
        return self.out(torch.cat(pooled, dim=-1))


class DCP(nn.Module):
    """DCP-v2. ``forward(source (B, N, 3), template (B, M, 3), iterations)``."""

    model_type: ClassVar[str] = "dcp"

    def __init__(self, cfg: DCPConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or DCPConfig()
        self.encoder = DGCNNEncoder(self.cfg)
        self.transformer = nn.TransformerDecoderLayer(
            self.cfg.emb, self.cfg.heads, self.cfg.ff, dropout=0.0, batch_first=True
        )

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
        gx, gy = knn_graph(source, self.cfg.k), knn_graph(template, self.cfg.k)  # rigid-invariant
        fy = self.encoder(template, gy)
        T = torch.eye(4, device=source.device).repeat(B, 1, 1)
        if self.cfg.centroid_init:
            T[:, :3, 3] = template.mean(dim=1) - source.mean(dim=1)
        transforms = []
        for _ in range(iterations):
            Tin = T.detach() if detach_between else T
            x = _move(source, Tin)
            fx = self.encoder(x, gx)
            px = fx + self.transformer(fx, fy)
            py = fy + self.transformer(fy, fx)
            with torch.autocast(source.device.type, enabled=False):
                scores = px.float() @ py.float().transpose(1, 2) / self.cfg.emb**0.5
                matches = torch.softmax(scores, dim=-1) @ template  # (B, N, 3)
                step = weighted_procrustes(x, matches)  # (B, 4, 4)
                T = step @ Tin
            transforms.append(T)
        return RegistrationOutput(transforms)
