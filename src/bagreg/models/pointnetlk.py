"""PointNetLK (Aoki et al., CVPR 2019) and FMR (Huang et al., CVPR 2020): Lucas-Kanade on a
global PointNet feature.

Both register by making the source's global feature equal the template's. With ``phi`` the
feature of a cloud and ``J`` the ``(6, K)`` Jacobian of ``phi`` at the template under a twist
``xi = (omega, v)`` (rotation vector, translation), a source already moved close to the
template, ``P ~ exp(xi) Y``, satisfies ``phi(P) - phi(Y) ~ J^T xi``; so each iteration solves
``xi = (J J^T + lambda I)^-1 J (phi(P) - phi(Y))`` and moves the source by ``exp(xi)^-1``.
``J`` is computed once per registration on the template (the inverse compositional
formulation), by finite differences, as both papers do. All of it runs in float32: finite
differences of bfloat16 features would be noise.

FMR is the same solver on an encoder trained with a decoder (the feature must reconstruct the
cloud, a Chamfer loss) and the feature-metric residual; here it is trained semi-supervised
(that loss plus the pose loss every model here gets). The twist acts about the template's
centroid, so the solver does not depend on where the clouds sit.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import torch
from torch import nn

from bagreg.errors import ConfigError
from bagreg.geometry import axis_angle_to_matrix
from bagreg.models.layers import FP32Linear, PointMLP, check_call


class RegistrationOutput(NamedTuple):
    """``transforms``: ``T_template_source`` ``(B, 4, 4)`` after each iteration; ``extra``:
    the model's own training term (zero where it has none), summed into the loss's
    ``feature`` slot."""

    transforms: list[torch.Tensor]
    extra: torch.Tensor | None = None


@dataclass(frozen=True)
class LKConfig:
    """Architecture of PointNetLK / FMR. Presets: ``LKConfig.preset("paper" | "cpu" | "tiny")``."""

    #: points per cloud the network is trained for (inputs are sampled to it)
    num_points: int = 1024
    #: widths of the per-point MLP after the xyz input; the last is the global feature K
    widths: tuple[int, ...] = (64, 64, 64, 128, 1024)
    #: finite-difference step of the Jacobian (radians and template units)
    delta: float = 1e-2
    #: Levenberg damping of the 6x6 normal equations
    damping: float = 1e-4
    #: FMR: hidden widths of the decoder from the global feature to points (empty: PointNetLK)
    decoder: tuple[int, ...] = ()
    #: FMR: points the decoder reconstructs
    decoder_points: int = 256
    #: start from the translation that aligns the centroids
    centroid_init: bool = True

    def __post_init__(self) -> None:
        if not self.widths or min(self.widths) < 1:
            raise ConfigError(f"widths must be positive, got {self.widths}")
        if self.delta <= 0 or self.damping < 0:
            raise ConfigError("delta must be > 0 and damping >= 0")

    @staticmethod
    def preset(name: str, fmr: bool = False) -> LKConfig:
        """``paper``: the PointNet of both papers (64-64-64-128-1024; FMR's decoder 1024-1024).
        ``cpu``: global feature 256. ``tiny``: for tests."""
        dec = {"paper": (1024, 1024), "cpu": (256, 256), "tiny": (32,)}
        if name not in dec:
            raise ConfigError(f"unknown preset {name!r}; choose paper, cpu or tiny")
        base = {
            "paper": LKConfig(),
            "cpu": LKConfig(widths=(64, 64, 64, 128, 256)),
            "tiny": LKConfig(num_points=64, widths=(16, 32), decoder_points=32),
        }[name]
        if fmr:
            from dataclasses import replace

            base = replace(base, decoder=dec[name])
        return base


def twist_to_transform(xi: torch.Tensor) -> torch.Tensor:
    """``(*, 6)`` (rotation vector, translation) -> ``(*, 4, 4)`` with ``R = exp(omega)``,
    ``t = v``: a parameterisation of SE(3) that is smooth at zero, which is all LK needs."""
    T = torch.zeros(*xi.shape[:-1], 4, 4, dtype=xi.dtype, device=xi.device)
    T[..., :3, :3] = axis_angle_to_matrix(xi[..., :3])
    T[..., :3, 3] = xi[..., 3:]
    T[..., 3, 3] = 1.0
    return T


def _inverse(T: torch.Tensor) -> torch.Tensor:
    R, t = T[..., :3, :3], T[..., :3, 3]
    out = torch.zeros_like(T)
    out[..., :3, :3] = R.transpose(-1, -2)
    out[..., :3, 3] = -(R.transpose(-1, -2) @ t[..., None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def _move(points: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    return points @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]


def chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric mean squared Chamfer distance ``(B,)`` of ``(B, N, 3)`` and ``(B, M, 3)``."""
    d = torch.cdist(a, b).square()
    return d.min(dim=2).values.mean(dim=1) + d.min(dim=1).values.mean(dim=1)


class PointNetLK(nn.Module):
    """PointNetLK (``cfg.decoder`` empty) or FMR. ``forward(source, template, iterations)``."""

    model_type: ClassVar[str] = "pointnetlk"

    def __init__(self, cfg: LKConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or LKConfig()
        w = self.cfg.widths
        self.stem = FP32Linear(3, w[0])
        self.mlp = PointMLP(w)
        self.decoder = None
        if self.cfg.decoder:
            dims = (w[-1], *self.cfg.decoder)
            layers: list[nn.Module] = []
            for a, b in itertools.pairwise(dims):
                layers += [nn.Linear(a, b), nn.LeakyReLU(0.2)]
            layers.append(nn.Linear(dims[-1], 3 * self.cfg.decoder_points))
            self.decoder = nn.Sequential(*layers)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Global feature ``(B, K)`` of clouds ``(B, N, 3)`` (max over points)."""
        return self.mlp(self.stem(x)).max(dim=1).values

    def forward(
        self,
        source: torch.Tensor,
        template: torch.Tensor,
        iterations: int = 10,
        detach_between: bool = True,
        aligned_source: torch.Tensor | None = None,
    ) -> RegistrationOutput:
        check_call(source, template, iterations)
        with torch.autocast(source.device.type, enabled=False):
            return self._register(source.float(), template.float(), iterations, detach_between)

    def _register(
        self, source: torch.Tensor, template: torch.Tensor, iterations: int, detach: bool
    ) -> RegistrationOutput:
        B, M = template.shape[:2]
        c = template.mean(dim=1, keepdim=True)  # work about the template centroid
        src, tmpl = source - c, template - c
        eye = torch.eye(4, device=source.device).repeat(B, 1, 1)
        T = eye.clone()
        if self.cfg.centroid_init:
            T[:, :3, 3] = -src.mean(dim=1)
        # Jacobian of the template feature under the six elementary twists.
        d = self.cfg.delta
        G = twist_to_transform(d * torch.eye(6, device=source.device))  # (6, 4, 4)
        pert = _move(tmpl[:, None], G[None])  # (B, 6, M, 3)
        feats = self.features(torch.cat([tmpl[:, None], pert], 1).reshape(B * 7, M, 3))
        feats = feats.reshape(B, 7, -1)
        f_t, J = feats[:, 0], (feats[:, 1:] - feats[:, :1]) / d  # (B, K), (B, 6, K)
        H = J @ J.transpose(1, 2) + self.cfg.damping * torch.eye(6, device=source.device)
        solve = torch.linalg.solve(H, J)  # (B, 6, K)
        transforms, residual = [], None
        for _ in range(iterations):
            Tin = T.detach() if detach else T
            residual = self.features(_move(src, Tin)) - f_t  # (B, K)
            xi = (solve @ residual[..., None])[..., 0]  # (B, 6)
            T = _inverse(twist_to_transform(xi)) @ Tin
            transforms.append(self._uncentre(T, c[:, 0]))
        extra = None
        if self.decoder is not None:  # FMR: reconstruction + feature-metric residual
            rec = self.decoder(f_t).reshape(B, self.cfg.decoder_points, 3)
            fin = self.features(_move(src, T)) - f_t
            extra = chamfer(rec, tmpl).mean() + fin.square().mean()
        return RegistrationOutput(transforms, extra)

    @staticmethod
    def _uncentre(T: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """``T`` found on centred clouds -> ``T`` on the caller's: ``t' = t + c - R c``."""
        out = T.clone()
        out[:, :3, 3] = T[:, :3, 3] + c - (T[:, :3, :3] @ c[..., None])[..., 0]
        return out


class FMR(PointNetLK):
    """FMR: PointNetLK's solver on an encoder trained with a decoder (``cfg.decoder``)."""

    model_type: ClassVar[str] = "fmr"

    def __init__(self, cfg: LKConfig | None = None) -> None:
        cfg = cfg or LKConfig.preset("paper", fmr=True)
        if not cfg.decoder:
            raise ConfigError("fmr needs a decoder (model.decoder: hidden widths)")
        super().__init__(cfg)
