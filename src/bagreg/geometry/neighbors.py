"""k-nearest neighbours on batched point or feature sets (exact, brute force on the device)."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

from bagreg.geometry._array import numpy_in_numpy_out

if TYPE_CHECKING:
    import torch


class KNNResult(NamedTuple):
    """Squared distances ``(B, M, k)`` ascending, and indices ``(B, M, k)`` into the reference."""

    dist2: torch.Tensor
    idx: torch.Tensor


def square_distance(query: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Pairwise squared Euclidean distances ``(B, M, N)`` between ``(B, M, C)`` and ``(B, N, C)``.

    Uses ``|q|^2 + |r|^2 - 2 q.r`` (one batched matmul), clamped at zero against round-off.
    """
    d = (query * query).sum(-1)[..., :, None] + (ref * ref).sum(-1)[..., None, :]
    d = d - 2.0 * query @ ref.transpose(-1, -2)
    return d.clamp_min_(0.0)


@numpy_in_numpy_out
def knn(query: torch.Tensor, ref: torch.Tensor, k: int, chunk: int = 4096) -> KNNResult:
    """The ``k`` nearest points of ``ref`` ``(B, N, C)`` for each of ``query`` ``(B, M, C)``.

    Queries are processed in chunks of ``chunk`` rows so memory stays ``O(chunk * N)``.
    Unbatched ``(M, C)`` / ``(N, C)`` inputs give unbatched results.
    """
    import torch

    unbatched = query.dim() == 2
    if unbatched:
        query, ref = query[None], ref[None]
    if query.dim() != 3 or ref.dim() != 3 or query.shape[-1] != ref.shape[-1]:
        raise ValueError(
            f"knn: expected (B, M, C) and (B, N, C); got {tuple(query.shape)} "
            f"and {tuple(ref.shape)}"
        )
    if not 1 <= k <= ref.shape[1]:
        raise ValueError(f"knn: k={k} must be between 1 and the reference size {ref.shape[1]}")
    dists, idxs = [], []
    for start in range(0, query.shape[1], chunk):
        d = square_distance(query[:, start : start + chunk], ref)  # (B, m, N)
        dk, ik = torch.topk(d, k, dim=-1, largest=False, sorted=True)
        dists.append(dk)
        idxs.append(ik)
    out = KNNResult(torch.cat(dists, dim=1), torch.cat(idxs, dim=1))
    if unbatched:
        out = KNNResult(out.dist2[0], out.idx[0])
    return out
