"""RANSAC plane segmentation: the background (pallet, conveyor, table) of the paper's 2.2."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bagreg.errors import BagregError
from bagreg.stdio import import_open3d


class PlaneFit(NamedTuple):
    """A plane ``normal . p + offset = 0`` and its inliers.

    Attributes:
        normal: ``(3,)`` unit normal, oriented toward the sensor origin (the side objects are on).
        offset: the plane's ``d``.
        inliers: ``(N,)`` bool, points within the distance threshold.
        inlier_fraction: ``inliers.mean()``.
    """

    normal: np.ndarray
    offset: float
    inliers: np.ndarray
    inlier_fraction: float

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` distances, positive on the sensor's side of the plane."""
        return points @ self.normal + self.offset


def _orient(normal: np.ndarray, offset: float) -> tuple[np.ndarray, float]:
    # The sensor sits at the origin of the camera frame: make it lie on the positive side.
    return (normal, offset) if offset >= 0 else (-normal, -offset)


def fit_plane_lsq(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through ``(N, 3)`` points: normal of least variance, via SVD."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    n = vt[-1]
    return _orient(n, float(-n @ c))


def segment_plane(
    points: np.ndarray,
    distance: float = 0.01,
    iterations: int = 500,
    seed: int = 0,
    score_points: int = 5000,
    backend: str = "numpy",
) -> PlaneFit:
    """The dominant plane of ``points`` ``(N, 3)`` by RANSAC.

    ``numpy`` backend: all ``iterations`` hypotheses are scored at once on a random subset of
    ``score_points`` points, the best is refitted by least squares on its inliers among all
    points (twice). ``open3d`` backend: ``PointCloud.segment_plane``, then the same refit.
    """
    N = len(points)
    if N < 3:
        raise BagregError(f"plane segmentation needs at least 3 points, got {N}")
    rng = np.random.default_rng(seed)
    if backend == "open3d":
        o3d = import_open3d()

        o3d.utility.random.seed(seed)
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        model, _ = pc.segment_plane(distance, 3, iterations)
        n, d = _orient(np.asarray(model[:3]), float(model[3]))
    elif backend == "numpy":
        sub = points if N <= score_points else points[rng.choice(N, score_points, replace=False)]
        tri = sub[rng.integers(len(sub), size=(iterations, 3))]  # (I, 3 points, 3)
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # (I, 3)
        norm = np.linalg.norm(normals, axis=1)
        ok = norm > 1e-12
        if not ok.any():
            raise BagregError("plane segmentation: the points are collinear; there is no plane")
        normals = normals[ok] / norm[ok, None]
        offsets = -(normals * tri[ok, 0]).sum(axis=1)  # (I,)
        best, best_count = 0, -1
        for s in range(0, len(normals), 64):  # chunks keep the (chunk, M) matrix small
            dist = np.abs(sub @ normals[s : s + 64].T + offsets[s : s + 64])  # (M, chunk)
            counts = (dist <= distance).sum(axis=0)
            j = int(np.argmax(counts))
            if counts[j] > best_count:
                best, best_count = s + j, int(counts[j])
        n, d = _orient(normals[best], float(offsets[best]))
    else:
        raise BagregError(f"unknown plane backend {backend!r}; use numpy or open3d")
    for _ in range(2):  # refine on all inliers: RANSAC's 3-point plane is noisy
        inl = np.abs(points @ n + d) <= distance
        if inl.sum() >= 3:
            n, d = fit_plane_lsq(points[inl])
    inl = np.abs(points @ n + d) <= distance
    return PlaneFit(n, d, inl, float(inl.mean()))
