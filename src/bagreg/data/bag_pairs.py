"""Registration pairs for packaging bags: a template sack against an observed, deformed and
partly seen sack, for training and validating DCDNet-Att on the application's data.

A pair is what ``locate`` hands the network: the template cloud of a named sack (its top
surface, undeformed) and the points a camera sees of a real sack of that product: deformed
(``Deformation.random``), partly hidden (a neighbour or the image border cuts it along a
random vertical plane), thinned by dropouts and noisy. Both clouds are normalised as
``LearnedMethod`` normalises its input at inference (the template's centroid to the origin,
its largest radius to 1), and the source is moved by the inverse of a random pose of the
protocol (``BAG_PROTOCOL``: rotations U[0, 45] deg per Euler angle, as on ModelNet40; in
``locate`` the network starts from the plane-and-axes prior, whose residual is smaller). The
sack's half-turn symmetry is far outside that range, so the pose is unambiguous.

Pair ``i`` of epoch ``e`` comes from the generator ``(seed, e, i)``; validation pairs from
``(seed, i)``: reproducible, resumable, and nothing to download.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from bagreg.data.bags import TEMPLATES, Deformation, sample_sack_top
from bagreg.data.pairs import PairBatch
from bagreg.data.protocols import PairProtocol, RegistrationPair, pair_rng, random_pose

#: pose range, points and noise of bag pairs; noise in normalised units (a 0.8 m sack has a
#: largest radius of about 0.47 m, so 0.004 is about 2 mm, a structured-light camera at 1.5 m)
BAG_PROTOCOL = PairProtocol("bags", num_points=1024, noise_std=0.004, noise_clip=0.02)
#: the eight templates, in a fixed order (a pair's template is drawn from these)
BAG_TEMPLATES = tuple(TEMPLATES)


def bag_protocol(**overrides: Any) -> PairProtocol:
    return replace(BAG_PROTOCOL, **overrides) if overrides else BAG_PROTOCOL


def observed_bag(name: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points ``(n, 3)`` (bag frame, metres) of a deformed sack of template ``name`` as a
    camera above it sees it: a random vertical cut keeps 60-100% of it, dropouts thin it."""
    shape = TEMPLATES[name]
    pts = Deformation.random(shape, rng).apply(shape, sample_sack_top(shape, 3 * n, rng))
    keep = rng.uniform(0.6, 1.0)
    if keep < 0.98:  # a neighbour or the image border hides one side
        a = rng.uniform(0.0, 2.0 * np.pi)
        proj = pts[:, :2] @ np.array([np.cos(a), np.sin(a)])
        pts = pts[proj <= np.quantile(proj, keep)]
    pts = pts[rng.random(len(pts)) >= rng.uniform(0.0, 0.2)]  # dropouts
    return pts[rng.choice(len(pts), n, replace=len(pts) < n)]


def bag_pair(
    rng: np.random.Generator, protocol: PairProtocol = BAG_PROTOCOL, label: int | None = None
) -> RegistrationPair:
    """One bag pair (normalised units) with its answer ``T_template_source``, of template
    ``BAG_TEMPLATES[label]`` (drawn from ``rng`` when None)."""
    if label is None:
        label = int(rng.integers(len(BAG_TEMPLATES)))
    name = BAG_TEMPLATES[label]
    n = protocol.num_points
    tmpl = sample_sack_top(TEMPLATES[name], n, rng)
    obs = observed_bag(name, n, rng)
    centre = tmpl.mean(axis=0)
    scale = float(np.linalg.norm(tmpl - centre, axis=1).max())
    tmpl, obs = (tmpl - centre) / scale, (obs - centre) / scale
    T = random_pose(protocol, rng)
    R, t = T[:3, :3], T[:3, 3]
    source = (obs - t) @ R  # row form of R^T (p - t)
    if protocol.noise_std:
        source = source + np.clip(
            rng.normal(0.0, protocol.noise_std, source.shape),
            -protocol.noise_clip,
            protocol.noise_clip,
        )
    return RegistrationPair(
        source.astype(np.float32), tmpl.astype(np.float32), T, tmpl.astype(np.float32)
    )


def validation_bag_pair(index: int, seed: int, protocol: PairProtocol = BAG_PROTOCOL):
    """Validation pair ``index``: the same for every run with this seed."""
    return bag_pair(pair_rng(seed, index), protocol)


class BagPairDataset(Dataset[PairBatch]):
    """``size`` bag pairs per epoch, new every epoch (generator ``(seed, epoch, i)``)."""

    def __init__(self, size: int, protocol: PairProtocol, seed: int) -> None:
        self.size, self.protocol, self.seed, self.epoch = size, protocol, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, i: int) -> PairBatch:
        rng = pair_rng(self.seed, self.epoch, i)
        label = int(rng.integers(len(BAG_TEMPLATES)))
        p = bag_pair(rng, self.protocol, label)
        return PairBatch(
            torch.from_numpy(p.source),
            torch.from_numpy(p.template),
            torch.from_numpy(p.T_template_source.astype(np.float32)),
            torch.from_numpy(p.raw),
            torch.tensor(label),
        )


__all__ = [
    "BAG_PROTOCOL",
    "BAG_TEMPLATES",
    "BagPairDataset",
    "bag_pair",
    "bag_protocol",
    "observed_bag",
    "validation_bag_pair",
]
