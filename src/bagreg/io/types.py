"""What the readers return."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class PointCloud(NamedTuple):
    """A point cloud as read from a file, in the file's frame and in metres.

    Attributes:
        points: ``(N, 3)`` float64, all finite.
        colors: ``(N, 3)`` float64 in [0, 1], or ``None``.
        normals: ``(N, 3)`` float64, or ``None``.
        num_dropped: how many points of the file were non-finite (NaN/inf) and dropped.
        grid_shape: ``(H, W)`` of an organised cloud (depth image, organised PCD/NPY), or
            ``None``.
        pixel_index: ``(N,)`` int64 flat index ``row * W + col`` of each kept point in the
            grid, or ``None`` for unorganised clouds.
    """

    points: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None
    num_dropped: int = 0
    grid_shape: tuple[int, int] | None = None
    pixel_index: np.ndarray | None = None

    def __len__(self) -> int:  # the number of points, not of tuple fields
        return int(self.points.shape[0])


class Mesh(NamedTuple):
    """A triangle mesh: vertices ``(V, 3)`` float64 and triangles ``(F, 3)`` int64."""

    vertices: np.ndarray
    triangles: np.ndarray


def finite_rows(points: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: which rows of ``points`` ``(N, 3)`` are finite in every coordinate
    (column by column: ``np.isfinite(points).all(axis=1)`` is ~10x slower, NumPy's loops over
    a length-3 axis being slow)."""
    out = np.isfinite(points[:, 0])
    for k in range(1, points.shape[1]):
        out &= np.isfinite(points[:, k])
    return out


def finite_cloud(
    points: np.ndarray,
    colors: np.ndarray | None = None,
    normals: np.ndarray | None = None,
    grid_shape: tuple[int, int] | None = None,
) -> PointCloud:
    """Drops rows whose coordinates are not all finite and counts them.

    ``points`` is ``(N, 3)``; for an organised cloud ``N == H * W`` in row-major order and the
    kept rows' flat pixel indices are recorded.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    keep = finite_rows(points)
    idx = np.flatnonzero(keep)
    return PointCloud(
        points=points[keep],
        colors=None if colors is None else np.asarray(colors, np.float64).reshape(-1, 3)[keep],
        normals=None if normals is None else np.asarray(normals, np.float64).reshape(-1, 3)[keep],
        num_dropped=int(points.shape[0] - idx.size),
        grid_shape=grid_shape,
        pixel_index=idx.astype(np.int64) if grid_shape is not None else None,
    )
