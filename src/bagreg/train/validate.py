"""Validation of a registration network during training: metric summaries after every
iteration at once, on pairs of any source. ``bagreg.eval.network`` runs the same on the
test protocols."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from bagreg.data.protocols import RegistrationPair
from bagreg.geometry.metrics import MetricSummary, pair_metrics, summarize
from bagreg.models.precision import use_bf16


@torch.no_grad()
def evaluate_pairs(
    model: nn.Module,
    pair_at: Callable[[int], RegistrationPair],
    n: int,
    iterations: int,
    batch_size: int = 32,
    bf16: bool = True,
) -> list[MetricSummary]:
    """Metric summaries after iteration 1, 2, ..., ``iterations`` on pairs ``pair_at(0..n-1)``
    (ModelNet40 or bag pairs): one forward pass gives every iteration's pose."""
    was_training = model.training
    model.eval()
    per_iter: list[list] = [[] for _ in range(iterations)]
    device = next(model.parameters()).device
    for start in range(0, n, batch_size):
        pairs = [pair_at(i) for i in range(start, min(n, start + batch_size))]
        src = torch.from_numpy(np.stack([p.source for p in pairs])).to(device)
        tmpl = torch.from_numpy(np.stack([p.template for p in pairs])).to(device)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_bf16(device.type, bf16)):
            out = model(src, tmpl, iterations=iterations)
        for it, T in enumerate(out.transforms):
            Tn = T.double().cpu().numpy()
            per_iter[it] += [pair_metrics(Tn[j], p.T_template_source) for j, p in enumerate(pairs)]
    model.train(was_training)
    return [summarize(r) for r in per_iter]
