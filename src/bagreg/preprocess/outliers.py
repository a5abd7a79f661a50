"""Outlier removal: statistical (the paper's eq. 1) and radius-based."""

from __future__ import annotations

import numpy as np

from bagreg.errors import BagregError


def knn_distances(points: np.ndarray, k: int) -> np.ndarray:
    """Distances ``(N, k)`` from each point to its ``k`` nearest other points (ascending)."""
    from scipy.spatial import cKDTree

    if len(points) <= k:
        raise BagregError(
            f"outlier removal with k={k} needs more than {k} points, got {len(points)}"
        )
    d, _ = cKDTree(points).query(points, k=k + 1, workers=-1)
    return d[:, 1:]


def statistical_outlier_mask(
    points: np.ndarray, k: int = 20, std_ratio: float = 3.0, variant: str = "paper"
) -> np.ndarray:
    """``(N,)`` bool, True for inliers, by statistical filtering.

    Each point's mean distance ``dbar_i`` to its ``k`` neighbours is compared with the
    cloud's statistics; points outside ``mu +- std_ratio * sigma`` are outliers.
    ``variant="paper"`` is eq. 1 as written: ``mu`` and ``sigma`` over all ``N * k``
    neighbour distances ``d_ij``. ``variant="pcl"`` uses the mean and standard deviation of the
    ``dbar_i`` themselves, as PCL's and Open3D's filters do (a tighter test).
    """
    if std_ratio <= 0:
        raise BagregError(f"std_ratio must be positive, got {std_ratio}")
    d = knn_distances(points, k)  # (N, k)
    dbar = d.mean(axis=1)
    if variant == "paper":
        mu, sigma = d.mean(), d.std()
    elif variant == "pcl":
        mu, sigma = dbar.mean(), dbar.std()
    else:
        raise BagregError(f"unknown statistical filter variant {variant!r}; use paper or pcl")
    return np.abs(dbar - mu) <= std_ratio * sigma


def radius_outlier_mask(points: np.ndarray, radius: float, min_neighbors: int) -> np.ndarray:
    """``(N,)`` bool, True for points with at least ``min_neighbors`` others within ``radius``."""
    from scipy.spatial import cKDTree

    if radius <= 0 or min_neighbors < 1:
        raise BagregError("radius outlier removal needs radius > 0 and min_neighbors >= 1")
    counts = cKDTree(points).query_ball_point(points, radius, return_length=True, workers=-1)
    return (counts - 1) >= min_neighbors
