"""Building blocks of DCDNet-Att, channels-last: every tensor is ``(B, N, C)``.

1x1 convolutions are ``Linear`` layers on the last axis (several times faster than
``Conv1d`` on CPU). EdgeConv never builds the ``(B, N, k, 2C)`` edge tensor: it uses
``W [x_j - x_i, x_i] = W1 x_j + (W2 - W1) x_i``, applies the linear map per point and
max-pools the gathered neighbour outputs, with a backward that scatters one gradient per
point and channel (``gather_max``).
"""

from __future__ import annotations

import hashlib
import os
import warnings
from itertools import pairwise
from pathlib import Path

import torch
from torch import nn


def check_call(source: torch.Tensor, template: torch.Tensor, iterations: int) -> None:
    """The checks every registration network's ``forward`` makes on its arguments."""
    if source.dim() != 3 or source.shape[-1] != 3 or template.dim() != 3:
        raise ValueError(
            f"expected (B, N, 3) clouds, got {tuple(source.shape)} and {tuple(template.shape)}"
        )
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")


def knn_graph(x: torch.Tensor, k: int) -> torch.Tensor:
    """Indices ``(B, N, k)`` of each point's ``k`` nearest points of ``x`` ``(B, N, C)``
    (itself included: its own edge carries ``x_i`` alone). Computed in float32, no gradient."""
    with torch.no_grad(), torch.autocast(x.device.type, enabled=False):
        xf = x.float()
        sq = (xf * xf).sum(-1)  # (B, N)
        # -d^2 up to the per-row constant |x_i|^2, which does not change the ranking
        neg = 2.0 * xf @ xf.transpose(1, 2) - sq[:, None, :]  # (B, N, N)
        return neg.topk(k, dim=-1).indices  # (B, N, k)


_EXT: object | None = None
_EXT_TRIED = False


def _extension():
    """The compiled gather-max kernel (built once per machine, cached by torch), or ``None``
    when it cannot be built here or ``BAGREG_NO_EXT=1``; the torch fallback is then used."""
    global _EXT, _EXT_TRIED
    if _EXT_TRIED:
        return _EXT
    _EXT_TRIED = True
    if os.environ.get("BAGREG_NO_EXT") == "1":
        return None
    try:
        from torch.utils.cpp_extension import load

        # Built from a copy named by the source's hash: every checkout with this source
        # shares one build, and checkouts with different sources never rebuild each other's.
        code = Path(__file__).with_name("_gather_max.cpp").read_bytes()
        digest = hashlib.sha256(code).hexdigest()[:12]
        build = Path(os.environ.get("BAGREG_EXT_DIR", Path.home() / ".cache" / "bagreg" / "ext"))
        build = build / f"gather_max_{digest}"
        build.mkdir(parents=True, exist_ok=True)
        src = build / "gather_max.cpp"
        if not src.exists():
            tmp = src.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_bytes(code)
            os.replace(tmp, src)
        _EXT = load(
            name=f"bagreg_gather_max_{digest}",
            sources=[str(src)],
            extra_cflags=["-O3", "-march=native"],
            build_directory=str(build),
            verbose=False,
        )
    except Exception as e:  # no compiler, no ninja, ...: slower, same results
        warnings.warn(
            f"bagreg: compiled gather-max unavailable ({e}); using torch ops", stacklevel=2
        )
        _EXT = None
    return _EXT


