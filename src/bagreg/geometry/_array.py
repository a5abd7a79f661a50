"""Lets the torch implementations of the geometry functions accept numpy arrays too.

Every geometry function is written once, for batched torch tensors. ``numpy_in_numpy_out``
converts numpy inputs to float64 tensors and converts the result back, so callers that live in
numpy (metrics, data generation, Open3D glue) use the same code and the same conventions.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import torch

F = TypeVar("F", bound=Callable[..., Any])


def _to_numpy(x: Any) -> Any:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    if isinstance(x, tuple) and hasattr(x, "_fields"):  # NamedTuple results
        return type(x)(*(_to_numpy(v) for v in x))
    if isinstance(x, tuple):
        return tuple(_to_numpy(v) for v in x)
    return x


def numpy_in_numpy_out(fn: F) -> F:
    """Wraps ``fn`` so that numpy array arguments give numpy results (float64 maths)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if not any(isinstance(a, np.ndarray) for a in (*args, *kwargs.values())):
            return fn(*args, **kwargs)

        def conv(a: Any) -> Any:
            if isinstance(a, np.ndarray):
                t = torch.from_numpy(np.ascontiguousarray(a))
                return t.double() if t.is_floating_point() else t
            return a

        out = fn(*(conv(a) for a in args), **{k: conv(v) for k, v in kwargs.items()})
        return _to_numpy(out)

    return wrapper  # type: ignore[return-value]
