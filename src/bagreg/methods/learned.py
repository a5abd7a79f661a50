"""DCDNet-Att behind the registration interface."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from bagreg.errors import BagregError
from bagreg.methods.base import Alignment, RegistrationMethod

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
#: the shipped ModelNet40 weights used when no --weights is given (the best committed model)
DEFAULT_WEIGHTS = WEIGHTS_DIR / "dcdnet_cpu_clean.pt"


@functools.lru_cache(maxsize=4)
def _load(path: str, device: str):  # -> DCDNetAtt, cached: loading is the slow part
    from bagreg.train.checkpoint import load_weights

    return load_weights(path).to(device)


def sample_indices(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` indices of ``points``: farthest point sampling when there are more, all points
    plus seeded repeats when there are fewer (the network needs exactly ``n``)."""
    from bagreg.preprocess.sampling import farthest_point_sampling

    if len(points) >= n:
        return farthest_point_sampling(points, n, seed)
    rng = np.random.default_rng(seed)
    return np.concatenate([np.arange(len(points)), rng.choice(len(points), n - len(points))])


@dataclass
class DCDNet(RegistrationMethod):
    """DCDNet-Att (learned, global within its training range).

    Both clouds are normalised as in training (centred on the template centroid and scaled so
    the template's farthest point is at radius 1), sampled to the model's N points by farthest
    point sampling, registered with ``iterations`` network iterations, and the pose is returned
    in the caller's units. The shipped weights were trained on ModelNet40 with rotations up to
    45 degrees per Euler angle: outside that range, give ``init`` or refine with ICP.

    Attributes:
        weights: a weights file; ``None`` uses the shipped default.
        iterations: network iterations (the paper uses 6).
        device: ``cpu`` or ``cuda``.
        bf16: bfloat16 autocast (AMX on CPU).
        seed: seed of the point sampling.
    """

    weights: str | None = None
    iterations: int = 6
    device: str = "cpu"
    bf16: bool = True
    seed: int = 0

    name: ClassVar[str] = "dcdnet"
    description: ClassVar[str] = "DCDNet-Att (learned), weights: " + DEFAULT_WEIGHTS.name
    requires: ClassVar[tuple[str, ...]] = ("torch",)

    @classmethod
    def availability(cls) -> tuple[bool, str]:
        ok, why = super().availability()
        if ok and not DEFAULT_WEIGHTS.is_file():
            return True, "no shipped weights: pass --weights"
        return ok, why

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise BagregError(f"iterations must be >= 1, got {self.iterations}")

    def _weights_path(self) -> str:
        if self.weights is not None:
            return str(self.weights)
        if not DEFAULT_WEIGHTS.is_file():
            raise BagregError(
                "no shipped dcdnet weights in this installation; pass --weights "
                "FILE (train one with `bagreg train`)"
            )
        return str(DEFAULT_WEIGHTS)

    def _align(
        self, source: np.ndarray, template: np.ndarray, init: np.ndarray | None
    ) -> Alignment:
        import torch

        model = _load(self._weights_path(), self.device)
        n = model.cfg.num_points
        init = np.eye(4) if init is None else init
        src = source @ init[:3, :3].T + init[:3, 3]
        centre = template.mean(axis=0)
        scale = float(np.linalg.norm(template - centre, axis=1).max())
        src_n, tmpl_n = (src - centre) / scale, (template - centre) / scale
        src_n = src_n[sample_indices(src_n, n, self.seed)]
        tmpl_n = tmpl_n[sample_indices(tmpl_n, n, self.seed + 1)]
        with torch.no_grad(), torch.autocast(self.device, dtype=torch.bfloat16, enabled=self.bf16):
            out = model(
                torch.from_numpy(src_n).float()[None].to(self.device),
                torch.from_numpy(tmpl_n).float()[None].to(self.device),
                iterations=self.iterations,
            )
        Tn = out.transforms[-1][0].double().cpu().numpy()  # tmpl_n ~ R src_n + t_n
        R, tn = Tn[:3, :3], Tn[:3, 3]
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = centre - R @ centre + scale * tn  # back to the caller's units
        return Alignment(T @ init, True, self.iterations)
