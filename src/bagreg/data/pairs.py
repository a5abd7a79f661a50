"""A PyTorch dataset of registration pairs made on the fly from shapes."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch.utils.data import Dataset

from bagreg.data.protocols import PairProtocol, make_pair, pair_rng


class PairBatch(NamedTuple):
    """A pair (or, after the DataLoader's collation, a batch of pairs) as tensors.

    ``source`` ``(B, Ns, 3)``, ``template`` ``(B, Nt, 3)``, ``T_template_source``
    ``(B, 4, 4)`` (float32), ``raw`` ``(B, M, 3)``, ``label`` ``(B,)``.
    """

    source: torch.Tensor
    template: torch.Tensor
    T_template_source: torch.Tensor
    raw: torch.Tensor
    label: torch.Tensor


class PairDataset(Dataset[PairBatch]):
    """Pairs of a protocol from shapes ``(S, M, 3)``.

    In training mode (``epoch`` set with ``set_epoch``) pair ``i`` of epoch ``e`` comes from the
    generator ``(seed, e, i)``: new pairs every epoch, yet reproducible and resumable. In
    evaluation mode (``epoch=None``) pair ``i`` is ``test_pair(shapes, protocol, i, seed)``.
    """

    def __init__(
        self,
        shapes: np.ndarray,
        protocol: PairProtocol,
        seed: int,
        labels: np.ndarray | None = None,
        epoch: int | None = 0,
    ) -> None:
        self.shapes = shapes
        self.labels = labels if labels is not None else np.zeros(len(shapes), np.int64)
        self.protocol = protocol
        self.seed = seed
        self.epoch = epoch

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.shapes)

    def __getitem__(self, i: int) -> PairBatch:
        rng = pair_rng(self.seed, i) if self.epoch is None else pair_rng(self.seed, self.epoch, i)
        p = make_pair(self.shapes[i], self.protocol, rng)
        return PairBatch(
            torch.from_numpy(p.source),
            torch.from_numpy(p.template),
            torch.from_numpy(p.T_template_source.astype(np.float32)),
            torch.from_numpy(p.raw),
            torch.tensor(int(self.labels[i])),
        )