def _forward_torch(flat: torch.Tensor, offs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    val = flat.index_select(0, offs[:, 0])
    for j in range(1, offs.shape[1]):
        torch.maximum(val, flat.index_select(0, offs[:, j]), out=val)
    # argmax: the first neighbour attaining the max (filled from the last one back)
    arg = torch.zeros(val.shape, dtype=torch.uint8, device=val.device)
    for j in range(offs.shape[1] - 1, -1, -1):
        arg.masked_fill_(flat.index_select(0, offs[:, j]) == val, j)
    return val, arg


def _flat(feats: torch.Tensor, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``feats`` ``(B, N, C)`` as ``(B N, C)`` rows and ``idx`` ``(B, M, k)`` as ``(B M, k)``
    offsets into them, for the kernels."""
    B, N, C = feats.shape
    offs = idx + torch.arange(B, device=idx.device)[:, None, None] * N
    return feats.reshape(B * N, C), offs.reshape(-1, idx.shape[2])


class _GatherMax(torch.autograd.Function):
    """``out[b, i, c] = max_j feats[b, idx[b, i, j], c]``; backward scatters to the argmax only."""

    @staticmethod
    def forward(ctx, feats: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        B, N, C = feats.shape
        flat, offs = _flat(feats, idx)
        ext = _extension() if feats.device.type == "cpu" else None
        val, arg = ext.forward(flat, offs) if ext is not None else _forward_torch(flat, offs)
        ctx.save_for_backward(offs, arg)
        ctx.shape = (B, N, C)
        return val.view(B, idx.shape[1], C)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # type: ignore[override]
        offs, arg = ctx.saved_tensors
        B, N, C = ctx.shape
        g = grad.reshape(-1, C)
        # the kernel accumulates in float32; float64 (gradient checks) takes the torch path
        ext = _extension() if grad.device.type == "cpu" and grad.dtype != torch.float64 else None
        if ext is not None:
            out = ext.backward(g, offs, arg, B * N)
        else:
            sel = torch.gather(offs, 1, arg.long())  # (B*M, C) source row per channel
            acc = torch.float64 if grad.dtype == torch.float64 else torch.float32
            out = torch.zeros(B * N, C, dtype=acc, device=grad.device)
            out.scatter_add_(0, sel, g.to(acc))
        return out.view(B, N, C).to(grad.dtype), None


def gather_max(feats: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Max over each point's neighbours: ``feats`` ``(B, N, C)``, ``idx`` ``(B, M, k)`` ->
    ``(B, M, C)``. Where no gradient is wanted (inference), the compiled kernel skips the
    argmax the backward needs (~2x faster)."""
    if torch.is_grad_enabled() and feats.requires_grad:
        return _GatherMax.apply(feats, idx)
    ext = _extension() if feats.device.type == "cpu" else None
    if ext is None:
        return _GatherMax.apply(feats, idx)
    return ext.values(*_flat(feats, idx)).view(*idx.shape[:2], feats.shape[2])


def gather_max_reference(feats: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """The obvious version of ``gather_max`` (materialises ``(B, M, k, C)``), for tests."""
    B, M, k = idx.shape
    g = torch.gather(
        feats[:, None].expand(B, M, *feats.shape[1:]),
        2,
        idx[..., None].expand(B, M, k, feats.shape[-1]),
    )  # (B, M, k, C)
    return g.max(dim=2).values


class FP32Linear(nn.Linear):
    """A ``Linear`` that stays in float32 under autocast: for the layers where bfloat16's
    three significant digits would cost accuracy (raw coordinates in, pose parameters out).
    They are tiny, so this costs nothing measurable."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(x.device.type, enabled=False):
            return super().forward(x if x.dtype == torch.float64 else x.float())


class PointMLP(nn.Sequential):
    """Per-point ``Linear -> LayerNorm -> LeakyReLU`` stack, widths ``(c_in, c1, ..., cn)``."""

    def __init__(self, widths: tuple[int, ...] | list[int]) -> None:
        layers: list[nn.Module] = []
        for a, b in pairwise(widths):
            layers += [nn.Linear(a, b), nn.LayerNorm(b), nn.LeakyReLU(0.2)]
        super().__init__(*layers)


class EdgeConv(nn.Module):
    """EdgeConv (DGCNN) on a given k-NN graph, decomposed.

    ``out_i = act(norm(max_j W1 x_j + (W2 - W1) x_i + b))`` for the edges ``(i, j)`` of the
    graph, which equals ``max_j W [x_j - x_i, x_i]`` before the normalisation.
    """

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        lin = FP32Linear if c_in <= 3 else nn.Linear  # raw xyz: keep full precision
        self.neighbour = lin(c_in, c_out, bias=False)  # W1
        self.centre = lin(c_in, c_out)  # W2 - W1 (and the bias)
        self.norm = nn.LayerNorm(c_out)
        self.act = nn.LeakyReLU(0.2)

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """``x`` ``(B, N, C_in)``, ``idx`` ``(B, N, k)`` -> ``(B, N, C_out)``."""
        return self.act(self.norm(gather_max(self.neighbour(x), idx) + self.centre(x)))


class FeatureInteraction(nn.Module):
    """PCFI: each cloud's per-point features meet the other cloud's global feature.

    ``f_x' = f_x + act(norm(W_a f_x + W_b max(f_y)))`` and symmetrically for y, with shared
    weights, so each cloud sees the geometry of the other (residual: starts near identity).
    """

    def __init__(self, c: int) -> None:
        super().__init__()
        self.own = nn.Linear(c, c)
        self.other = nn.Linear(c, c, bias=False)
        self.norm = nn.LayerNorm(c)
        self.act = nn.LeakyReLU(0.2)

    def forward(self, fx: torch.Tensor, fy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        gx = self.other(fx.amax(dim=1, keepdim=True))  # (B, 1, C)
        gy = self.other(fy.amax(dim=1, keepdim=True))
        return (
            fx + self.act(self.norm(self.own(fx) + gy)),
            fy + self.act(self.norm(self.own(fy) + gx)),
        )


class ChannelAttention(nn.Module):
    """Channel attention, eq. 12-13: ``C = omega * F softmax(F^T F) + F``, omega starts at 0.

    The C x C affinity is scaled by ``1/sqrt(N)`` (the paper leaves it unscaled; sums over
    a thousand points saturate the softmax). ``F`` ``(B, N, C)`` -> ``(B, N, C)``.
    """

    def __init__(self) -> None:
        super().__init__()
        self.omega = nn.Parameter(torch.zeros(1))

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        energy = f.transpose(1, 2) @ f / f.shape[1] ** 0.5  # (B, C, C): theta before softmax
        theta = torch.softmax(energy.float(), dim=1).to(f.dtype)  # normalised over i
        return self.omega * (f @ theta) + f  # out_j = omega sum_i theta_ij F_i + F_j


SPATIAL_FORMS = ("paper", "narrow")


class SpatialAttention(nn.Module):
    """Spatial attention, eq. 14-18: ``S_j = beta * sum_i alpha_ij F3_i + F1_j``, beta starts
    at 0, with ``F1, F2, F3`` per-point linear maps (eq. 14-16) and
    ``alpha = softmax_i(F1_j . F2_i / sqrt(C))`` (eq. 17).

    ``form="paper"``: as the equations say, the query is ``F1`` itself (the residual of eq. 18
    too) and ``F2`` has the full width ``C``. The ``1/sqrt(C)`` scale is ours: with
    layer-normalised features the unscaled dot products have a spread of about ``sqrt(C)``
    and the softmax is one-hot from the first step (``docs/dcdnet.md`` has the measurement).
    ``form="narrow"``: the query is a separate map of width ``c_qk`` (as DANet), and so is the
    key; the weights shipped before the paper form existed use it.

    With ``keys`` given, positions ``i`` run over that subset only (the ``cpu`` preset attends
    to farthest-point-sampled landmarks instead of all N points: N x K instead of N x N).
    ``F`` ``(B, N, C)``, ``keys`` ``(B, K)`` indices -> ``(B, N, C)``.
    """

    def __init__(self, c: int, c_qk: int, form: str = "paper") -> None:
        super().__init__()
        if form not in SPATIAL_FORMS:
            raise ValueError(f"spatial attention form {form!r}: choose {SPATIAL_FORMS}")
        self.form = form
        self.f1 = nn.Linear(c, c)  # eq. 14: the query, and the residual path of eq. 18
        if form == "narrow":
            self.query = nn.Linear(c, c_qk)
        width = c if form == "paper" else c_qk
        self.key = nn.Linear(c, width)  # eq. 15 (F2)
        self.value = nn.Linear(c, c)  # eq. 16 (F3)
        self.beta = nn.Parameter(torch.zeros(1))
        self.scale = width**-0.5

    def forward(self, f: torch.Tensor, keys: torch.Tensor | None = None) -> torch.Tensor:
        f1 = self.f1(f)  # (B, N, C)
        src = (
            f if keys is None else torch.gather(f, 1, keys[..., None].expand(-1, -1, f.shape[-1]))
        )  # (B, K, C)
        query = f1 if self.form == "paper" else self.query(f)
        energy = (query * self.scale) @ self.key(src).transpose(1, 2)  # (B, N, K)
        alpha = torch.softmax(energy, dim=-1)  # normalised over positions i
        return self.beta * (alpha @ self.value(src)) + f1


def farthest_point_indices(x: torch.Tensor, n: int) -> torch.Tensor:
    """``(B, n)`` indices of farthest point sampling of ``x`` ``(B, N, 3)``, starting from the
    point farthest from the centroid: the choice is invariant to rigid motion and to the order
    of the points (up to exact ties), so it can be made once per registration."""
    with torch.no_grad(), torch.autocast(x.device.type, enabled=False):
        xf = x.float()
        B, N, _ = xf.shape
        d = ((xf - xf.mean(dim=1, keepdim=True)) ** 2).sum(-1)  # (B, N)
        cur = d.argmax(dim=1)  # (B,)
        out = torch.empty(B, n, dtype=torch.long, device=x.device)
        dist = torch.full((B, N), float("inf"), device=x.device)
        ar = torch.arange(B, device=x.device)
        for i in range(n):
            out[:, i] = cur
            dist = torch.minimum(dist, ((xf - xf[ar, cur][:, None]) ** 2).sum(-1))
            cur = dist.argmax(dim=1)
        return out
