"""Voxel-grid downsampling and farthest point sampling (the paper's section 2.4)."""

from __future__ import annotations

import numpy as np

from bagreg.errors import BagregError
from bagreg.stdio import import_open3d


def voxel_downsample(
    points: np.ndarray, voxel: float, backend: str = "numpy", return_inverse: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Averages the points ``(N, 3)`` falling in each cube of side ``voxel`` -> ``(M, 3)``.

    ``numpy``: output ordered by voxel (x-major, then y, then z), deterministic; the
    reference. ``open3d``: ``voxel_down_sample``, the same averages in Open3D's order, 2-5x
    faster on large frames (benchmarks/bm_preprocess.py). A dense count over the grid was
    tried and is slower than sorting the keys: flying pixels make the grid millions of cells.
    ``return_inverse`` (numpy only) also returns, for each input point, the index of its
    voxel's output point ``(N,)``.
    """
    if voxel <= 0:
        raise BagregError(f"voxel size must be positive, got {voxel}")
    if return_inverse and backend != "numpy":
        raise BagregError("voxel_downsample: return_inverse needs the numpy backend")
    if len(points) == 0:
        empty = points.reshape(0, 3)
        return (empty, np.zeros(0, dtype=np.int64)) if return_inverse else empty
    if backend == "open3d":
        o3d = import_open3d()

        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        return np.asarray(pc.voxel_down_sample(voxel).points)
    if backend != "numpy":
        raise BagregError(f"unknown voxel backend {backend!r}; use numpy or open3d")
    keys = ((points - points.min(axis=0)) * (1.0 / voxel)).astype(np.int64)  # (N, 3), >= 0
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]  # (N,) voxel id
    _, vid, counts = np.unique(flat, return_inverse=True, return_counts=True)
    vid = vid.reshape(-1)
    out = np.stack([np.bincount(vid, weights=points[:, d]) for d in range(3)], axis=1)
    out /= counts[:, None]
    return (out, vid) if return_inverse else out


def farthest_point_sampling_reference(points: np.ndarray, n: int, start: int = 0) -> np.ndarray:
    """Indices ``(n,)`` of farthest point sampling, the slow obviously-correct version.

    Starts at ``points[start]``; each next point is the one whose distance to the chosen set
    (its nearest chosen point) is largest; ties go to the lowest index.
    """
    N = len(points)
    chosen = [start]
    dist = np.full(N, np.inf)
    for _ in range(n - 1):
        dist = np.minimum(dist, ((points - points[chosen[-1]]) ** 2).sum(axis=1))
        chosen.append(int(np.argmax(dist)))
    return np.asarray(chosen, dtype=np.int64)


_fps_compiled = None


def _fps_in_pick_order(points: np.ndarray, n: int, start: int) -> np.ndarray:
    """``farthest_point_sampling_reference``'s indices in its order, to the bit (each distance
    is the same three squares summed the same way in the points' own precision, then kept in
    float64), compiled with Numba (cached beside this file): 1024 of 1024 points in about
    2 ms against 33-38 ms. The loop is sequential, so NumPy or torch calls per pick cost as
    much as the reference (measured: 37 ms)."""
    global _fps_compiled
    if _fps_compiled is None:
        import numba

        @numba.njit(cache=True, nogil=True)
        def fps(pts, n, start):
            N = pts.shape[0]
            out = np.empty(n, dtype=np.int64)
            dist = np.full(N, np.inf)
            out[0] = cur = start
            for m in range(1, n):
                best, arg = -1.0, 0
                for i in range(N):
                    dx = pts[i, 0] - pts[cur, 0]
                    dy = pts[i, 1] - pts[cur, 1]
                    dz = pts[i, 2] - pts[cur, 2]
                    d = np.float64(dx * dx + dy * dy + dz * dz)
                    if d < dist[i]:
                        dist[i] = d
                    if dist[i] > best:  # ties: the lowest index, as np.argmax
                        best, arg = dist[i], i
                out[m] = cur = arg
            return out

        _fps_compiled = fps
    return _fps_compiled(np.ascontiguousarray(points), n, start)


def farthest_point_sampling(
    points: np.ndarray, n: int, seed: int | None = 0, backend: str = "open3d"
) -> np.ndarray:
    """Indices ``(n,)`` of ``n`` points of ``points`` ``(N, 3)`` chosen by farthest point sampling.

    The paper's sampling: start at a random point (``seed`` fixes it; ``None`` starts at
    index 0), then repeatedly add the point farthest from those chosen. ``backend`` is
    ``"open3d"`` (fast, C++) or ``"numpy"`` (the reference). Asking for more points than
    there are is an error: sampling cannot invent points (pad or resample explicitly).
    The numpy backend returns indices in the order they were picked, Open3D in index order;
    the chosen set is the same. Every point (``n == N``) comes in the order they are picked
    with either backend (Open3D's: a compiled copy of the reference).
    """
    N = len(points)
    if n > N:
        raise BagregError(
            f"farthest point sampling: {n} points asked from a cloud of {N}; "
            "use a smaller --num-points or a denser cloud"
        )
    if n <= 0:
        raise BagregError(f"farthest point sampling: n must be positive, got {n}")
    if backend not in ("numpy", "open3d"):
        raise BagregError(f"unknown FPS backend {backend!r}; use open3d or numpy")
    start = 0 if seed is None else int(np.random.default_rng(seed).integers(N))
    if backend == "numpy":
        return farthest_point_sampling_reference(points, n, start)
    if n == N:  # every point, in the order the reference picks them (what callers had)
        return _fps_in_pick_order(points, n, start)
    o3d = import_open3d()

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    sub = np.asarray(pc.farthest_point_down_sample(n, start).points)
    # Open3D returns points, not indices: map them back (exact copies, so distance 0).
    from scipy.spatial import cKDTree

    _, idx = cKDTree(points).query(sub)
    return idx.astype(np.int64)
