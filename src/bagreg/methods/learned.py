"""The learned methods behind the registration interface: DCDNet-Att and the learned
baselines (PointNetLK, FMR, DCP, DeepGMR), sharing one wrapper."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from bagreg.errors import BagregError
from bagreg.methods.base import Alignment, RegistrationMethod
from bagreg.models.precision import use_bf16

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"


@functools.lru_cache(maxsize=8)
def _load(path: str, device: str, model_type: str):  # cached: loading is the slow part
    from bagreg.models.weights import load_weights

    return load_weights(path, model_type=model_type).to(device)


def sample_indices(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` indices of ``points``: farthest point sampling when there are more, all points
    plus seeded repeats when there are fewer (the network needs exactly ``n``)."""
    from bagreg.preprocess.sampling import farthest_point_sampling

    if len(points) >= n:
        return farthest_point_sampling(points, n, seed)
    rng = np.random.default_rng(seed)
    return np.concatenate([np.arange(len(points)), rng.choice(len(points), n - len(points))])


@dataclass
class LearnedMethod(RegistrationMethod):
    """A trained network behind the registration interface.

    Both clouds are normalised as in training (centred on the template centroid and scaled so
    the template's farthest point is at radius 1), sampled to the model's N points by farthest
    point sampling, registered with ``iterations`` network iterations, and the pose is returned
    in the caller's units. The shipped weights were trained on ModelNet40 with rotations up to
    45 degrees per Euler angle: outside that range, give ``init`` or refine with ICP.

    Attributes:
        weights: a weights file; ``None`` uses the shipped default of the method.
        iterations: network iterations; 0 takes the count the weights file records as chosen
            on validation, else the method's own default (DCDNet-Att 6, PointNetLK/FMR 10,
            DCP/DeepGMR 1).
        device: ``cpu`` or ``cuda``.
        bf16: bfloat16 autocast where it is fast (CUDA; a CPU with AMX or AVX512-BF16:
            ``models.precision``), fp32 elsewhere.
        seed: seed of the point sampling.
    """

    weights: str | None = None
    iterations: int = 0
    device: str = "cpu"
    bf16: bool = True
    seed: int = 0

    #: the network's registry name (bagreg.models.zoo)
    model_type: ClassVar[str]
    requires: ClassVar[tuple[str, ...]] = ("torch",)

    @classmethod
    def shipped_weights(cls) -> list[Path]:
        """Every weights file shipped for this method (the default first)."""
        others = sorted(
            p for p in WEIGHTS_DIR.glob(f"{cls.name}_*.pt") if p != cls.default_weights()
        )
        return [p for p in [cls.default_weights(), *others] if p.is_file()]

    @classmethod
    def default_weights(cls) -> Path:
        """The shipped weights file of this method (it may be absent)."""
        return WEIGHTS_DIR / f"{cls.name}_cpu_clean.pt"

    @classmethod
    def availability(cls) -> tuple[bool, str]:
        ok, why = super().availability()
        if ok and not cls.default_weights().is_file():
            return True, "no shipped weights: pass --weights"
        return ok, why

    def __post_init__(self) -> None:
        if self.iterations < 0:
            raise BagregError(
                f"iterations must be >= 1 (or 0 for the default), got {self.iterations}"
            )

    def _weights_path(self) -> str:
        if self.weights is not None:
            w = str(self.weights)
            shipped = WEIGHTS_DIR / f"{w}.pt"
            if not Path(w).exists() and "/" not in w and shipped.is_file():
                return str(shipped)  # a shipped file by name: dcdnet_cpu_noise
            return w
        path = self.default_weights()
        if not path.is_file():
            raise BagregError(
                f"no shipped {self.name} weights in this installation; pass --weights "
                f"FILE (train one with `bagreg train --config configs/{self.name}_cpu_clean.yaml`)"
            )
        return str(path)

    def _align(
        self, source: np.ndarray, template: np.ndarray, init: np.ndarray | None
    ) -> Alignment:
        import torch

        model = _load(self._weights_path(), self.device, self.model_type)
        iterations = self.resolved_iterations(model)
        n = model.cfg.num_points
        init = np.eye(4) if init is None else init
        src = source @ init[:3, :3].T + init[:3, 3]
        centre = template.mean(axis=0)
        scale = float(np.linalg.norm(template - centre, axis=1).max())
        src_n, tmpl_n = (src - centre) / scale, (template - centre) / scale
        src_n = src_n[sample_indices(src_n, n, self.seed)]
        tmpl_n = tmpl_n[sample_indices(tmpl_n, n, self.seed + 1)]
        bf16 = use_bf16(self.device, self.bf16)
        with torch.no_grad(), torch.autocast(self.device, dtype=torch.bfloat16, enabled=bf16):
            out = model(
                torch.from_numpy(src_n).float()[None].to(self.device),
                torch.from_numpy(tmpl_n).float()[None].to(self.device),
                iterations=iterations,
            )
        Tn = out.transforms[-1][0].double().cpu().numpy()  # tmpl_n ~ R src_n + t_n
        R, tn = Tn[:3, :3], Tn[:3, 3]
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = centre - R @ centre + scale * tn  # back to the caller's units
        return Alignment(T @ init, True, iterations)

    def resolved_iterations(self, model) -> int:
        """``iterations``, else the count chosen on validation that the weights record,
        else the method's own default (the paper's)."""
        if self.iterations:
            return self.iterations
        from bagreg.models.zoo import get_spec

        chosen = getattr(model, "default_iterations", None)
        return chosen or get_spec(self.model_type).eval_iterations


def _describe(what: str, name: str) -> str:
    return f"{what}, weights: {name}_cpu_clean.pt"


@dataclass
class DCDNet(LearnedMethod):
    """DCDNet-Att (the paper's network; 6 iterations by default)."""

    name: ClassVar[str] = "dcdnet"
    model_type: ClassVar[str] = "dcdnet"
    description: ClassVar[str] = _describe("DCDNet-Att (learned)", "dcdnet")


@dataclass
class PointNetLK(LearnedMethod):
    """PointNetLK: Lucas-Kanade on a PointNet feature (10 iterations by default); local."""

    name: ClassVar[str] = "pointnetlk"
    model_type: ClassVar[str] = "pointnetlk"
    description: ClassVar[str] = _describe("PointNetLK (learned), local", "pointnetlk")


@dataclass
class FMR(LearnedMethod):
    """FMR: feature-metric registration, PointNetLK's solver on an autoencoder feature."""

    name: ClassVar[str] = "fmr"
    model_type: ClassVar[str] = "fmr"
    description: ClassVar[str] = _describe("FMR feature-metric (learned), local", "fmr")


@dataclass
class DCP(LearnedMethod):
    """DCP-v2: DGCNN + transformer + SVD head, one pass; assumes full overlap."""

    name: ClassVar[str] = "dcp"
    model_type: ClassVar[str] = "dcp"
    description: ClassVar[str] = _describe("DCP-v2 (learned), full overlap", "dcp")


@dataclass
class DeepGMR(LearnedMethod):
    """DeepGMR: learned Gaussian mixtures on rotation-invariant features, closed-form pose;
    global (any rotation), assumes full overlap."""

    name: ClassVar[str] = "deepgmr"
    model_type: ClassVar[str] = "deepgmr"
    description: ClassVar[str] = _describe("DeepGMR (learned), global, full overlap", "deepgmr")
