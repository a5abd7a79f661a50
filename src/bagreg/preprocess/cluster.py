"""Clustering the points left after background removal into object instances."""

from __future__ import annotations

import numpy as np

from bagreg.errors import BagregError
from bagreg.stdio import import_open3d


def euclidean_cluster_labels(points: np.ndarray, eps: float) -> np.ndarray:
    """Connected components of the graph linking points closer than ``eps`` -> labels ``(N,)``.

    This is PCL's Euclidean clustering (DBSCAN with ``min_points = 1``): every point belongs
    to a cluster, labels are numbered by decreasing cluster size.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    if eps <= 0:
        raise BagregError(f"cluster distance must be positive, got {eps}")
    N = len(points)
    pairs = cKDTree(points).query_pairs(eps, output_type="ndarray")  # (P, 2)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(N, N))
    _, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels)
    rank = np.empty_like(sizes)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(len(sizes))
    return rank[labels]


def dbscan_labels(points: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """DBSCAN (Open3D) labels ``(N,)``; -1 marks noise."""
    o3d = import_open3d()

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    return np.asarray(pc.cluster_dbscan(eps, min_points, print_progress=False), dtype=np.int64)
