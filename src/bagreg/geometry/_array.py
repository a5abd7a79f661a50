"""The geometry functions are written once, for torch tensors and numpy arrays alike.

Rotations and transforms (``so3``, ``se3``) are written against ``ops(x)``: the few array
operations they need, with a numpy and a torch backend. numpy callers (the app, the metrics,
the synthetic data) run them in NumPy and never import torch, which takes longer to import
than a whole ``bagreg locate`` of cartons; torch callers (the networks and their losses) run
the same torch operations as before, autograd included. ``array_function`` casts numpy
arguments to float64, so numpy in gives float64 numpy out.

The neighbour search and the Procrustes alignment stay torch implementations (they serve the
networks); ``numpy_in_numpy_out`` lets them take numpy arrays, importing torch for that call.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])


class _NumpyOps:
    """The operations of ``so3`` / ``se3`` on numpy arrays."""

    @staticmethod
    def stack(xs: Sequence[Any], axis: int) -> Any:
        return np.stack(xs, axis=axis)

    @staticmethod
    def cat(xs: Sequence[Any], axis: int) -> Any:
        return np.concatenate(xs, axis=axis)

    @staticmethod
    def norm(x: Any, keepdims: bool = False) -> Any:
        """Euclidean norm over the last axis."""
        return np.linalg.norm(x, axis=-1, keepdims=keepdims)

    @staticmethod
    def unbind(x: Any) -> tuple[Any, ...]:
        """The slices along the last axis."""
        return tuple(x[..., i] for i in range(x.shape[-1]))

    @staticmethod
    def mT(x: Any) -> Any:
        return np.swapaxes(x, -1, -2)

    @staticmethod
    def zeros(shape: Sequence[int], like: Any) -> Any:
        return np.zeros(tuple(shape), dtype=like.dtype)

    @staticmethod
    def eye(n: int, like: Any) -> Any:
        return np.eye(n, dtype=like.dtype)

    @staticmethod
    def const(values: Sequence[float], like: Any) -> Any:
        return np.asarray(values, dtype=like.dtype)

    @staticmethod
    def clip(x: Any, lo: float, hi: float) -> Any:
        return np.clip(x, lo, hi)

    @staticmethod
    def amax(x: Any, axis: int | tuple[int, ...]) -> Any:
        return np.max(x, axis=axis)

    @staticmethod
    def argmax(x: Any, axis: int) -> Any:
        return np.argmax(x, axis=axis)

    @staticmethod
    def pick_row(rows: Any, index: Any) -> Any:
        """``rows`` ``(*, K, C)``, ``index`` ``(*,)`` -> ``rows[..., index, :]`` ``(*, C)``."""
        idx = np.broadcast_to(index[..., None, None], (*rows.shape[:-2], 1, rows.shape[-1]))
        return np.take_along_axis(rows, idx, axis=-2)[..., 0, :]

    where = staticmethod(np.where)
    zeros_like = staticmethod(np.zeros_like)
    ones_like = staticmethod(np.ones_like)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    asin = staticmethod(np.arcsin)
    atan2 = staticmethod(np.arctan2)
    deg2rad = staticmethod(np.deg2rad)
    rad2deg = staticmethod(np.rad2deg)
    det = staticmethod(np.linalg.det)
    broadcast_shapes = staticmethod(np.broadcast_shapes)


class _TorchOps:
    """The same operations on torch tensors (torch is imported by whoever made the tensor)."""

    def __init__(self) -> None:
        import torch

        self.t = torch
        self.where = torch.where
        self.zeros_like = torch.zeros_like
        self.ones_like = torch.ones_like
        self.sin = torch.sin
        self.cos = torch.cos
        self.asin = torch.asin
        self.atan2 = torch.atan2
        self.deg2rad = torch.deg2rad
        self.rad2deg = torch.rad2deg
        self.det = torch.linalg.det
        self.broadcast_shapes = torch.broadcast_shapes

    def stack(self, xs: Sequence[Any], axis: int) -> Any:
        return self.t.stack(list(xs), dim=axis)

    def cat(self, xs: Sequence[Any], axis: int) -> Any:
        return self.t.cat(list(xs), dim=axis)

    @staticmethod
    def norm(x: Any, keepdims: bool = False) -> Any:
        return x.norm(dim=-1, keepdim=keepdims)

    @staticmethod
    def unbind(x: Any) -> tuple[Any, ...]:
        return x.unbind(-1)

    @staticmethod
    def mT(x: Any) -> Any:
        return x.transpose(-1, -2)

    @staticmethod
    def zeros(shape: Sequence[int], like: Any) -> Any:
        return like.new_zeros(*shape)

    def eye(self, n: int, like: Any) -> Any:
        return self.t.eye(n, dtype=like.dtype, device=like.device)

    @staticmethod
    def const(values: Sequence[float], like: Any) -> Any:
        return like.new_tensor(values)

    @staticmethod
    def clip(x: Any, lo: float, hi: float) -> Any:
        return x.clamp(lo, hi)

    @staticmethod
    def amax(x: Any, axis: int | tuple[int, ...]) -> Any:
        return x.amax(dim=axis)

    @staticmethod
    def argmax(x: Any, axis: int) -> Any:
        return x.argmax(dim=axis)

    def pick_row(self, rows: Any, index: Any) -> Any:
        idx = index[..., None, None].expand(*index.shape, 1, rows.shape[-1])
        return self.t.gather(rows, -2, idx).squeeze(-2)


_NUMPY = _NumpyOps()
_TORCH: _TorchOps | None = None


def ops(x: Any) -> Any:
    """The backend for ``x``: numpy's for a numpy array, torch's otherwise."""
    global _TORCH
    if isinstance(x, np.ndarray):
        return _NUMPY
    if _TORCH is None:
        _TORCH = _TorchOps()
    return _TORCH


def _is_tensor(x: Any) -> bool:
    return type(x).__module__.startswith("torch") and hasattr(x, "detach")


def _to_numpy(x: Any) -> Any:
    if _is_tensor(x):
        return x.detach().cpu().numpy()
    if isinstance(x, tuple) and hasattr(x, "_fields"):  # NamedTuple results
        return type(x)(*(_to_numpy(v) for v in x))
    if isinstance(x, tuple):
        return tuple(_to_numpy(v) for v in x)
    return x


def _as_float64(a: Any) -> Any:
    if isinstance(a, np.ndarray) and (a.dtype.kind in "iuf") and a.dtype != np.float64:
        return a.astype(np.float64)
    return a


def _as_array(x: Any) -> Any:
    """A numpy result as an array (a scalar of a reduction as a 0-d array), tuples too."""
    if isinstance(x, np.generic):
        return np.asarray(x)
    if isinstance(x, tuple):
        return tuple(_as_array(v) for v in x)
    return x


def array_function(fn: F) -> F:
    """For functions written against ``ops``: numpy arguments are cast to float64 and the
    function runs in NumPy; torch arguments run it in torch. Given both, the numpy arrays
    become float64 tensors and the result comes back as numpy."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        values = (*args, *kwargs.values())
        if not any(isinstance(a, np.ndarray) for a in values):
            return fn(*args, **kwargs)
        if not any(_is_tensor(a) for a in values):
            out = fn(
                *(_as_float64(a) for a in args), **{k: _as_float64(v) for k, v in kwargs.items()}
            )
            return _as_array(out)
        return numpy_in_numpy_out(fn)(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def numpy_in_numpy_out(fn: F) -> F:
    """Wraps a torch implementation ``fn`` so that numpy array arguments give numpy results
    (float64 maths in torch)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if not any(isinstance(a, np.ndarray) for a in (*args, *kwargs.values())):
            return fn(*args, **kwargs)
        import torch

        def conv(a: Any) -> Any:
            if isinstance(a, np.ndarray):
                t = torch.from_numpy(np.ascontiguousarray(a))
                return t.double() if t.is_floating_point() else t
            return a

        out = fn(*(conv(a) for a in args), **{k: conv(v) for k, v in kwargs.items()})
        return _to_numpy(out)

    return wrapper  # type: ignore[return-value]
